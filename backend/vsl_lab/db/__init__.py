"""The run database: SQLAlchemy models, the engine with SQLite's pragmas, and migrations."""
