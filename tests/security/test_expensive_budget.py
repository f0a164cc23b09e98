"""One viewer token hammering the expensive routes (issue 19, finding 6), against a real server
process: the fits are simulated once, not per request; the viewer gets 429 with Retry-After past
its budget; the operator's requests are not refused for it; and the operator's E-STOP still
answers (200, or the documented 503 — never a 429), not held back by the viewer's load."""

from __future__ import annotations

import statistics
import threading
import time
from collections import Counter

import httpx
import pytest

from tests.security.test_event_streams import _token
from tests.vsl_lab.conftest import auth
from tests.vsl_lab.test_calibrations import _calibrate, _excite

API = "/api/v1"
CONNECTIONS = 40
"""The viewer's concurrent connections (the issue's figure)."""
PER_CONNECTION = 60
"""Most requests one connection sends (the load is bounded in count as well as in time)."""
ESTOPS = 5
BUDGET = 4


def _estop_s(c: httpx.Client) -> float:
    """One e-stop (and its reset): the time to its answer, as the operator sees it [s]."""
    t0 = time.monotonic()
    r = c.post(f"{API}/rig/estop")
    elapsed = time.monotonic() - t0
    assert r.status_code in (200, 503), r.text  # never refused for another token's load
    if r.status_code == 200:  # counted from the request's arrival, so within the round trip
        assert 0 < r.json().get("answered_after_s", elapsed) <= elapsed
    assert c.post(f"{API}/rig/reset").status_code == 200
    return elapsed


class Hammer:
    """``CONNECTIONS`` threads, each a connection of ``token`` cycling through ``paths``."""

    def __init__(self, url: str, token: str, paths: list[str]) -> None:
        self.url, self.token, self.paths = url, token, paths
        self.stop = threading.Event()
        self.warm = threading.Event()
        self.lock = threading.Lock()
        self.statuses: Counter[tuple[str, int]] = Counter()
        self.refusals: list[tuple[str, str | None, str]] = []
        self.computed_at: dict[str, set[str]] = {}
        self.threads = [threading.Thread(target=self._run, args=(i,), daemon=True)
                        for i in range(CONNECTIONS)]

    def _run(self, i: int) -> None:
        with httpx.Client(base_url=self.url, headers=auth(self.token), timeout=120) as c:
            for k in range(PER_CONNECTION):
                if self.stop.is_set():
                    return
                path = self.paths[(i + k) % len(self.paths)]
                r = c.get(path)
                with self.lock:
                    self.statuses[(path, r.status_code)] += 1
                    if r.status_code == 429:
                        self.refusals.append((path, r.headers.get("retry-after"),
                                              r.json()["message"]))
                    elif r.status_code == 200 and "/fit" in path:
                        self.computed_at.setdefault(path, set()).add(r.json()["computed_at"])
                    if sum(self.statuses.values()) >= CONNECTIONS:
                        self.warm.set()

    def __enter__(self) -> Hammer:
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(120)


@pytest.mark.safety
def test_a_viewer_hammering_the_expensive_routes_does_not_hold_back_estop(serve):
    srv = serve(VSL_LAB_LOG_LEVEL="info", VSL_LAB_EXPENSIVE_REQUESTS_PER_TOKEN=str(BUDGET))
    _, viewer = _token(srv, "viewer")
    _, operator = _token(srv, "operator")
    with srv.client() as admin:
        runs = _excite(admin, [[600.0], [3900.0]])
        cal = _calibrate(admin, run_ids=runs, fit=["coulomb_friction_nm"])
        assert admin.post(f"{API}/queue/resume").status_code == 200
    fits = [f"{API}/calibrations/{cal['id']}/fit?run_id={r}" for r in runs]
    paths = [*fits, f"{API}/runs/compare?ids={runs[0]},{runs[1]}",
             f"{API}/runs/{runs[0]}/series", f"{API}/calibrations", f"{API}/runs"]

    with httpx.Client(base_url=srv.url, headers=auth(operator), timeout=120) as op:
        idle = statistics.median(_estop_s(op) for _ in range(ESTOPS))
        with Hammer(srv.url, viewer, paths) as load:
            assert load.warm.wait(120), "the viewer's requests never got answers"
            loaded = statistics.median(_estop_s(op) for _ in range(ESTOPS))
            own = op.get(fits[0])  # the operator's budget is its own
            assert own.status_code == 200, own.text

    # the viewer got answers or 429s (with Retry-After), nothing else
    assert {status for _, status in load.statuses} <= {200, 429}, load.statuses
    assert load.refusals, f"{CONNECTIONS} connections of one token were never refused"
    for _, retry_after, message in load.refusals:
        assert retry_after is not None and int(retry_after) >= 1
        assert "VSL_LAB_EXPENSIVE_REQUESTS_PER_TOKEN" in message
    # the fits were simulated once each (by the worker, as the calibration completed), and
    # every answer served those: one computed_at per run, one log line per run in all
    answered = sum(n for (p, s), n in load.statuses.items() if s == 200 and "/fit" in p)
    assert answered >= 2 and all(len(v) == 1 for v in load.computed_at.values())
    log = srv.log_path.read_text()
    assert log.count("simulated the fit of run") == len(runs), log[-3000:]
    # and E-STOP answered about as fast as when idle: a loose ratio, never a wall-clock bound
    assert loaded < 15 * max(idle, 0.05), (idle, loaded)
