"""Benchmark of Compare with many chosen runs (issue 21 item 4: 200 runs draw in < 2 s).

A real server with 200 impact runs (the paper's four groups × 50 speeds from 0.2 to 0.5 m/s);
headless Chromium (/usr/bin/chromium) opens ``#/compare?ids=…`` with all 200 chosen and waits
until the page has drawn every chart (``window.vsl.ready``, then one animation frame).

Prints the median time from the address change to the drawn page, its range, and how many
charts it drew.

Run:  python benchmarks/bench_compare.py [--runs 200] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.vsl_lab.conftest import ADMIN, ServerProcess

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]
REQUESTS = """(t0) => {
  const r = performance.getEntriesByType('resource').filter((e) => e.startTime >= t0);
  const cmp = r.find((e) => e.name.includes('/runs/compare'));
  const ser = r.filter((e) => e.name.includes('/series'));
  const span = ser.length ? Math.max(...ser.map((e) => e.responseEnd))
    - Math.min(...ser.map((e) => e.startTime)) : 0;
  return [cmp ? cmp.duration : 0, span, ser.length]; }"""
"""(GET /runs/compare [ms], first to last byte of the series requests [ms], how many)."""
GROUPS = [(m, c) for c in ("rigid", "foam") for m in ("CSL", "VSL")]


def make_runs(srv: ServerProcess, n: int) -> list[int]:
    """``n`` impact runs spread over the four groups; their ids."""
    per = max(1, n // len(GROUPS))
    specs = [{"kind": "impact", "link_mode": m, "covering": c,
              "impact_speed_m_s": round(0.2 + 0.3 * k / max(1, per - 1), 4),
              "force_threshold_n": 1.0 if c == "foam" else 5.0}
             for m, c in GROUPS for k in range(per)][:n]
    with srv.client() as c:
        r = c.post("/api/v1/queue/batch", json={"items": specs}, timeout=600)
        assert r.status_code in (201, 202), r.text
        deadline = time.monotonic() + 900
        done = "kind = 'impact' and status = 'completed'"
        while (count := c.get("/api/v1/runs", params={"filter": done, "limit": 1}).json()[
                "count"]) < len(specs):
            assert time.monotonic() < deadline, f"only {count} of {len(specs)} runs completed"
            time.sleep(0.5)
        rows = c.get("/api/v1/runs", params={"filter": done, "limit": 1000}).json()
    return sorted(r["id"] for r in rows["items"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        srv = ServerProcess(Path(tmp) / "lab.sqlite3", Path(tmp) / "server.log")
        srv.env["VSL_LAB_VIEWER_ENABLED"] = "false"
        srv.start()
        try:
            ids = make_runs(srv, args.runs)
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                             args=CHROMIUM_ARGS)
                ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
                ctx.add_init_script(f"sessionStorage.setItem('vsl_token', '{ADMIN}')")
                page = ctx.new_page()
                page.goto(srv.url + "/#/runs")
                page.wait_for_function("window.vsl && window.vsl.page === 'runs'")
                times, charts, parts = [], 0, []
                for _ in range(args.repeats):
                    page.evaluate("window.vsl.ready = false; performance.clearResourceTimings()")
                    start = page.evaluate(
                        "(ids) => { const t = performance.now(); "
                        "location.hash = `#/compare?ids=${ids}`; return t; }",
                        ",".join(map(str, ids)))
                    page.wait_for_function("window.vsl.ready === true && window.vsl.page === "
                                           "'compare'", timeout=120_000)
                    end = page.evaluate("new Promise((r) => requestAnimationFrame(() => "
                                        "r(performance.now())))")
                    times.append((end - start) / 1e3)
                    parts.append(page.evaluate(REQUESTS, start))
                    charts = page.evaluate("Object.keys(window.vsl.plots).length")
                    assert len(page.evaluate("window.vsl.compared")) == len(ids)
                    page.evaluate("location.hash = '#/runs'")
                    page.wait_for_function("window.vsl.page === 'runs'")
                browser.close()
        finally:
            srv.stop()
    print(f"Compare of {len(ids)} chosen runs: drawn in {statistics.median(times):.2f} s "
          f"(median of {args.repeats}; {min(times):.2f}–{max(times):.2f} s; target < 2 s), "
          f"{charts} charts; of which GET /runs/compare "
          f"{statistics.median(p[0] for p in parts):.0f} ms and the {parts[-1][2]} series "
          f"{statistics.median(p[1] for p in parts):.0f} ms (medians)")


if __name__ == "__main__":
    main()
