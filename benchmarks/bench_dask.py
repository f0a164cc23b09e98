"""Benchmark of sweeps on Dask, side by side: through the server (one worker vs a local Dask
cluster of 2 workers) and the library call (a local process pool vs a Dask executor).

Targets (issue 12): 2 000 impact simulations through the server ≥ 1.6× faster on Dask with 2
workers than on one worker (2 cores); the library on a Dask executor ≥ 90 % of the throughput
of ``simulate_many``/``simulate_impacts`` on their own process pool.

Through the server: a real ``vsl-lab serve`` per configuration, each with a new database and
series store; a warm-up batch, then the items are queued while the queue is paused (the
interlock simulates each at submission; that time is printed apart), and timed from resume to
the last stored run.

Also printed: the server process's own CPU per item (claiming, storing, HTTP polling of this
script), which on 2 cores competes with the cluster's workers; and the bare cluster running
the same items without the server (``--cluster``), the ceiling of any speed-up through it.

Run:  python benchmarks/bench_dask.py [--items 2000] [--motion 200] [--skip-server] [--cluster]
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "vsl_bench_token_0123456789abcdef"
API = "/api/v1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    def __init__(self, tmp: Path, **env: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        full = {**os.environ, "VSL_LAB_DATABASE_URL": f"sqlite:///{tmp / 'lab.sqlite3'}",
                "VSL_LAB_PORT": str(self.port), "VSL_LAB_VIEWER_ENABLED": "false",
                "VSL_LAB_BOOTSTRAP_TOKEN": TOKEN, "VSL_LAB_LOG_LEVEL": "warning", **env}
        self.log = (tmp / "server.log").open("wb")
        self.proc = subprocess.Popen([sys.executable, "-m", "vsl_lab.cli", "serve"], env=full,
                                     stdout=self.log, stderr=subprocess.STDOUT, cwd=ROOT)
        for _ in range(1200):
            try:
                if httpx.get(f"{self.url}{API}/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("server did not start")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(120)
        self.log.close()


def _finished(c: httpx.Client) -> int:
    r = c.get(f"{API}/runs", params={"filter": "status != 'running'", "limit": 1})
    return int(r.json()["count"])


def _cpu_s(pid: int) -> float:
    """CPU seconds of the server process itself (not of its cluster's processes)."""
    import psutil

    t = psutil.Process(pid).cpu_times()
    return float(t.user + t.system)


def _run_items(c: httpx.Client, specs: list[dict], done_before: int,
               pid: int) -> tuple[float, float, float]:
    """Queue ``specs`` while paused, then resume: (submission s, run s, server CPU s)."""
    c.post(f"{API}/queue/pause").raise_for_status()
    t0 = time.perf_counter()
    for start in range(0, len(specs), 1000):
        c.post(f"{API}/queue/batch", json={"items": specs[start:start + 1000]}
               ).raise_for_status()
    t1 = time.perf_counter()
    cpu0 = _cpu_s(pid)
    c.post(f"{API}/queue/resume").raise_for_status()
    while _finished(c) < done_before + len(specs):
        time.sleep(0.25)  # a poll costs the server a request: few, so as not to slow it
    return t1 - t0, time.perf_counter() - t1, _cpu_s(pid) - cpu0


def bench_server(n_items: int) -> None:
    specs = [{"kind": "impact", "seed": i, "impact_speed_m_s": round(0.1 + 0.4 * (i % 97) / 96,
                                                                     4)} for i in range(n_items)]
    configs = {"one worker (serve)": {},
               "Dask, 2 local workers": {"VSL_LAB_COMPUTE": "local-dask",
                                         "VSL_LAB_COMPUTE_WORKERS": "2"}}
    rates = {}
    print(f"{n_items} impact simulations through the server (runs/s from resume to the last "
          "stored run)")
    for label, env in configs.items():
        with tempfile.TemporaryDirectory() as d:
            srv = Server(Path(d), **env)
            try:
                with httpx.Client(base_url=srv.url, timeout=600,
                                  headers={"Authorization": f"Bearer {TOKEN}"}) as c:
                    _run_items(c, specs[:40], 0, srv.proc.pid)  # warm-up: caches, cluster
                    submit_s, run_s, cpu_s = _run_items(c, specs, 40, srv.proc.pid)
                    failed = c.get(f"{API}/runs", params={"filter": "status != 'completed'",
                                                          "limit": 1}).json()["count"]
            finally:
                srv.stop()
        rates[label] = n_items / run_s
        print(f"  {label:24s} {rates[label]:7.1f} runs/s  ({run_s:6.1f} s; submission "
              f"{submit_s:5.1f} s; not completed: {failed}; the server process's own CPU "
              f"{1e3 * cpu_s / n_items:.1f} ms per item)")
    one, dask = rates.values()
    print(f"  speed-up on Dask: {dask / one:.2f}× (target ≥ 1.6×); load average now "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


def bench_cluster(n_items: int) -> None:
    """The items the server hands to the cluster, without the server: ``simulate_items`` in
    one process vs on a LocalCluster of 2 workers (tasks of ``ITEMS_PER_TASK``)."""
    from distributed import Client, LocalCluster

    from vsl_lab.rig.simulated import SimulatedRig
    from vsl_lab.services.compute import ITEMS_PER_TASK, RigContext, simulate_items

    rig = SimulatedRig()
    items = [({"kind": "impact", "seed": i, "impact_speed_m_s": round(
        0.1 + 0.4 * (i % 97) / 96, 4)}, "impact", i + 1) for i in range(n_items)]
    tasks = [items[i:i + ITEMS_PER_TASK] for i in range(0, n_items, ITEMS_PER_TASK)]
    print(f"\nthe bare cluster: {n_items} items (the check at start, the simulation, the "
          "Parquet file), no server")
    with tempfile.TemporaryDirectory() as d:
        context = RigContext(rig.params, rig.limits, 0.01, None, 0.05, 0.25, d)
        simulate_items(context, items[:8])  # warm-up
        t0 = time.perf_counter()
        for task in tasks:
            simulate_items(context, task)
        one = n_items / (time.perf_counter() - t0)
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address=None) as cluster, \
                Client(cluster) as client:
            client.gather(client.map(simulate_items, [context] * 4, tasks[:4], pure=False))
            t0 = time.perf_counter()
            client.gather(client.map(simulate_items, [context] * len(tasks), tasks,
                                     pure=False))
            two = n_items / (time.perf_counter() - t0)
        plain = _two_plain_processes(context, tasks)
    print(f"  one process {one:7.1f} items/s   LocalCluster 2 × 1 thread {two:7.1f} items/s   "
          f"{two / one:.2f}× (load average {os.getloadavg()[0]:.1f})")
    print(f"  the machine's own ceiling: the same tasks split over 2 plain processes "
          f"(multiprocessing, no Dask) {plain:7.1f} items/s   {plain / one:.2f}×")


def _run_tasks(context: Any, tasks: list) -> None:
    from vsl_lab.services.compute import simulate_items

    for task in tasks:
        simulate_items(context, task)


def _two_plain_processes(context: Any, tasks: list) -> float:
    """Items/s of ``tasks`` halved over two spawned processes (each warmed up first): what
    two cores give this workload without any scheduler, the ceiling of any speed-up."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(2) as pool:
        pool.starmap(_run_tasks, [(context, tasks[:2]), (context, tasks[2:4])])  # warm-up
        t0 = time.perf_counter()
        pool.starmap(_run_tasks, [(context, tasks[0::2]), (context, tasks[1::2])])
        return sum(len(t) for t in tasks) / (time.perf_counter() - t0)


def bench_library(n_impacts: int, n_motion: int) -> None:
    from distributed import Client, LocalCluster

    from vsl import MotionExperiment, simulate_many
    from vsl.impact import ImpactExperiment, simulate_impacts

    impacts = [ImpactExperiment(seed=i, impact_speed_m_s=0.1 + 0.4 * (i % 97) / 96)
               for i in range(n_impacts)]
    motions = [MotionExperiment(controller="PDESODF", seed=i) for i in range(n_motion)]
    print(f"\nthe library: runs/s on a local process pool ({os.cpu_count()} processes) vs a "
          "Dask executor (LocalCluster, 2 workers × 1 thread)")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        executor = client.get_executor()
        for label, fn, exps in (("simulate_impacts", simulate_impacts, impacts),
                                ("simulate_many (motion)", simulate_many, motions)):
            for metrics_only in (False, True):
                rates = []
                for kw in ({}, {"executor": executor}):
                    fn(exps[:8], metrics_only=metrics_only, **kw)  # warm-up
                    t0 = time.perf_counter()
                    fn(exps, metrics_only=metrics_only, **kw)
                    rates.append(len(exps) / (time.perf_counter() - t0))
                what = f"{label}{', metrics only' if metrics_only else ''}"
                print(f"  {what:38s} pool {rates[0]:7.1f}/s   Dask {rates[1]:7.1f}/s   "
                      f"{100 * rates[1] / rates[0]:5.1f} % (target ≥ 90 %)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=2000)
    ap.add_argument("--motion", type=int, default=200)
    ap.add_argument("--skip-server", action="store_true")
    ap.add_argument("--skip-library", action="store_true")
    ap.add_argument("--cluster", action="store_true",
                    help="also the bare cluster on the same items, without the server")
    args = ap.parse_args()
    if args.cluster:
        bench_cluster(args.items)
    if not args.skip_server:
        bench_server(args.items)
    if not args.skip_library:
        bench_library(args.items, args.motion)


if __name__ == "__main__":
    main()
