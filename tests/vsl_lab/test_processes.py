"""Many processes on one database, for real: ``vsl-lab worker`` × 2 and ``vsl-lab api`` × 2 on
one SQLite file and on PostgreSQL.

Each item runs exactly once; a killed (or hung) worker's item is recovered as ``interrupted``
within the stated time while the other worker's run goes on; abort and e-stop sent to one API
process are obeyed by the worker in another; an event stream of one API process sees the runs
of every worker, and resumes on another API process with ``Last-Event-ID``.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from sqlalchemy import select

from tests.vsl_lab.conftest import ADMIN, ServerProcess, auth, free_port, wait_item
from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.models import Command, QueueItem, Run, WorkerLease

API = "/api/v1"
pytestmark = pytest.mark.both_databases
LONG_MOTION = {"kind": "motion", "realtime": True, "settle_s": 12.0}
"""About 18 s in real time: long enough to outlive a recovery."""


@dataclass
class Fleet:
    database_url: str
    apis: list[ServerProcess]
    workers: list[ServerProcess]

    def db(self):  # type: ignore[no-untyped-def]
        return make_sessionmaker(make_engine(self.database_url))

    def worker_of(self, item_id: int) -> ServerProcess:
        """The worker process that claimed ``item_id``."""
        factory = self.db()
        with factory() as s:
            item = s.get(QueueItem, item_id)
            assert item is not None and item.worker_id is not None
            lease = s.get(WorkerLease, item.worker_id)
            assert lease is not None
        return next(w for w in self.workers if w.pid == lease.pid)


def _start_all(procs: list[ServerProcess]) -> None:
    threads = [threading.Thread(target=p.start) for p in procs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    for p in procs:
        assert p.proc is not None and p.proc.poll() is None, p.log_path.read_text()[-2000:]


@pytest.fixture
def fleet(database_url: str, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Fleet]:
    lease = getattr(request, "param", None)
    apis = [ServerProcess(database_url, tmp_path / f"api{i}.log", "api") for i in range(2)]
    workers = [ServerProcess(database_url, tmp_path / f"worker{i}.log", "worker",
                             ("--rig", "sim")) for i in range(2)]
    for p in (*apis, *workers):
        if lease is not None:
            p.env["VSL_LAB_WORKER_LEASE_S"] = str(lease)
    apis[0].start()  # migrates and creates the admin token first; the rest start together
    _start_all([apis[1], *workers])
    yield Fleet(database_url, apis, workers)
    for p in (*workers, *apis):
        p.stop()
    for p in (*workers, *apis):
        text = p.log_path.read_text()
        assert "Traceback" not in text and "UniqueViolation" not in text, text[-3000:]


def _wait(predicate, timeout_s: float, what: str) -> float:  # type: ignore[no-untyped-def]
    """Poll ``predicate`` until true; returns the seconds it took."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if predicate():
            return time.monotonic() - t0
        time.sleep(0.02)
    raise AssertionError(f"{what} did not happen within {timeout_s} s")


def test_every_item_runs_exactly_once_whatever_the_number_of_workers(fleet: Fleet) -> None:
    n = 40
    with fleet.apis[0].client() as a, fleet.apis[1].client() as b:
        a.post(f"{API}/queue/pause")
        first = a.post(f"{API}/queue/batch", json={"items": [
            {"kind": "impact", "seed": s} for s in range(n // 2)]}).json()["items"]
        second = b.post(f"{API}/queue/batch", json={"items": [
            {"kind": "impact", "seed": s} for s in range(n // 2, n)]}).json()["items"]
        b.post(f"{API}/queue/resume")  # both workers race for the whole queue
        ids = [it["id"] for it in first + second]
        ended = [wait_item(a if i % 2 else b, item_id, timeout_s=120)
                 for i, item_id in enumerate(ids)]
    assert [e["state"] for e in ended] == ["completed"] * n
    factory = fleet.db()
    with factory() as s:
        runs = list(s.scalars(select(Run)))
        owners = Counter(s.scalars(select(QueueItem.worker_id)))
    per_seed = Counter(r.seed for r in runs)
    assert len(runs) == n and per_seed == Counter(range(n))  # one run per item, no more
    assert {e["run_id"] for e in ended} == {r.id for r in runs}
    assert len(owners) == 2  # both workers took part


def test_a_killed_workers_item_is_recovered_and_the_other_run_goes_on(fleet: Fleet) -> None:
    with fleet.apis[0].client() as a:
        one = a.post(f"{API}/queue/items", json=LONG_MOTION).json()
        two = a.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(a, one["id"], states=("running",))
        wait_item(a, two["id"], states=("running",))
        victim, survivor = fleet.worker_of(one["id"]), fleet.worker_of(two["id"])
        assert victim is not survivor
        run_id = a.get(f"{API}/queue/items/{one['id']}").json()["run_id"]
        _wait(lambda: a.get(f"{API}/runs/{run_id}").json()["n_samples"] > 0, 120.0,
              "the first stored samples")
        victim.kill()
        # the stated time: at once (≤ 1 s housekeeping) on the same host, lease + 1 s elsewhere
        took = _wait(lambda: a.get(f"{API}/queue/items/{one['id']}").json()["state"]
                     == "interrupted", 11.0, "the recovery of the killed worker's item")
        print(f"recovered {took:.2f} s after SIGKILL")
        run = a.get(f"{API}/runs/{run_id}").json()
        assert run["status"] == "interrupted" and run["n_samples"] > 0
        alive = a.get(f"{API}/queue/items/{two['id']}").json()
        assert alive["state"] == "running"  # the live worker's run is untouched
        # a graceful stop (SIGTERM) of the other: its run is stopped safely, its lease ended
        assert survivor.proc is not None
        survivor.proc.send_signal(signal.SIGTERM)
        assert survivor.proc.wait(60) == 0
        ended = a.get(f"{API}/queue/items/{two['id']}").json()
        assert ended["state"] == "aborted" and "shut down" in ended["error"]
    with fleet.db()() as s:
        lease = s.scalar(select(WorkerLease).where(WorkerLease.pid == survivor.pid))
        assert lease is not None and lease.stopped_at is not None


@pytest.mark.parametrize("fleet", [3.0], indirect=True)
def test_a_hung_workers_item_is_recovered_when_its_lease_expires(fleet: Fleet) -> None:
    """SIGSTOP: the process is there but silent, so only its lease (3 s here) can tell."""
    with fleet.apis[1].client() as b:
        one = b.post(f"{API}/queue/items", json=LONG_MOTION).json()
        two = b.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(b, one["id"], states=("running",))
        wait_item(b, two["id"], states=("running",))
        hung, live = fleet.worker_of(one["id"]), fleet.worker_of(two["id"])
        os.kill(hung.pid, signal.SIGSTOP)
        try:
            # stated: lease + 1 s (the housekeeping round) + queries; if the worker stopped
            # inside a transaction, PostgreSQL frees its locks 5 s later (engine.py's
            # idle_in_transaction_session_timeout); a loaded CI gets slack on top
            took = _wait(lambda: b.get(f"{API}/queue/items/{one['id']}").json()["state"]
                         == "interrupted", 3.0 + 12.0, "the recovery after the lease")
            print(f"recovered {took:.2f} s after SIGSTOP (lease 3 s)")
            assert took > 1.0  # not before the lease ran out
            assert b.get(f"{API}/queue/items/{two['id']}").json()["state"] == "running"
        finally:
            os.kill(hung.pid, signal.SIGCONT)
        # back, it finds its item taken: it stops the arm and records nothing over it
        time.sleep(2.0)
        item = b.get(f"{API}/queue/items/{one['id']}").json()
        assert item["state"] == "interrupted"
        assert "recovered by another process" in hung.log_path.read_text()
        assert b.get(f"{API}/queue/items/{two['id']}").json()["state"] == "running"
        assert live.proc is not None and live.proc.poll() is None
        b.post(f"{API}/queue/abort")
        assert wait_item(b, two["id"])["state"] == "aborted"


def test_abort_and_estop_sent_to_one_api_process_are_obeyed_by_a_worker_elsewhere(
        fleet: Fleet) -> None:
    with fleet.apis[0].client() as a, fleet.apis[1].client() as b:
        item = a.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(a, item["id"], states=("running",))
        r = b.post(f"{API}/queue/abort")
        assert r.status_code == 200 and str(item["id"]) in r.json()["message"]
        ended = wait_item(a, item["id"], timeout_s=10)
        assert ended["state"] == "aborted" and "aborted by admin" in ended["error"]
        # e-stop through B while A's submission runs on some worker
        item = a.post(f"{API}/queue/items", json=LONG_MOTION).json()
        wait_item(a, item["id"], states=("running",))
        r = b.post(f"{API}/rig/estop")
        assert r.status_code == 200, r.text  # both workers' rigs confirmed
        body = r.json()
        assert body["estopped"] is True and body["queue_held"]
        stopped = wait_item(a, item["id"], timeout_s=10)
        assert stopped["state"] == "aborted", stopped["error"]
        factory = fleet.db()
        with factory() as s:
            stops = list(s.scalars(select(Command).where(Command.action == "estop")))
        assert len(stops) == 2 and all(c.result["confirmed"] for c in stops)
        # the queue stays paused everywhere; a reset does not resume it
        waiting = b.post(f"{API}/queue/items", json={"kind": "impact"}).json()
        assert a.get(f"{API}/queue").json()["paused"] is True
        assert a.get(f"{API}/rig").json()["estopped"] is True
        assert a.post(f"{API}/rig/reset").status_code == 200
        _wait(lambda: not a.get(f"{API}/rig").json()["estopped"], 5.0, "the reset")
        time.sleep(0.5)
        assert b.get(f"{API}/queue/items/{waiting['id']}").json()["state"] == "queued"
        assert a.post(f"{API}/queue/resume").status_code == 200
        assert wait_item(b, waiting["id"], timeout_s=30)["state"] == "completed"


def test_estop_without_a_live_worker_is_not_confirmed(tmp_path: Path, database_url: str) -> None:
    api = ServerProcess(database_url, tmp_path / "api.log", "api")
    api.start()
    try:
        with api.client() as a:
            r = a.post(f"{API}/rig/estop")
            assert r.status_code == 503 and "hardware stop" in r.json()["message"].lower()
            assert a.get(f"{API}/queue").json()["paused"] is True
    finally:
        api.stop()


def _events(url: str, headers: dict[str, str], until: set[int], out: list[dict],
            seconds: float = 60.0, opened: threading.Event | None = None) -> None:
    """Read an event stream until the items ``until`` completed (or ``seconds``); ``opened``
    is set once the server has fixed where the stream starts (its first line, ``retry:``)."""
    todo = set(until)
    with httpx.Client(base_url=url, headers=auth(ADMIN), timeout=30) as c, c.stream(
            "GET", f"{API}/events", headers=headers,
            params={"max_seconds": seconds}) as r:
        assert r.status_code == 200
        event: dict = {}
        for line in r.iter_lines():
            if line.startswith("retry: ") and opened is not None:
                opened.set()
            elif line.startswith("id: "):
                event = {"id": int(line[4:])}
            elif line.startswith("event: "):
                event["type"] = line[7:]
            elif line.startswith("data: "):
                event["data"] = json.loads(line[6:])
                out.append(event)
                d = event["data"]
                if event["type"] == "item" and d.get("state") == "completed":
                    todo.discard(d.get("item_id"))
                    if not todo:
                        return


def test_an_event_stream_sees_the_runs_of_every_worker_and_resumes_elsewhere(
        fleet: Fleet) -> None:
    a_url, b_url = fleet.apis[0].url, fleet.apis[1].url
    with fleet.apis[1].client() as b:
        b.post(f"{API}/queue/pause")
        items = [b.post(f"{API}/queue/items", json={"kind": "motion", "seed": s}).json()
                 for s in range(2)]
        seen: list[dict] = []
        opened = threading.Event()
        reader = threading.Thread(target=_events, args=(a_url, {}, {it["id"] for it in items},
                                                        seen, 60.0, opened))
        reader.start()
        # the stream starts from now: resume only once it is open (a fixed 0.5 s was too
        # short under make test-busy, and the first item's "running" was before the stream)
        assert opened.wait(60), "the event stream did not open"
        b.post(f"{API}/queue/resume")
        reader.join(90)
        assert not reader.is_alive()
    ran = {(e["data"]["item_id"], e["data"]["state"]) for e in seen if e["type"] == "item"}
    for it in items:
        assert {(it["id"], "running"), (it["id"], "completed")} <= ran
        assert any(e["type"] == "progress" and e["data"]["item_id"] == it["id"]
                   for e in seen)
    ids = [e["id"] for e in seen]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    # resume on the other API process from the middle of what A sent: the same events follow
    middle = seen[len(seen) // 2]["id"]
    before_middle = {e["data"]["item_id"] for e in seen if e["id"] <= middle
                     and e["type"] == "item" and e["data"].get("state") == "completed"}
    again: list[dict] = []
    _events(b_url, {"Last-Event-ID": str(middle)}, {it["id"] for it in items
                                                    if it["id"] not in before_middle},
            again, seconds=10)
    assert [e["id"] for e in again] == [e["id"] for e in seen if e["id"] > middle]


def test_a_bridged_rig_gets_exactly_one_worker(tmp_path: Path, database_url: str) -> None:
    rig = f"bridge://127.0.0.1:{free_port()}"  # nothing listens: the lease is what matters
    first = ServerProcess(database_url, tmp_path / "w1.log", "worker", ("--rig", rig))
    second = ServerProcess(database_url, tmp_path / "w2.log", "worker", ("--rig", rig))
    third = ServerProcess(database_url, tmp_path / "w3.log", "worker", ("--rig", rig))
    first.start()
    try:
        with pytest.raises(RuntimeError, match="exactly one worker"):
            second.start()
        assert second.proc is not None and second.proc.returncode == 3
        first.kill()  # gone from this host: its lease on the rig is free at once
        third.start()
    finally:
        for p in (first, second, third):
            p.stop()


def test_serve_shares_the_queue_with_extra_workers_and_its_estop_reaches_them(
        tmp_path: Path, database_url: str) -> None:
    serve = ServerProcess(database_url, tmp_path / "serve.log")
    extra = ServerProcess(database_url, tmp_path / "extra.log", "worker", ("--rig", "sim"))
    serve.start()
    extra.start()
    try:
        with serve.client() as c:
            items = [c.post(f"{API}/queue/items", json=LONG_MOTION).json() for _ in range(2)]
            for it in items:  # one on serve's own worker, one on the extra worker
                wait_item(c, it["id"], states=("running",))
            r = c.post(f"{API}/rig/estop")
            assert r.status_code == 200, r.text  # its own rig and the extra worker's
            for it in items:
                assert wait_item(c, it["id"], timeout_s=10)["state"] == "aborted"
        with make_sessionmaker(make_engine(database_url))() as s:
            stops = list(s.scalars(select(Command).where(Command.action == "estop")))
            owners = set(s.scalars(select(QueueItem.worker_id)))
        assert len(stops) == 1 and stops[0].result["confirmed"] is True
        assert len(owners) == 2
    finally:
        extra.stop()
        serve.stop()
