"""Benchmark of the dashboard and the 3D view.

Prints (medians):
1. time to first meaningful paint of the dashboard (rig panel filled) and of a run detail with a
   20 000-sample run (all six plots drawn), in headless Chromium (/usr/bin/chromium);
2. the scene update rate a connected viewer client receives during a live run (target 60 Hz)
   and the latency from a sample reaching the server to the client receiving the update.

Run:  python benchmarks/bench_dashboard.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.vsl_lab.conftest import ADMIN, ServerProcess, free_port
from tests.vsl_lab.viser_client import ViserClient, node_updates

from vsl_lab.lab import Lab
from vsl_lab.services import queue
from vsl_lab.services.auth import Principal
from vsl_lab.settings import Settings
from vsl_lab.specs import MotionSpec

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]


def paint_times(repeats: int) -> None:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        srv = ServerProcess(Path(tmp) / "lab.sqlite3", Path(tmp) / "server.log")
        srv.env["VSL_LAB_VIEWER_ENABLED"] = "false"
        srv.start()
        try:
            with srv.client() as c:
                item = c.post("/api/v1/queue/items", json={
                    "kind": "motion", "settle_s": 10.0 - 5.1416}).json()
                while (it := c.get(f"/api/v1/queue/items/{item['id']}").json())["state"] != \
                        "completed":
                    time.sleep(0.1)
                run = c.get(f"/api/v1/runs/{it['run_id']}").json()
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                             args=CHROMIUM_ARGS)
                dash, detail = [], []
                for _ in range(repeats):
                    ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
                    ctx.add_init_script(f"sessionStorage.setItem('vsl_token', '{ADMIN}')")
                    page = ctx.new_page()
                    page.goto(srv.url + "/#/new")
                    page.wait_for_function("document.querySelector('#rig-mode').textContent"
                                           " !== '–'")
                    dash.append(page.evaluate("performance.now()"))
                    page.close()
                    page = ctx.new_page()
                    page.goto(srv.url + f"/#/run/{run['id']}")
                    page.wait_for_function("window.vsl && window.vsl.ready === true")
                    page.evaluate("new Promise(r => requestAnimationFrame(() => r()))")
                    detail.append(page.evaluate("performance.now()"))
                    ctx.close()
                browser.close()
        finally:
            srv.stop()
    print(f"1. first meaningful paint: dashboard {statistics.median(dash):.0f} ms, run detail "
          f"with {run['n_samples']} samples × 10 channels {statistics.median(detail):.0f} ms "
          f"(median of {repeats})")


def viewer_rate(seconds: float = 3.0) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        lab = Lab(Settings(database_url=f"sqlite:///{Path(tmp) / 'v.sqlite3'}",
                           viewer_port=free_port(), bootstrap_token=ADMIN))
        lab.start()
        updates: list[float] = []
        latency: list[float] = []
        stop = threading.Event()
        assert lab.viewer is not None
        # a browser signs in with a ticket from the API before it sees any live state
        client = ViserClient(lab.viewer.server.get_port())
        client.sign_in(lab.viewer.tickets.issue(Principal(1, "admin", "admin")).secret)

        def listen() -> None:
            seen = 0
            while not stop.is_set():
                msgs = client.received(seen)
                seen += len(msgs)
                now = time.perf_counter()
                frames = {m["_sent_s"]: m for m in node_updates(msgs, "/arm/flex_a")}
                for sent, m in frames.items():  # one scene update may move several props
                    updates.append(now)
                    if sent is not None:
                        latency.append(m["_received_s"] - sent)
                time.sleep(0.002)

        th = threading.Thread(target=listen, daemon=True)
        th.start()
        time.sleep(1.0)
        sample_to_draw = []
        item = queue.submit(lab.factory, lab.bus, [MotionSpec(realtime=True)], "bench",
                            lab.rig.limits, lab.settings.hic_max)[0]
        lab.worker.notify()
        time.sleep(0.5)
        n0 = len(updates)
        f0 = lab.viewer.frames_sent
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            if lab.viewer.last_latency_s is not None:
                sample_to_draw.append(lab.viewer.last_latency_s)
            time.sleep(0.05)
        rate = (len(updates) - n0) / seconds
        drawn = (lab.viewer.frames_sent - f0) / seconds
        stop.set()
        th.join(2)
        client.close()
        lab.worker.abort()
        time.sleep(0.5)
        lab.stop()
        del item
    lat = latency[n0:]
    print(f"2. 3D view during a live run: scene drawn {drawn:.1f}/s, {rate:.1f} updates/s "
          f"reach the client (target 60);"
          f" sample → scene update {1e3 * statistics.median(sample_to_draw):.1f} ms, scene "
          f"update → client {1e3 * statistics.median(lat):.1f} ms (median; max "
          f"{1e3 * max(lat):.1f} ms)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    paint_times(args.repeats)
    viewer_rate()


if __name__ == "__main__":
    main()
