"""E-STOP latency while one viewer token hammers the expensive routes (issue 19, finding 6).

A real ``vsl-lab serve`` on 127.0.0.1 with a temporary database: two excitation runs and a
calibration of them, then the operator's e-stop (and reset) ``--estops`` times idle, and again
while ``--connections`` connections of one viewer token loop on ``GET /calibrations/{id}/fit``
(and compare, series, the lists). Prints the e-stop medians (round trip as the operator sees
it, and ``answered_after_s`` as the server counts it from the request's arrival), how many of
the viewer's requests were answered and how many refused with 429.

Run:  python benchmarks/bench_estop_load.py [--connections 40] [--budget 4]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import httpx

TOKEN = "vsl_benchmark_token_0123456789abcdef"
ROOT = Path(__file__).resolve().parents[1]
API = "/api/v1"
EXCITE = {"kind": "excitation", "multisine_s": 1.5, "rest_s": 0.2, "settle_s": 0.2,
          "moves_rad": [0.6, -0.6], "v_max_rad_s": 0.7,
          "imperfections": {"coulomb_friction_nm": 0.035, "strain_gauge_noise_m": 0.0}}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_item(c: httpx.Client, item_id: int, timeout_s: float = 300) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        item = c.get(f"{API}/queue/items/{item_id}").json()
        if item["state"] not in ("queued", "running"):
            return dict(item)
        time.sleep(0.1)
    raise RuntimeError(f"item {item_id} did not finish")


def prepare(c: httpx.Client) -> tuple[list[str], str]:
    """Runs and a calibration; returns the viewer's paths and an operator token."""
    items = c.post(f"{API}/queue/batch", json={"items": [
        {**EXCITE, "stiffness_levels_n_per_m": [k], "seed": i}
        for i, k in enumerate((600.0, 3900.0))]}).json()["items"]
    runs = [wait_item(c, it["id"])["run_id"] for it in items]
    cal = c.post(f"{API}/calibrations", json={"run_ids": runs,
                                              "fit": ["coulomb_friction_nm"]}).json()
    assert wait_item(c, cal["item_id"])["state"] == "completed"
    paths = [f"{API}/calibrations/{cal['id']}/fit?run_id={r}" for r in runs]
    paths += [f"{API}/runs/compare?ids={runs[0]},{runs[1]}", f"{API}/runs/{runs[0]}/series",
              f"{API}/calibrations", f"{API}/runs"]
    operator = c.post(f"{API}/tokens", json={"name": "op", "role": "operator"}).json()["token"]
    return paths, operator


def estops(url: str, token: str, n: int) -> tuple[float, float, Counter[int]]:
    """Medians of the round trip and of ``answered_after_s`` [s], and the statuses."""
    trips, served, statuses = [], [], Counter[int]()
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"},
                      timeout=120) as c:
        for _ in range(n):
            t0 = time.monotonic()
            r = c.post(f"{API}/rig/estop")
            trips.append(time.monotonic() - t0)
            statuses[r.status_code] += 1
            if r.status_code == 200:
                served.append(r.json().get("answered_after_s") or float("nan"))
            c.post(f"{API}/rig/reset")
    return (statistics.median(trips), statistics.median(served) if served else float("nan"),
            statuses)


def hammer(url: str, token: str, paths: list[str], stop: threading.Event,
           statuses: Counter[int], i: int) -> None:
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"},
                      timeout=120) as c:
        k = i
        while not stop.is_set():
            statuses[c.get(paths[k % len(paths)]).status_code] += 1
            k += 1


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connections", type=int, default=40)
    ap.add_argument("--estops", type=int, default=7)
    ap.add_argument("--budget", type=int, default=4,
                    help="VSL_LAB_EXPENSIVE_REQUESTS_PER_TOKEN (large: no budget)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        env = {**os.environ, "VSL_LAB_DATABASE_URL": f"sqlite:///{tmp}/lab.sqlite3",
               "VSL_LAB_PORT": str(port), "VSL_LAB_VIEWER_ENABLED": "false",
               "VSL_LAB_BOOTSTRAP_TOKEN": TOKEN, "VSL_LAB_LOG_LEVEL": "warning",
               "VSL_LAB_EXPENSIVE_REQUESTS_PER_TOKEN": str(args.budget)}
        with open(f"{tmp}/server.log", "wb") as log:
            proc = subprocess.Popen([sys.executable, "-m", "vsl_lab.cli", "serve"], env=env,
                                    cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 60
            while True:
                try:
                    if httpx.get(f"{url}{API}/health", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    if time.monotonic() > deadline:
                        raise
                time.sleep(0.2)
            with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"},
                              timeout=120) as c:
                paths, operator = prepare(c)
                viewer = c.post(f"{API}/tokens", json={"name": "v", "role": "viewer"}
                                ).json()["token"]
                c.post(f"{API}/queue/resume")
            idle = estops(url, operator, args.estops)
            stop, viewer_statuses = threading.Event(), Counter[int]()
            threads = [threading.Thread(target=hammer, daemon=True,
                                        args=(url, viewer, paths, stop, viewer_statuses, i))
                       for i in range(args.connections)]
            for t in threads:
                t.start()
            time.sleep(2.0)  # let the load build
            loaded = estops(url, operator, args.estops)
            stop.set()
            for t in threads:
                t.join(120)
        finally:
            proc.terminate()
            proc.wait(30)
    print(f"e-stop, idle:   median round trip {1000 * idle[0]:.0f} ms, answered_after_s "
          f"{1000 * idle[1]:.0f} ms, statuses {dict(idle[2])}")
    print(f"e-stop, loaded: median round trip {1000 * loaded[0]:.0f} ms, answered_after_s "
          f"{1000 * loaded[1]:.0f} ms, statuses {dict(loaded[2])} "
          f"({args.connections} viewer connections, budget {args.budget})")
    print(f"viewer: {dict(viewer_statuses)}")


if __name__ == "__main__":
    main()
