"""schemathesis against the server's own OpenAPI schema: no 5xx, and every answer conforms.

Bounded here (a few examples per operation, as admin and without a token);
``python benchmarks/fuzz_api.py --examples 200`` is the long run. The number of generated
cases is printed at the end of the run.
"""

from __future__ import annotations

import atexit
import os
import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.config import SchemathesisConfig
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from tests.vsl_lab.conftest import ADMIN
from vsl_lab.api.app import create_app
from vsl_lab.lab import Lab
from vsl_lab.services import queue
from vsl_lab.settings import Settings

pytestmark = pytest.mark.fuzz
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_schema_conformance]
_TMP = tempfile.mkdtemp(prefix="vsl-fuzz-")
LAB = Lab(Settings(database_url=f"sqlite:///{Path(_TMP) / 'fuzz.sqlite3'}",
                   viewer_enabled=False, bootstrap_token=ADMIN,
                   signin_failures_per_minute=1_000_000))
queue.set_paused(LAB.factory, LAB.bus, True, "fuzz")  # validate everything, run nothing
LAB.worker.start()
atexit.register(LAB.stop)
APP = create_app(LAB.settings, lab=LAB)


def _schema(config: dict | None = None) -> schemathesis.BaseSchema:
    """The lab's OpenAPI schema with ``config`` (schemathesis's settings, as a dict)."""
    return schemathesis.openapi.from_asgi(
        "/api/v1/openapi.json", APP, config=SchemathesisConfig.from_dict(config or {})).exclude(
        path="/api/v1/events")  # an endless stream by design; tested in test_api_runs


SCHEMA = _schema()
ANONYMOUS_SCHEMA = _schema({"phases": {"coverage": {"enabled": False}}})
"""Without the coverage phase. The anonymous test asks of every route that it refuses a caller
without a token (and, like every case here, never answers 5xx nor off its schema): a few random
cases per route show it (with the viewer routes opened to anonymous callers, 29 of them fail).
The coverage phase's boundary values of every field (about 9,900 more cases, 30 s of CPU per
run) reach the same validation with a token in ``test_authenticated``; without one they only
asked again for a refusal."""
CASES = {"authenticated": 0, "anonymous": 0}
EXAMPLES = int(os.environ.get("VSL_FUZZ_EXAMPLES", "8"))


@SCHEMA.parametrize()
@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_authenticated(case):
    CASES["authenticated"] += 1
    case.call_and_validate(headers={"Authorization": f"Bearer {ADMIN}"}, checks=CHECKS)


@ANONYMOUS_SCHEMA.parametrize()
@settings(max_examples=3, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_anonymous(case):
    CASES["anonymous"] += 1
    response = case.call_and_validate(headers={"Authorization": ""}, checks=CHECKS)
    if case.path != "/api/v1/health":
        assert response.status_code in (401, 405, 422), (case.method, case.path,
                                                    response.status_code)


def test_zz_report_the_number_of_cases(capsys):
    total = sum(CASES.values())
    with capsys.disabled():
        print(f"\nschemathesis: {total} generated cases ({CASES['authenticated']} "
              f"authenticated, {CASES['anonymous']} anonymous)")
    assert total > 0
