"""Regenerate the dashboard's screenshots in ``docs/img/`` (never edit them by hand).

- ``run-page-3d.png``: the run page of the paper's rigid VSL impact at 0.31 m/s, the 3D view
  opened with one click ("Open in 3D") and the plots' cursor at the contact force's peak;
- ``compare-paper-impacts.png``: Compare of the paper's four impact tests (CSL and VSL, rigid
  and foam, 0.31 m/s): the impacts by contact phase and the metrics;
- ``3d-view.png``: the 3D view's own page at the same moment (head, contact point, force).

A real server on a temporary database (simulated rig, the viewer on 127.0.0.1) and Debian's
Chromium (/usr/bin/chromium) through Playwright, as the browser tests use them.

    python docs/screenshots.py [--out docs/img]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.vsl_lab.conftest import ADMIN, ServerProcess, free_port  # noqa: E402

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
PAPER_IMPACTS = [{"kind": "impact", "link_mode": m, "covering": c, "impact_speed_m_s": 0.31}
                 for c in ("rigid", "foam") for m in ("CSL", "VSL")]
READY = "window.vsl && window.vsl.ready === true"


def paper_runs(srv: ServerProcess) -> list[dict]:
    """The paper's four impact tests, run on the simulated rig."""
    with srv.client() as c:
        r = c.post("/api/v1/queue/batch", json={"items": PAPER_IMPACTS}, timeout=300)
        assert r.status_code == 201, r.text
        runs = []
        deadline = time.monotonic() + 300
        for item in r.json()["items"]:
            while (it := c.get(f"/api/v1/queue/items/{item['id']}").json())["state"] != \
                    "completed":
                assert it["state"] in ("queued", "running") and time.monotonic() < deadline, it
                time.sleep(0.2)
            runs.append(c.get(f"/api/v1/runs/{it['run_id']}").json())
    return runs


def peak_time_s(srv: ServerProcess, run_id: int) -> float:
    with srv.client() as c:
        s = c.get(f"/api/v1/runs/{run_id}/series", params={"channels": "contact_force_n"}).json()
    force = s["channels"]["contact_force_n"]
    return float(s["t_s"][max(range(len(force)), key=force.__getitem__)])


def dismiss_notices(frame) -> None:
    """Close viser's "software WebGL" notice (headless Chromium renders in software)."""
    close = frame.locator(".mantine-Notification-root button, [class*=Notification] button")
    for i in range(close.count()):
        try:
            close.nth(i).click(timeout=2000)
        except Exception:  # gone meanwhile
            pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        srv = ServerProcess(Path(tmp) / "lab.sqlite3", Path(tmp) / "server.log")
        srv.env["VSL_LAB_VIEWER_ENABLED"] = "true"
        srv.env["VSL_LAB_VIEWER_PORT"] = str(free_port())
        srv.start()
        try:
            runs = paper_runs(srv)
            rigid_vsl = next(r for r in runs if (r["link_mode"], r["covering"]) == ("VSL",
                                                                                    "rigid"))
            t_peak = peak_time_s(srv, rigid_vsl["id"])
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                             args=CHROMIUM_ARGS)
                ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
                ctx.add_init_script(f"sessionStorage.setItem('vsl_token', '{ADMIN}')")
                page = ctx.new_page()
                ids = ",".join(str(r["id"]) for r in runs)
                page.goto(f"{srv.url}/#/compare?ids={ids}")
                page.wait_for_function(READY, timeout=120_000)
                page.evaluate("new Promise((r) => requestAnimationFrame(() => r()))")
                page.screenshot(path=str(args.out / "compare-paper-impacts.png"), full_page=True)

                page.goto(f"{srv.url}/#/run/{rigid_vsl['id']}")
                page.wait_for_function(READY, timeout=60_000)
                over = page.locator(".plot[data-plot=force] .u-over")
                over.evaluate("(e) => e.scrollIntoView({block: 'center'})")
                box = over.bounding_box()
                x = page.evaluate(f"window.vsl.plots.force.valToPos({t_peak * 1000}, 'x')")
                page.mouse.move(box["x"] + x, box["y"] + box["height"] / 2)
                page.click("#open-3d")
                page.wait_for_selector("#link3d-state:has-text('contact F =')", timeout=60_000)
                frame = page.frame_locator("#run-viewer-frame")
                dismiss_notices(frame)
                page.evaluate("window.scrollTo(0, 0)")
                time.sleep(2.0)  # let the scene render its frame
                page.screenshot(path=str(args.out / "run-page-3d.png"), timeout=180_000)

                with srv.client() as c:
                    ticket = c.post("/api/v1/viewer/ticket").json()
                view = ctx.new_page()
                view.goto(ticket["view_url"])
                view.get_by_text("Replay").first.wait_for(timeout=60_000)
                with srv.client() as c:
                    cid = next(v["client_id"] for v in c.get("/api/v1/viewer/replay").json()[
                        "clients"] if v["ticket_tag"] == ticket["tag"])
                    c.post("/api/v1/viewer/replay", json={
                        "run_id": rigid_vsl["id"], "t_s": t_peak, "speed": 0.001,
                        "playing": False, "client_id": cid})
                view.get_by_text("contact F =").first.wait_for(timeout=30_000)
                dismiss_notices(view)
                time.sleep(2.0)
                view.screenshot(path=str(args.out / "3d-view.png"), timeout=180_000)
                browser.close()
        finally:
            srv.stop()
    for name in ("run-page-3d.png", "compare-paper-impacts.png", "3d-view.png"):
        print(args.out / name)


if __name__ == "__main__":
    main()
