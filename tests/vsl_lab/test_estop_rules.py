"""E-STOP's rules at the unit level (issue 22: each safety rule once at the unit level):
confirmed only when every rig confirmed, and the queue paused until an operator resumes it,
across a reset and a restart of the server."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ADMIN, auth
from vsl_lab.api.app import create_app
from vsl_lab.rig.base import EstopResult
from vsl_lab.services.fleet import combine
from vsl_lab.settings import Settings

pytestmark = pytest.mark.safety
API = "/api/v1"


@pytest.mark.parametrize("answers, confirmed", [
    ([], False),                                   # no rig: nobody confirmed
    ([True], True),
    ([False], False),
    ([True, True, True], True),
    ([True, False], False),                        # one rig did not: not confirmed
    ([False, True, True], False),
    ([False, False], False),
])
def test_confirmed_only_when_every_rig_confirmed(answers: list[bool], confirmed: bool) -> None:
    result = combine([(f"rig {i}", EstopResult(a, "ok" if a else "no answer"))
                      for i, a in enumerate(answers)])
    assert result.confirmed is confirmed
    if len(answers) > 1 and not confirmed:
        assert "no answer" in result.detail  # the answer names who did not confirm


def test_the_pause_survives_a_reset_and_a_restart(settings: Settings) -> None:
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        assert c.post(f"{API}/rig/estop").status_code == 200
        assert c.post(f"{API}/rig/reset").status_code == 200
        assert c.get(f"{API}/queue").json()["paused"] is True
    with TestClient(create_app(settings)) as c:  # the server restarted on the same database
        c.headers.update(auth(ADMIN))
        assert c.get(f"{API}/queue").json()["paused"] is True
        item = c.post(f"{API}/queue/items", json={"kind": "impact"}).json()
        assert c.get(f"{API}/queue/items/{item['id']}").json()["state"] == "queued"
        assert c.post(f"{API}/queue/resume").status_code == 200
        assert c.get(f"{API}/queue").json()["paused"] is False
