"""The in-process app fixtures of tests/vsl_lab, shared here."""

from tests.vsl_lab.conftest import (  # noqa: F401
    client,
    database_kind,
    database_url,
    postgres,
    postgres_template,
    settings,
    sqlite_template,
)
