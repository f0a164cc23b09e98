"""Benchmark of scaling out the API: 50 clients against ``vsl-lab serve`` (one process) and
against ``vsl-lab api --processes 2`` + one ``vsl-lab worker``, side by side, on one SQLite
database of 20 000 runs (a real server per configuration, on 127.0.0.1).

Each client loops without pause over the mix of ``load_test.py``: filtered run pages (50 %),
series downloads (25 %), a 1 s events stream (10 %) and short impact submissions (15 %) that
the worker runs meanwhile. Prints, per configuration, requests/s, errors, the median and
p99 latency per endpoint, and the servers' and clients' CPU time per request (less sensitive
to other load on the machine than requests/s); with ``--repeats`` > 1, the medians over the
repeats. Each configuration first runs the same mix for ``--warmup`` seconds, not counted: a
process's first interlock check loads the compiled simulator (about a second), which is not
steady state.

Targets (issue 12): 0 errors; p99 of a filtered page ≤ 200 ms and ≥ 2× the one process's
throughput. Note: the clients run in this process on the same cores as the servers.

With ``--worker-nice N`` a third configuration runs the worker as ``vsl-lab worker --rig sim
--nice N`` (lower CPU priority: the API answers first, the simulated items wait), reported
beside the one without it.

Run:  python benchmarks/bench_scale.py [--clients 50] [--seconds 60] [--repeats 1]
                                       [--worker-nice N]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.vsl_lab.conftest import ServerProcess  # noqa: E402

from benchmarks.bench_server import TOKEN, populate  # noqa: E402
from benchmarks.load_test import client_loop, pct  # noqa: E402
from vsl_lab.db.migrate import upgrade  # noqa: E402

PAGE = "GET /runs (filtered page)"
SERVE, SCALED = "serve (1 process)", "api × 2 + 1 worker"


def configs(worker_nice: int) -> tuple[str, ...]:
    """The configurations compared: serve, api × 2 + worker, and that with a niced worker."""
    return (SERVE, SCALED, *([f"{SCALED} (nice {worker_nice})"] if worker_nice else []))


def _start(config: str, db: Path, tmp: Path) -> list[ServerProcess]:
    if config == SERVE:
        procs = [ServerProcess(db, tmp / "serve.log")]
    else:
        nice = ("--nice", config.rsplit("nice ", 1)[1].rstrip(")")) if "nice" in config else ()
        api = ServerProcess(db, tmp / "api.log", "api", ("--processes", "2"))
        worker = ServerProcess(db, tmp / "worker.log", "worker", ("--rig", "sim", *nice))
        procs = [api, worker]
    for p in procs:
        p.env["VSL_LAB_LOG_LEVEL"] = "error"
        p.env["VSL_LAB_BOOTSTRAP_TOKEN"] = TOKEN  # the token load_test's clients send
        p.start()
    return procs


async def _load(url: str, clients: int, seconds: float, run_ids: list[int]
                ) -> tuple[float, dict[str, list[float]], dict[str, int]]:
    stats: dict[str, list[float]] = defaultdict(list)
    errors: dict[str, int] = defaultdict(int)
    t0 = time.perf_counter()
    await asyncio.gather(*(client_loop(url, seconds, i, run_ids, stats, errors)
                           for i in range(clients)))
    return time.perf_counter() - t0, stats, errors


def _runs_with_series(url: str) -> list[int]:
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"},
                      timeout=120) as c:
        r = c.post("/api/v1/queue/batch", json={"items": [
            {"kind": "motion", "seed": i} for i in range(5)]})
        r.raise_for_status()
        items = r.json()["items"]
        ids = []
        for it in items:
            while (s := c.get(f"/api/v1/queue/items/{it['id']}").json())["state"] != "completed":
                time.sleep(0.1)
            ids.append(int(s["run_id"]))
        return ids


def _cpu_s(pid: int) -> float:
    """CPU time [s] of process ``pid`` and its children (Linux /proc; 0 elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return 0.0
    own = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return own + sum(_cpu_s(int(k)) for k in kids)


def one(config: str, template: Path, clients: int, seconds: float,
        warmup_s: float = 0.0) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        db = tmp / "lab.sqlite3"
        shutil.copy(template, db)
        procs = _start(config, db, tmp)
        try:
            run_ids = _runs_with_series(procs[0].url)
            if warmup_s > 0:
                asyncio.run(_load(procs[0].url, clients, warmup_s, run_ids))
            cpu0, mine0 = [_cpu_s(p.pid) for p in procs], time.process_time()
            wall, stats, errors = asyncio.run(_load(procs[0].url, clients, seconds, run_ids))
            cpu = [_cpu_s(p.pid) - c for p, c in zip(procs, cpu0, strict=True)]
            mine = time.process_time() - mine0
        finally:
            for p in procs:
                p.stop()
    total = sum(len(v) for v in stats.values())
    print(f"  {config}: {total} requests in {wall:.0f} s = {total / wall:.0f}/s, "
          f"{sum(errors.values())} errors; CPU per request: servers "
          f"{sum(cpu) / total * 1e3:.1f} ms ({' + '.join(f'{c / total * 1e3:.1f}' for c in cpu)}"
          f"), clients {mine / total * 1e3:.1f} ms; server CPU {sum(cpu) / wall:.2f} s/s")
    for name, lat in sorted(stats.items()):
        print(f"    {name:<28} n={len(lat):6d}  errors={errors[name]:3d}  "
              f"median {statistics.median(lat):7.1f} ms  p99 {pct(lat, 0.99):7.1f} ms")
    page = stats.get(PAGE, [0.0])
    return {"rps": total / wall, "errors": float(sum(errors.values())),
            "page_median": statistics.median(page), "page_p99": pct(page, 0.99),
            "cpu_ms": sum(cpu) / total * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--runs", type=int, default=20_000, help="runs in the database")
    ap.add_argument("--warmup", type=float, default=5.0,
                    help="seconds of the mix before each measurement, not counted")
    ap.add_argument("--worker-nice", type=int, default=0, choices=range(20), metavar="N",
                    help="also run api × 2 + a worker started with --nice N (0: do not)")
    args = ap.parse_args()
    compared = configs(args.worker_nice)
    with tempfile.TemporaryDirectory() as d:
        template = Path(d) / "template.sqlite3"
        upgrade(f"sqlite:///{template}")
        populate(f"sqlite:///{template}", args.runs)
        results: dict[str, list[dict[str, float]]] = {c: [] for c in compared}
        for r in range(args.repeats):
            print(f"repeat {r + 1} of {args.repeats}: {args.clients} clients × "
                  f"{args.seconds:.0f} s (after {args.warmup:g} s of warm-up), {args.runs} "
                  "runs in the database")
            for config in compared:
                results[config].append(one(config, template, args.clients, args.seconds,
                                           args.warmup))
    print(f"\nmedians over {args.repeats} repeat(s):")
    med = {c: {k: statistics.median(x[k] for x in rs) for k in rs[0]}
           for c, rs in results.items()}
    for config, m in med.items():
        print(f"  {config:30s} {m['rps']:6.0f} requests/s  errors {m['errors']:.0f}  "
              f"filtered page median {m['page_median']:6.1f} ms, p99 {m['page_p99']:6.1f} ms"
              f"  server CPU {m['cpu_ms']:.1f} ms/request")
    base = med[SERVE]["rps"]
    for config in compared[1:]:
        print(f"  {config}: throughput {med[config]['rps'] / base:.2f}× serve's (target ≥ 2×);"
              f" filtered page p99 {med[config]['page_p99']:.0f} ms (target ≤ 200 ms)")


if __name__ == "__main__":
    main()
