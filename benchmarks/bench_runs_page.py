"""Benchmark of the dashboard's runs page on 100 000 runs, a real server on 127.0.0.1.

Prints the median (and p90) of what the runs page asks (issue 21 item 1; target: a filtered,
sorted page in < 300 ms):
1. a filtered, sorted page of 20 by number (``offset``), as ``#/runs?…&page=N`` asks it:
   page 1, page 50 and the last page;
2. the export of every matching run, CSV and Parquet (streamed), with the rows per second;
3. adding a tag to every run a filter matches (``POST /runs/tags``).

Run:  python benchmarks/bench_runs_page.py [--runs 100000] [--repeats 30]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import httpx

from benchmarks.bench_server import TOKEN, Server, pct, populate
from vsl_lab.db.migrate import upgrade

FILTER = "kind = 'impact' and covering = 'foam' and hic15 < 0.02"
LIMIT = 20


def timed(call: Callable[[], httpx.Response], repeats: int, warm: int = 3) -> list[float]:
    for _ in range(warm):  # warm the page cache and the plan cache
        call().raise_for_status()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call().raise_for_status()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def line(what: str, ms: list[float]) -> str:
    return f"  {what:<58} median {statistics.median(ms):7.1f} ms  p90 {pct(ms, 0.9):7.1f} ms"


def bench_pages(client: httpx.Client, repeats: int) -> None:
    for flt, sort in [(FILTER, "-hic15"), ("kind = 'motion'", "tip_deflection_rms_mm"),
                      ("", "-id")]:
        count = client.get("/api/v1/runs", params={"filter": flt, "limit": 1}).json()["count"]
        last = max(1, -(-count // LIMIT))
        print(f"  {flt or '(no filter)'!r} sort {sort}: {count} runs, {last} pages")
        for page in sorted({1, min(50, last), last}):
            params = {"filter": flt, "sort": sort, "limit": LIMIT, "offset": (page - 1) * LIMIT}
            ms = timed(lambda p=params: client.get("/api/v1/runs", params=p), repeats)
            print(line(f"page {page}", ms))


def bench_export(client: httpx.Client, repeats: int) -> None:
    for flt in (FILTER, ""):
        for fmt in ("csv", "parquet"):
            params = {"format": fmt, "filter": flt, "sort": "-id"}
            n = int(client.get("/api/v1/runs/export", params=params).headers["x-total-count"])
            ms = timed(lambda p=params: client.get("/api/v1/runs/export", params=p), repeats,
                       warm=1)
            rate = n / (statistics.median(ms) / 1e3)
            print(line(f"{fmt:<7} {n:6d} runs of {flt or '(no filter)'!r}"[:58], ms) +
                  f"  ≈ {rate:,.0f} rows/s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "bench.sqlite3"
        url = f"sqlite:///{db}"
        upgrade(url)
        populate(url, args.runs)
        server = Server(db)
        try:
            with httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {TOKEN}"},
                              timeout=300) as client:
                print(f"1. a filtered, sorted page of {LIMIT} by number over {args.runs} runs "
                      f"({args.repeats} requests each; target < 300 ms):")
                bench_pages(client, args.repeats)
                print("2. export of every matching run (streamed):")
                bench_export(client, max(3, args.repeats // 10))
                t0 = time.perf_counter()
                n = client.post("/api/v1/runs/tags", json={
                    "filter": FILTER, "add": ["bench"]}).raise_for_status().json()["count"]
                print(f"3. tag every run of {FILTER!r}: {n} runs in "
                      f"{(time.perf_counter() - t0) * 1e3:.0f} ms")
        finally:
            server.stop()


if __name__ == "__main__":
    main()
