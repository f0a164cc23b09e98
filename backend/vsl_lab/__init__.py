"""VSL Lab: the lab server (FastAPI, SQLite, experiment queue, rig drivers), CLI and client."""

__version__ = "0.1.0"
