"""Benchmark of many processes on one database: ``vsl-lab api`` and ``vsl-lab worker`` as real
processes on 127.0.0.1, on a temporary SQLite file and on a throwaway PostgreSQL server.

Prints, for each database (medians over repeats; the machine is shared):
1. command latency: an abort or e-stop sent to one API process, from the command's row to the
   worker's recorded answer (the worker polls every 20 ms; target ≤ 100 ms), and the e-stop's
   HTTP answer time (confirmed by every live worker's rig);
2. recovery: seconds from SIGKILL of a worker to its item marked ``interrupted`` (same host:
   its process is gone), and from SIGSTOP to the end of its lease (``VSL_LAB_WORKER_LEASE_S``);
3. throughput of short impact items, submitted in one batch, with 1 and with 2 workers.

Run:  python benchmarks/bench_processes.py [--repeats 5] [--items 200]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sqlalchemy import select  # noqa: E402
from tests.vsl_lab.conftest import ServerProcess, wait_item  # noqa: E402
from tests.vsl_lab.pg import PostgresServer  # noqa: E402

from vsl_lab.db.engine import make_engine, make_sessionmaker  # noqa: E402
from vsl_lab.db.models import Command, QueueItem, WorkerLease  # noqa: E402

API = "/api/v1"
LONG = {"kind": "motion", "realtime": True, "settle_s": 30.0}


def _until(pred, timeout_s: float = 60.0) -> float:  # type: ignore[no-untyped-def]
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError
        time.sleep(0.005)
    return time.monotonic() - t0


def _fleet(url: str, tmp: Path, workers: int, lease_s: float = 10.0
           ) -> tuple[ServerProcess, list[ServerProcess]]:
    tmp.mkdir(parents=True, exist_ok=True)
    api = ServerProcess(url, tmp / "api.log", "api")
    ws = [ServerProcess(url, tmp / f"w{i}.log", "worker", ("--rig", "sim"))
          for i in range(workers)]
    for p in (api, *ws):
        p.env["VSL_LAB_WORKER_LEASE_S"] = str(lease_s)
        p.env["VSL_LAB_LOG_LEVEL"] = "error"
    api.start()
    for w in ws:
        w.start()
    return api, ws


def _stop(*procs: ServerProcess) -> None:
    for p in procs:
        p.stop()


def _owner(url: str, item_id: int, workers: list[ServerProcess]) -> ServerProcess:
    factory = make_sessionmaker(make_engine(url))
    with factory() as s:
        item = s.get(QueueItem, item_id)
        assert item is not None
        lease = s.get(WorkerLease, item.worker_id)
        assert lease is not None
        return next(w for w in workers if w.pid == lease.pid)


def commands(url: str, tmp: Path, repeats: int) -> None:
    api, ws = _fleet(url, tmp, 2)
    factory = make_sessionmaker(make_engine(url))
    aborts, estops, answers = [], [], []
    try:
        with api.client() as c:
            for _ in range(repeats):
                item = c.post(f"{API}/queue/items", json=LONG).json()
                wait_item(c, item["id"], states=("running",))
                c.post(f"{API}/queue/abort")
                wait_item(c, item["id"])
                item = c.post(f"{API}/queue/items", json=LONG).json()
                wait_item(c, item["id"], states=("running",))
                t0 = time.perf_counter()
                r = c.post(f"{API}/rig/estop")
                answers.append(time.perf_counter() - t0)
                assert r.status_code == 200, r.text
                wait_item(c, item["id"])
                c.post(f"{API}/rig/reset")
                c.post(f"{API}/queue/resume")
        with factory() as s:
            for cmd in s.scalars(select(Command).where(Command.state == "done")):
                assert cmd.done_at is not None
                dt = (cmd.done_at - cmd.at).total_seconds()
                (aborts if cmd.action == "abort" else estops if cmd.action == "estop"
                 else []).append(dt)
    finally:
        _stop(*ws, api)
    print(f"  abort: command row → worker's answer  median {1e3 * statistics.median(aborts):5.1f} "
          f"ms, max {1e3 * max(aborts):5.1f} ms  ({len(aborts)} aborts)")
    print(f"  e-stop: command row → rig confirmed   median {1e3 * statistics.median(estops):5.1f} "
          f"ms, max {1e3 * max(estops):5.1f} ms  ({len(estops)} answers, 2 workers)")
    print(f"  e-stop: HTTP answer (both confirmed)  median "
          f"{1e3 * statistics.median(answers):5.1f} ms, max {1e3 * max(answers):5.1f} ms")


def recovery(url: str, tmp: Path, repeats: int, lease_s: float = 3.0) -> None:
    killed, hung = [], []
    for r in range(repeats):
        api, ws = _fleet(url, tmp / f"rec{r}", 2, lease_s)
        try:
            with api.client() as c:
                item = c.post(f"{API}/queue/items", json=LONG).json()
                wait_item(c, item["id"], states=("running",))
                victim = _owner(url, item["id"], ws)
                victim.kill()
                killed.append(_until(lambda i=item["id"]: c.get(f"{API}/queue/items/{i}")
                                     .json()["state"] == "interrupted"))
                item = c.post(f"{API}/queue/items", json=LONG).json()
                wait_item(c, item["id"], states=("running",))
                victim = _owner(url, item["id"], ws)
                os.kill(victim.pid, signal.SIGSTOP)
                hung.append(_until(lambda i=item["id"]: c.get(f"{API}/queue/items/{i}")
                                   .json()["state"] == "interrupted"))
                os.kill(victim.pid, signal.SIGCONT)
        finally:
            _stop(*ws, api)
    print(f"  SIGKILL → interrupted: median {statistics.median(killed):.2f} s, "
          f"max {max(killed):.2f} s  ({len(killed)} kills)")
    print(f"  SIGSTOP → interrupted: median {statistics.median(hung):.2f} s, max {max(hung):.2f} s"
          f"  (lease {lease_s:g} s; stated bound lease + 2 s)")


def throughput(url_for, tmp: Path, items: int) -> None:  # type: ignore[no-untyped-def]
    for n in (1, 2):
        url = url_for()
        api, ws = _fleet(url, tmp / f"tp{n}", n)
        try:
            with api.client() as c:
                c.post(f"{API}/queue/pause")
                r = c.post(f"{API}/queue/batch", json={"items": [
                    {"kind": "impact", "seed": s} for s in range(items)]})
                assert r.status_code == 201, r.text
                batch = r.json()["items"]
                t0 = time.perf_counter()
                c.post(f"{API}/queue/resume")
                wait_item(c, batch[-1]["id"], timeout_s=600)
                for it in batch:
                    wait_item(c, it["id"], timeout_s=600)
                dt = time.perf_counter() - t0
        finally:
            _stop(*ws, api)
        print(f"  {n} worker(s): {items / dt:5.1f} impact items/s ({items} items)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--items", type=int, default=200)
    args = ap.parse_args()
    pg = PostgresServer()
    pg.start()
    try:
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            counter = iter(range(10**6))
            for name, url_for in (
                    ("SQLite", lambda: f"sqlite:///{tmp / f'db{next(counter)}.sqlite3'}"),
                    ("PostgreSQL", lambda: pg.url(pg.create_database()))):
                print(f"{name}:")
                commands(url_for(), tmp / f"{name}-cmd", args.repeats)
                recovery(url_for(), tmp / f"{name}-rec", max(1, args.repeats // 2))
                throughput(url_for, tmp / f"{name}-tp", args.items)
    finally:
        pg.stop()


if __name__ == "__main__":
    main()
