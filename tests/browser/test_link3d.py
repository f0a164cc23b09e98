"""Plots and the 3D view on one timeline, in a real browser: "Open in 3D" loads the run at the
plots' cursor time in the embedded view; moving the cursor moves the view; when the view's time
changes, the plots' cursor follows."""

from __future__ import annotations

import time

import pytest

from tests.browser.conftest import screenshot
from tests.browser.test_dashboard import viser_input

pytestmark = pytest.mark.browser
READY = "window.vsl && window.vsl.ready === true"
CURSOR = "(async () => (await import('/static/link3d.js')).cursorTime())()"


SPECS = {"motion": {"kind": "motion", "controller": "PD"},
         "impact": {"kind": "impact", "covering": "foam", "impact_speed_m_s": 0.3}}


@pytest.fixture(scope="module", params=sorted(SPECS))
def run(request, live_server):
    with live_server.client() as c:
        item = c.post("/api/v1/queue/items", json=SPECS[request.param]).json()
        deadline = time.monotonic() + 60
        while (it := c.get(f"/api/v1/queue/items/{item['id']}").json())["state"] != "completed":
            assert time.monotonic() < deadline
            time.sleep(0.1)
        run = c.get(f"/api/v1/runs/{it['run_id']}").json()
        t = c.get(f"/api/v1/runs/{run['id']}/series", params={"channels": "q1_rad"}).json()["t_s"]
        return {**run, "t_first": t[0], "t_last": t[-1]}


def hover(page, plot: str, fraction: float) -> None:
    over = page.locator(f".plot[data-plot={plot}] .u-over")
    over.scroll_into_view_if_needed()
    box = over.bounding_box()
    page.mouse.move(box["x"] + fraction * box["width"], box["y"] + box["height"] / 2)


def wait_view(live_server, run_id: int, t_s: float, tol: float) -> dict:
    deadline = time.monotonic() + 30
    while True:
        with live_server.client() as c:
            clients = c.get("/api/v1/viewer/replay").json()["clients"]
        mine = [cl for cl in clients if cl["run_id"] == run_id]
        if mine and abs(mine[0]["t_s"] - t_s) <= tol:
            return mine[0]
        assert time.monotonic() < deadline, f"3D view at {mine}, wanted t = {t_s}"
        time.sleep(0.2)


def test_open_in_3d_and_the_shared_timeline(page, live_server, run):
    """Motion plots draw seconds, impact plots milliseconds: the view gets seconds."""
    rid, rate = run["id"], run["sample_rate_hz"]
    span = run["t_last"] - run["t_first"]
    tol = 1.5 / rate
    page.goto(live_server.url + f"/#/run/{rid}")
    page.wait_for_function(READY)
    first = "angle" if run["kind"] == "motion" else "force"
    hover(page, first, 0.3)
    t0 = page.evaluate(CURSOR)
    assert run["t_first"] + 0.2 * span < t0 < run["t_first"] + 0.4 * span
    page.click("#open-3d")
    page.wait_for_selector("#run-viewer-ticket:has-text('vslt_')")
    ticket = page.inner_text("#run-viewer-ticket")
    frame = page.frame_locator("#run-viewer-frame")
    frame.locator("canvas").first.wait_for(timeout=30_000)
    viser_input(frame, "ticket").fill(ticket)
    # the view signs in and opens the run at the cursor's time
    view = wait_view(live_server, rid, t0, tol)
    assert view["duration_s"] == pytest.approx(run["n_samples"] / rate, abs=2 / rate)
    # moving the plots' cursor moves the view
    hover(page, "tip" if run["kind"] == "motion" else "impact-tip", 0.7)
    t1 = page.evaluate(CURSOR)
    assert t1 > t0 + 0.3 * span
    wait_view(live_server, rid, t1, tol)
    page.wait_for_selector("#link3d-state:has-text('linked')")
    # the view's time changes (as its slider would): the plots' cursor follows
    page.mouse.move(5, 5)  # off the plots, so that the mouse does not hold the cursor
    t2 = round(run["t_first"] + 0.55 * span, 4)
    with live_server.client() as c:
        r = c.post("/api/v1/viewer/replay", json={"run_id": rid, "t_s": t2, "speed": 1,
                                                  "playing": False})
        assert r.status_code == 200, r.text
    page.wait_for_function(f"Math.abs(window.vsl.cursorT - {t2}) < {tol}", polling=200,
                           timeout=20_000)
    assert page.evaluate(CURSOR) == pytest.approx(t2, abs=tol)  # the plots' own cursor
    assert "the 3D view is at t = " in page.inner_text("#link3d-state")
    time.sleep(1.0)
    screenshot(page, f"33-run-linked-3d-{run['kind']}")
