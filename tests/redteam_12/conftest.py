"""The lab's fixtures (server processes, SQLite and PostgreSQL databases)."""

from tests.vsl_lab.conftest import (  # noqa: F401 - fixtures and the parametrising hook
    database_kind,
    database_url,
    postgres,
    pytest_generate_tests,
)
