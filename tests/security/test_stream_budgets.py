"""/events under per-token budgets (issue 19, finding 6): one viewer token cannot hold every
stream, and viewers' streams together never take the slots kept for operators, so an
operator's own stream always opens (a real server; streams held open on raw sockets)."""

from __future__ import annotations

import json

import httpx
import pytest

from tests.security.test_event_streams import Reader, _token
from tests.vsl_lab.conftest import auth
from vsl_lab.settings import Settings

MAX, PER_TOKEN, RESERVED = 6, 3, 2


def _refused(srv, token: str) -> tuple[int, int, dict]:
    """Open one more stream with ``token``: its status, Retry-After and body."""
    with httpx.Client(base_url=srv.url, timeout=30) as c, \
            c.stream("GET", "/api/v1/events", headers=auth(token)) as r:
        if r.status_code == 200:  # it opened: leave at once (its body never ends)
            return 200, 0, {}
        return r.status_code, int(r.headers.get("retry-after", "0")), json.loads(r.read())


@pytest.mark.safety
def test_an_operators_stream_opens_while_viewers_hold_their_most(serve):
    srv = serve(VSL_LAB_MAX_EVENT_STREAMS=str(MAX),
                VSL_LAB_EVENT_STREAMS_PER_TOKEN=str(PER_TOKEN),
                VSL_LAB_EVENT_STREAMS_RESERVED=str(RESERVED))
    _, viewer = _token(srv, "viewer")
    _, other_viewer = _token(srv, "viewer")
    _, operator = _token(srv, "operator")
    held = [Reader(srv.port, viewer) for _ in range(PER_TOKEN)]
    assert [r.status for r in held] == [200] * PER_TOKEN

    status, retry, body = _refused(srv, viewer)  # past its own budget: 429, retry later
    assert status == 429 and retry >= 1
    assert "VSL_LAB_EVENT_STREAMS_PER_TOKEN" in body["message"]
    assert body["errors"][0]["path"] == "Authorization"

    # another viewer token takes the rest of what viewers may hold together: MAX − RESERVED
    held += [Reader(srv.port, other_viewer) for _ in range(MAX - RESERVED - PER_TOKEN)]
    assert [r.status for r in held] == [200] * (MAX - RESERVED)
    status, retry, body = _refused(srv, other_viewer)
    assert status == 503 and retry >= 1
    assert "VSL_LAB_EVENT_STREAMS_RESERVED" in body["message"]

    ops = [Reader(srv.port, operator) for _ in range(RESERVED)]  # the reserved slots
    assert [r.status for r in ops] == [200] * RESERVED
    assert not any(r.ended.is_set() for r in ops)
    for r in held + ops:
        r.close()


def test_reserving_every_slot_is_refused_at_start():
    with pytest.raises(ValueError, match="VSL_LAB_EVENT_STREAMS_RESERVED"):
        Settings(max_event_streams=5, event_streams_reserved=5)
