"""The in-process app fixtures of tests/vsl_lab, shared here."""

from tests.vsl_lab.conftest import client, settings  # noqa: F401
