"""Benchmark of the lab server, a real process on 127.0.0.1 with a temporary database.

Prints (medians over repeats; the machine is shared):
1. run query latency on 100 000 runs: median and p99 of a filtered, sorted page of 50
   (target p99 ≤ 50 ms);
2. queue throughput for short simulated experiments, submit over HTTP → stored run;
3. latency from submit to the first SSE progress event of the started run;
4. the server's resident memory over 1 000 completed runs (flat once warm).

Run:  python benchmarks/bench_server.py [--runs 100000] [--completed 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import httpx

from vsl_lab.db.engine import make_engine
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import Run

TOKEN = "vsl_benchmark_token_0123456789abcdef"
ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def populate(url: str, n: int) -> None:
    rng = random.Random(0)
    rows = []
    now = datetime.now(UTC)
    for i in range(n):
        kind = rng.choice(["motion", "impact"])
        rows.append({
            "status": "completed", "kind": kind, "spec": {}, "rig_mode": "sim",
            "software_version": "bench", "created_at": now, "channels": [],
            "sample_rate_hz": 2000.0, "n_samples": 0, "gaps": [], "tags": [],
            "metrics_extra": {}, "seed": i,
            "controller": rng.choice(["PD", "PDESO", "PDESODF"]),
            "covering": rng.choice(["rigid", "foam"]) if kind == "impact" else None,
            "link_mode": rng.choice(["VSL", "CSL"]) if kind == "impact" else None,
            "impact_speed_m_s": rng.uniform(0.1, 0.5) if kind == "impact" else None,
            "hic15": rng.uniform(0, 0.05) if kind == "impact" else None,
            "peak_force_n": rng.uniform(2, 100) if kind == "impact" else None,
            "tip_deflection_rms_mm": rng.uniform(0.01, 0.5) if kind == "motion" else None,
        })
    engine = make_engine(url)
    with engine.begin() as conn:
        for start in range(0, n, 5000):
            conn.execute(Run.__table__.insert(), rows[start:start + 5000])
    engine.dispose()


class Server:
    def __init__(self, db: Path) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "VSL_LAB_DATABASE_URL": f"sqlite:///{db}",
               "VSL_LAB_PORT": str(self.port), "VSL_LAB_VIEWER_ENABLED": "false",
               "VSL_LAB_BOOTSTRAP_TOKEN": TOKEN, "VSL_LAB_LOG_LEVEL": "warning"}
        self.proc = subprocess.Popen([sys.executable, "-m", "vsl_lab.cli", "serve"], env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     cwd=ROOT)
        for _ in range(600):
            try:
                if httpx.get(f"{self.url}/api/v1/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("server did not start")

    def rss_mb(self) -> float:
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        return float("nan")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(60)


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, round(q * (len(values) - 1)))]


def bench_queries(client: httpx.Client, repeats: int) -> None:
    queries = [
        {"filter": "kind = 'impact' and covering = 'foam' and hic15 < 0.02", "sort": "-hic15"},
        {"filter": "kind = 'motion' and controller = 'PDESO'", "sort": "tip_deflection_rms_mm"},
        {"filter": "peak_force_n > 50", "sort": "-peak_force_n"},
        {"filter": "", "sort": "-id"},
    ]
    for q in queries:
        for _ in range(5):  # warm the page cache and the plan cache
            client.get("/api/v1/runs", params={**q, "limit": 50}).raise_for_status()
        lat = []
        cursor = None
        for i in range(repeats):
            params = {**q, "limit": 50}
            if cursor and i % 2:
                params["cursor"] = cursor
            t0 = time.perf_counter()
            r = client.get("/api/v1/runs", params=params)
            lat.append((time.perf_counter() - t0) * 1e3)
            r.raise_for_status()
            cursor = r.json()["next_cursor"]
        print(f"  {q['filter'] or '(no filter)'!r:<58} sort {q['sort']:<24} "
              f"median {statistics.median(lat):6.1f} ms  p99 {pct(lat, 0.99):6.1f} ms")


def wait_done(client: httpx.Client, ids: list[int]) -> None:
    pending = set(ids)
    while pending:
        for item_id in list(pending):
            if client.get(f"/api/v1/queue/items/{item_id}").json()["state"] in (
                    "completed", "failed", "aborted"):
                pending.discard(item_id)
        time.sleep(0.05)


def bench_throughput(client: httpx.Client, n: int) -> float:
    spec = {"kind": "impact", "record_s": 0.05}
    t0 = time.perf_counter()
    ids = [client.post("/api/v1/queue/items", json={**spec, "seed": i}).json()["id"]
           for i in range(n)]
    wait_done(client, ids)
    return n / (time.perf_counter() - t0)


def bench_sse_latency(server: Server, repeats: int) -> list[float]:
    latencies = []
    headers = {"Authorization": f"Bearer {TOKEN}"}
    with httpx.Client(base_url=server.url, headers=headers, timeout=30) as c:
        for _ in range(repeats):
            got: dict[str, float] = {}
            ready = threading.Event()
            target: dict[str, int] = {}

            def listen(got: dict[str, float] = got, ready: threading.Event = ready,
                       target: dict[str, int] = target) -> None:
                with httpx.stream("GET", f"{server.url}/api/v1/events", headers=headers,
                                  params={"max_seconds": 10}, timeout=30) as r:
                    ready.set()
                    event = None
                    for line in r.iter_lines():
                        if line.startswith("event: "):
                            event = line[7:]
                        elif line.startswith("data: ") and event == "progress":
                            data = json.loads(line[6:])
                            if data.get("item_id") == target.get("id"):
                                got["t"] = time.perf_counter()
                                return

            th = threading.Thread(target=listen)
            th.start()
            ready.wait(10)
            time.sleep(0.05)
            t0 = time.perf_counter()
            target["id"] = c.post("/api/v1/queue/items", json={"kind": "motion"}).json()["id"]
            th.join(15)
            if "t" in got:
                latencies.append((got["t"] - t0) * 1e3)
            wait_done(c, [target["id"]])
    return latencies


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100_000)
    parser.add_argument("--completed", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "bench.sqlite3"
        url = f"sqlite:///{db}"
        upgrade(url)
        t0 = time.perf_counter()
        populate(url, args.runs)
        print(f"populated {args.runs} runs in {time.perf_counter() - t0:.1f} s")
        server = Server(db)
        try:
            with httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {TOKEN}"},
                              timeout=60) as client:
                print(f"1. filtered, sorted page of 50 over {args.runs} runs "
                      f"({args.repeats} requests each; target p99 ≤ 50 ms):")
                bench_queries(client, args.repeats)
                rate = bench_throughput(client, 100)
                print(f"2. queue throughput, short impact runs over HTTP: {rate:.1f} runs/s")
                lat = bench_sse_latency(server, 15)
                print(f"3. submit → first SSE progress event: median {statistics.median(lat):.0f}"
                      f" ms, max {max(lat):.0f} ms ({len(lat)} runs)")
                print(f"4. server memory over {args.completed} completed runs:")
                done = 0
                step = max(1, args.completed // 5)
                while done < args.completed:
                    n = min(step, args.completed - done)
                    ids = [it["id"] for it in client.post("/api/v1/queue/batch", json={
                        "items": [{"kind": "impact", "record_s": 0.05, "seed": done + i}
                                  for i in range(n)]}).json()["items"]]
                    wait_done(client, ids)
                    done += n
                    print(f"   after {done:5d} runs: RSS {server.rss_mb():.1f} MB")
        finally:
            server.stop()


if __name__ == "__main__":
    main()
