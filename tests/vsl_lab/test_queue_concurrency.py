"""Queue positions under concurrent calls to a real server: unique and contiguous, 1..N."""

from __future__ import annotations

import random
import threading

import httpx
import pytest

from tests.vsl_lab.conftest import ADMIN, auth

API = "/api/v1"
pytestmark = pytest.mark.both_databases


def _at_once(url: str, calls: list[tuple[str, str, dict | None]]) -> list[httpx.Response]:
    """Each call from its own client and thread, released together by a barrier."""
    barrier = threading.Barrier(len(calls))
    out: list[httpx.Response | None] = [None] * len(calls)

    def one(i: int, method: str, path: str, body: dict | None) -> None:
        with httpx.Client(base_url=url, headers=auth(ADMIN), timeout=60) as c:
            c.get(f"{API}/me")  # connect first, so the calls themselves start together
            barrier.wait()
            out[i] = c.request(method, path, json=body)

    threads = [threading.Thread(target=one, args=(i, *call)) for i, call in enumerate(calls)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert all(r is not None for r in out)
    return [r for r in out if r is not None]


def _positions(c: httpx.Client) -> list[int]:
    items = c.get(f"{API}/queue/items").json()["items"]
    return sorted(it["position"] for it in items if it["state"] == "queued")


def test_forty_concurrent_submits_get_positions_one_to_forty(server):
    with server.client() as c:
        c.post(f"{API}/queue/pause")
    answers = _at_once(server.url, [("POST", f"{API}/queue/items", {"kind": "impact"})] * 40)
    assert [r.status_code for r in answers] == [201] * 40
    assert sorted(r.json()["position"] for r in answers) == list(range(1, 41))
    with server.client() as c:
        assert _positions(c) == list(range(1, 41))


def test_concurrent_submits_cancels_moves_and_batches_keep_positions_contiguous(server):
    rng = random.Random(13)
    with server.client() as c:
        c.post(f"{API}/queue/pause")
        ids = [it["id"] for it in c.post(f"{API}/queue/batch", json={
            "items": [{"kind": "impact", "seed": s} for s in range(20)]}).json()["items"]]
    calls: list[tuple[str, str, dict | None]] = []
    calls += [("POST", f"{API}/queue/items", {"kind": "impact"})] * 12
    calls += [("POST", f"{API}/queue/batch", {"items": [{"kind": "impact"}] * 3})] * 4
    calls += [("POST", f"{API}/queue/items/{i}/cancel", None) for i in rng.sample(ids, 8)]
    calls += [("POST", f"{API}/queue/items/{i}/move", {"position": rng.randint(1, 30)})
              for i in rng.sample(ids, 8)]
    rng.shuffle(calls)
    answers = _at_once(server.url, calls)
    assert all(r.status_code < 500 for r in answers), [r.text for r in answers]
    with server.client() as c:
        positions = _positions(c)
    assert positions == list(range(1, len(positions) + 1))
    assert len(positions) == 20 + 12 + 12 - 8
