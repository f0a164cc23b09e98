"""Benchmark of the run page's timeline shared by the plots and the 3D view (issue 21 item 3).

A real server with the viewer and one rigid impact run; headless Chromium (/usr/bin/chromium)
opens its run page and "Open in 3D". The 3D view's own clock (the text it draws in its panel,
"t = … s · sample …", watched in its frame) and the plots' cursor are timed on one clock (the
browser's ``performance.timeOrigin + now()``, shared by both frames):

1. plots → 3D: the mouse moves the plots' cursor to a new time; the time until the 3D view
   shows that time;
2. 3D → plots: the view plays at ×0.01 through the contact; for each sample both showed, the
   plots' cursor's time minus the view's (positive: the plots later).

Prints medians and 95th percentiles. Run:  python benchmarks/bench_timeline.py [--moves 30]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.vsl_lab.conftest import ADMIN, ServerProcess, free_port

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
WATCH_CLOCK = """() => { window.__clock = []; const seen = new Set();
  new MutationObserver(() => {
    const m = /t = (-?\\d+\\.\\d+) s · sample/.exec(document.body.innerText);
    if (m && !seen.has(m[1])) { seen.add(m[1]);
      window.__clock.push([Number(m[1]), performance.timeOrigin + performance.now()]); }
  }).observe(document.body, { subtree: true, childList: true, characterData: true }); }"""


def pct(xs: list[float], q: float) -> float:
    return sorted(xs)[min(len(xs) - 1, int(q * len(xs)))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=30)
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        srv = ServerProcess(Path(tmp) / "lab.sqlite3", Path(tmp) / "server.log")
        srv.env["VSL_LAB_VIEWER_ENABLED"] = "true"
        srv.env["VSL_LAB_VIEWER_PORT"] = str(port := free_port())
        srv.start()
        try:
            with srv.client() as c:
                item = c.post("/api/v1/queue/items", json={
                    "kind": "impact", "covering": "rigid", "impact_speed_m_s": 0.31}).json()
                while (it := c.get(f"/api/v1/queue/items/{item['id']}").json())["state"] != \
                        "completed":
                    time.sleep(0.1)
                run = c.get(f"/api/v1/runs/{it['run_id']}").json()
            rate = run["sample_rate_hz"]
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                             args=CHROMIUM_ARGS)
                ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
                ctx.add_init_script(f"sessionStorage.setItem('vsl_token', '{ADMIN}')")
                page = ctx.new_page()
                page.goto(f"{srv.url}/#/run/{run['id']}")
                page.wait_for_function("window.vsl && window.vsl.ready === true")
                page.click("#open-3d")
                page.wait_for_selector("#link3d-state:has-text('linked')", timeout=60_000)
                frame = next(f for f in page.frames if f":{port}" in f.url)
                frame.get_by_text("· sample").first.wait_for(timeout=30_000)
                frame.evaluate(WATCH_CLOCK)
                over = page.locator(".plot[data-plot=force] .u-over")
                over.evaluate("(e) => e.scrollIntoView({block: 'end'})")
                box = over.bounding_box()
                to_3d = []
                for k in range(args.moves):
                    page.mouse.move(box["x"] + (0.1 + 0.8 * ((k * 7) % args.moves) / args.moves)
                                    * box["width"], box["y"] + box["height"] / 2)
                    sent = page.wait_for_function("window.vsl.cursorSentAt").json_value()
                    want = round(sent["t_s"] * rate) / rate
                    shown = frame.wait_for_function(
                        f"window.__clock.find((c) => Math.abs(c[0] - {want}) < 1e-7)",
                        timeout=30_000).json_value()
                    to_3d.append(shown[1] - sent["at"])
                    page.evaluate("window.vsl.cursorSentAt = null")
                page.mouse.move(5, 5)
                page.evaluate("window.vsl.timeline = []")
                frame.evaluate("window.__clock = []")
                with srv.client() as c:
                    cid = next(v["client_id"] for v in c.get("/api/v1/viewer/replay").json()[
                        "clients"] if v["run_id"] == run["id"])
                    c.post("/api/v1/viewer/replay", json={
                        "run_id": run["id"], "t_s": -0.002, "speed": 0.01, "playing": True,
                        "client_id": cid})
                time.sleep(4.0)
                plots = {round(e["t_s"] * rate): e["at"] for e in page.evaluate(
                    "window.vsl.timeline")}
                view = {round(t * rate): at for t, at in frame.evaluate("window.__clock")}
                to_plots = [plots[k] - view[k] for k in plots.keys() & view.keys()]
                browser.close()
        finally:
            srv.stop()
    print(f"1. plots → 3D: the view shows the cursor's time {statistics.median(to_3d):.0f} ms "
          f"after the cursor moved (median of {len(to_3d)}; 95th percentile "
          f"{pct(to_3d, 0.95):.0f} ms; target ≈ 100 ms)")
    print(f"2. 3D → plots, playing ×0.01: the plots' cursor shows a sample "
          f"{statistics.median(to_plots):+.0f} ms after the view (median of {len(to_plots)} "
          f"samples both showed; 95th percentile {pct(to_plots, 0.95):+.0f} ms)")


if __name__ == "__main__":
    main()
