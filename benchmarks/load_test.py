"""Load test: concurrent clients against a real server on 127.0.0.1, bounded in count and time.

Each client loops for ``--seconds`` over a mix: run queries with filters (50 %), time-series
downloads (25 %), a short events stream (10 %) and submissions of short impact tests (15 %).
Prints, per endpoint, the requests, errors, median and p99 latency. Only loopback traffic.

Run:  python benchmarks/load_test.py [--clients 50] [--seconds 60]
"""

from __future__ import annotations

import argparse
import asyncio
import random
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.bench_server import TOKEN, Server, populate
from vsl_lab.db.migrate import upgrade

QUERIES = ["kind = 'impact' and covering = 'foam' and hic15 < 0.02",
           "kind = 'motion' and controller = 'PDESO'", "peak_force_n > 50", ""]


async def client_loop(url: str, seconds: float, seed: int, run_ids: list[int],
                      stats: dict[str, list[float]], errors: dict[str, int]) -> None:
    rng = random.Random(seed)
    headers = {"Authorization": f"Bearer {TOKEN}"}
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=60) as c:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            x = rng.random()
            t0 = time.perf_counter()
            if x < 0.5:
                name = "GET /runs (filtered page)"
                r = await c.get("/api/v1/runs", params={"filter": rng.choice(QUERIES),
                                                        "sort": "-id", "limit": 50})
            elif x < 0.75:
                name = "GET /runs/{id}/series"
                r = await c.get(f"/api/v1/runs/{rng.choice(run_ids)}/series",
                                params={"decimate": rng.choice([1, 10, 100]),
                                        "channels": "q1_rad,tip_deflection_m"})
            elif x < 0.85:
                name = "GET /events (1 s stream)"
                async with c.stream("GET", "/api/v1/events",
                                    params={"max_seconds": 1}) as r:
                    async for _ in r.aiter_lines():
                        pass
            else:
                name = "POST /queue/items"
                r = await c.post("/api/v1/queue/items", json={
                    "kind": "impact", "record_s": 0.05, "seed": rng.randint(0, 10**6)})
            stats[name].append((time.perf_counter() - t0) * 1e3)
            if r.status_code >= 400:
                errors[name] += 1


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, round(q * (len(values) - 1)))]


async def run(clients: int, seconds: float) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "load.sqlite3"
        url = f"sqlite:///{db}"
        upgrade(url)
        populate(url, 20_000)
        server = Server(db)
        try:
            with httpx.Client(base_url=server.url, headers={
                    "Authorization": f"Bearer {TOKEN}"}, timeout=60) as c:
                items = c.post("/api/v1/queue/batch", json={"items": [
                    {"kind": "motion", "seed": i} for i in range(5)]}).json()["items"]
                run_ids = []
                for it in items:
                    while (s := c.get(f"/api/v1/queue/items/{it['id']}").json())["state"] != \
                            "completed":
                        await asyncio.sleep(0.1)
                    run_ids.append(s["run_id"])
            stats: dict[str, list[float]] = defaultdict(list)
            errors: dict[str, int] = defaultdict(int)
            t0 = time.perf_counter()
            await asyncio.gather(*(client_loop(server.url, seconds, i, run_ids, stats, errors)
                                   for i in range(clients)))
            wall = time.perf_counter() - t0
        finally:
            server.stop()
    total = sum(len(v) for v in stats.values())
    n_errors = sum(errors.values())
    print(f"{clients} clients for {wall:.0f} s: {total} requests ({total / wall:.0f}/s), "
          f"{n_errors} errors")
    for name, lat in sorted(stats.items()):
        print(f"  {name:<28} n={len(lat):6d}  errors={errors[name]:3d}  "
              f"median {statistics.median(lat):7.1f} ms  p99 {pct(lat, 0.99):7.1f} ms")
    return n_errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=60.0)
    args = parser.parse_args()
    if not 1 <= args.clients <= 500 or not 0 < args.seconds <= 600:
        parser.error("clients must be 1..500 and seconds 0..600")
    sys.exit(1 if asyncio.run(run(args.clients, args.seconds)) else 0)


if __name__ == "__main__":
    main()
