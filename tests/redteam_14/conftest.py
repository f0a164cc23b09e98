"""The lab's fixtures (in-process app, server processes, SQLite and PostgreSQL databases)."""

from tests.vsl_lab.conftest import (  # noqa: F401 - fixtures and the parametrising hook
    client,
    database_kind,
    database_url,
    postgres,
    postgres_template,
    pytest_generate_tests,
    server,
    settings,
    sqlite_template,
)
