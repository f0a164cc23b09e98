"""Plots and the 3D view on one timeline, in a real browser (issue 21 items 2 and 3).

"Open in 3D" opens the embedded view signed in (nothing to paste) at the plots' cursor time;
the status line says what the view really does (signed in, where, gone); moving the cursor
moves the view; the view's time comes back pushed (no polling) and moves the cursor; slow
motion at ×0.001 goes sample by sample through a rigid impact's 4 ms contact with the contact
point and force in the 3D scene, and play / pause / step / speed work from both sides."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tests.browser.conftest import screenshot
from tests.browser.viser_page import viser_input
from tests.waiting import wait_for

pytestmark = pytest.mark.browser
READY = "window.vsl && window.vsl.ready === true"
CURSOR = "(async () => (await import('/static/link3d.js')).cursorTime())()"


SPECS = {"motion": {"kind": "motion", "controller": "PD"},
         "impact": {"kind": "impact", "covering": "rigid", "impact_speed_m_s": 0.31}}


def _make(live_server, spec: dict) -> dict:
    with live_server.client() as c:
        item = c.post("/api/v1/queue/items", json=spec).json()
        it = wait_for(lambda: (got := c.get(f"/api/v1/queue/items/{item['id']}").json())
                      ["state"] == "completed" and got, 60, f"item {item['id']}'s completion")
        run = c.get(f"/api/v1/runs/{it['run_id']}").json()
        s = c.get(f"/api/v1/runs/{run['id']}/series", params={"channels": "q1_rad"}).json()
        return {**run, "t_first": s["t_s"][0], "t_last": s["t_s"][-1]}


@pytest.fixture(scope="module", params=sorted(SPECS))
def run(request, live_server):
    return _make(live_server, SPECS[request.param])


@pytest.fixture(scope="module")
def rigid(live_server):
    return _make(live_server, SPECS["impact"])


def hover(page, plot: str, fraction: float) -> None:
    over = page.locator(f".plot[data-plot={plot}] .u-over")
    over.evaluate("(e) => e.scrollIntoView({block: 'end'})")  # below the sticky 3D view
    box = over.bounding_box()
    page.mouse.move(box["x"] + fraction * box["width"], box["y"] + box["height"] / 2)


def views(live_server) -> list[dict]:
    with live_server.client() as c:
        return c.get("/api/v1/viewer/replay").json()["clients"]


def wait_view(live_server, run_id: int, t_s: float, tol: float) -> dict:
    def there() -> dict | None:
        mine = [cl for cl in views(live_server) if cl["run_id"] == run_id]
        return mine[0] if mine and abs(mine[0]["t_s"] - t_s) <= tol else None

    return wait_for(there, 30, f"the 3D view of run {run_id} at t = {t_s}", 0.1)


def open_3d(page, live_server, run: dict, plot: str, fraction: float) -> tuple[float, dict]:
    """The run page, the cursor at ``fraction`` of ``plot``, one click on "Open in 3D": the
    cursor's time and the embedded view's state once it is signed in and shows the run."""
    page.goto(live_server.url + f"/#/run/{run['id']}")
    page.wait_for_function(READY)
    hover(page, plot, fraction)
    t0 = page.evaluate(CURSOR)
    page.click("#open-3d")
    frame = page.frame_locator("#run-viewer-frame")
    viser_input(frame, "run id").wait_for(timeout=60_000)  # signed in: nothing was pasted
    view = wait_view(live_server, run["id"], t0, 1.5 / run["sample_rate_hz"])
    return t0, view


def test_open_in_3d_signs_in_and_shares_the_timeline(page, live_server, run):
    """Motion plots draw seconds, impact plots milliseconds: the view gets seconds."""
    rid, rate = run["id"], run["sample_rate_hz"]
    span = run["t_last"] - run["t_first"]
    tol = 1.5 / rate
    polls: list[str] = []
    page.on("request", lambda r: polls.append(r.url) if r.method == "GET"
            and r.url.endswith("/api/v1/viewer/replay") else None)
    first = "angle" if run["kind"] == "motion" else "force"
    t0, view = open_3d(page, live_server, run, first, 0.3)
    assert run["t_first"] + 0.2 * span < t0 < run["t_first"] + 0.4 * span
    assert view["duration_s"] == pytest.approx(run["n_samples"] / rate, abs=2 / rate)
    frame = page.frame_locator("#run-viewer-frame")
    # the status follows the view: signed in, at the cursor's time (its clock, in the view too)
    page.wait_for_selector(f"#link3d-state:has-text('browser {view['client_id']}) is at "
                           f"t = {view['t_s']:.6f} s')")
    frame.get_by_text(f"t = {view['t_s']:.6f} s · sample").first.wait_for(timeout=30_000)
    # moving the plots' cursor moves the view; its own clock shows the plots' time
    hover(page, "tip" if run["kind"] == "motion" else "impact-tip", 0.7)
    t1 = page.evaluate(CURSOR)
    assert t1 > t0 + 0.3 * span
    shown = wait_view(live_server, rid, t1, tol)
    frame.get_by_text(f"t = {shown['t_s']:.6f} s · sample").first.wait_for(timeout=30_000)
    # the view's time changes (as its slider would): the plots' cursor follows, pushed
    page.mouse.move(5, 5)  # off the plots, so that the mouse does not hold the cursor
    t2 = round(run["t_first"] + 0.55 * span, 4)
    with live_server.client() as c:
        r = c.post("/api/v1/viewer/replay", json={"run_id": rid, "t_s": t2, "speed": 1,
                                                  "playing": False})
        assert r.status_code == 200, r.text
    page.wait_for_function(f"Math.abs(window.vsl.cursorT - {t2}) < {tol}", timeout=20_000)
    assert page.evaluate(CURSOR) == pytest.approx(t2, abs=tol)  # the plots' own cursor
    page.wait_for_selector(f"#link3d-state:has-text('t = {round(t2 * rate) / rate:.6f} s')")
    assert polls == [], "the run page polled GET /viewer/replay"
    time.sleep(1.0)
    screenshot(page, f"33-run-linked-3d-{run['kind']}")
    # the view goes away: the status says so
    page.evaluate("document.querySelector('#run-viewer-frame').src = 'about:blank'")
    page.wait_for_selector("#link3d-state:has-text('signed out or disconnected')",
                           timeout=30_000)
    assert view["client_id"] not in {v["client_id"] for v in views(live_server)}


def _projected(cam: dict, fov_rad: float, aspect: float, point: list[float]) -> np.ndarray:
    """A point's normalised image coordinates (−1…1 inside the picture) for a pinhole camera
    at ``cam['position']`` looking at ``cam['look_at']`` with +z up and a vertical field of
    view ``fov_rad``."""
    pos, at = np.array(cam["position"]), np.array(cam["look_at"])
    fwd = (at - pos) / np.linalg.norm(at - pos)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    d = np.array(point) - pos
    depth = d @ fwd
    half = np.tan(fov_rad / 2)
    return np.array([(d @ right) / (depth * half * aspect), (d @ up) / (depth * half)])


def test_slow_motion_through_the_contact_in_both(page, live_server, rigid):
    """×0.001 through the rigid impact's 4 ms first contact: the view and the plots' cursor go
    sample by sample (no jump), the 3D scene shows the contact point and its force, the panel
    covers neither the head nor the contact, and play / pause / step / speed work from the run
    page and from the view."""
    rid, rate = rigid["id"], rigid["sample_rate_hz"]
    _, view = open_3d(page, live_server, rigid, "force", 0.02)
    cid = view["client_id"]
    frame = page.frame_locator("#run-viewer-frame")
    # the control panel stands beside the scene, not over it; the head and the contact point
    # project inside the scene's canvas (aimed there by the view)
    canvas = frame.locator("canvas").first.bounding_box()
    button = frame.get_by_role("button", name="Play / pause").bounding_box()
    assert button["x"] >= canvas["x"] + canvas["width"] - 1, (canvas, button)
    # from 1 ms before the contact, ×0.001 from the run page's own controls
    page.select_option("#tl-speed", "0.001")
    page.wait_for_function("window.vsl.view3d && window.vsl.view3d.speed === 0.001")
    with live_server.client() as c:
        r = c.post("/api/v1/viewer/replay", json={"run_id": rid, "t_s": -0.001,
                                                  "speed": 0.001, "playing": False,
                                                  "client_id": cid})
        assert r.status_code == 200, r.text
    page.wait_for_function("window.vsl.view3d && window.vsl.view3d.t_s < 0")
    page.mouse.move(5, 5)
    page.evaluate("window.vsl.timeline = []")
    page.click("#tl-play")
    page.wait_for_function("window.vsl.view3d && window.vsl.view3d.playing")
    contact: dict | None = None
    deadline = time.monotonic() + 60
    while (state := next(v for v in views(live_server) if v["client_id"] == cid))["t_s"] < 0.005:
        assert state["playing"] and time.monotonic() < deadline, state
        if contact is None:
            with live_server.client() as c:
                scene = c.get("/api/v1/viewer/scene").json()
            nodes = {n["name"]: n for n in next(x for x in scene["clients"]
                                                if x["client_id"] == cid)["nodes"]}
            if nodes["/head/contact"]["visible"]:
                contact = {"nodes": nodes, "camera": next(
                    x for x in scene["clients"] if x["client_id"] == cid)["camera"]}
                frame.get_by_text("contact F =").first.wait_for(timeout=10_000)
                screenshot(page, "34-run-3d-slow-motion-contact")
        time.sleep(0.05)
    page.click("#tl-play")  # pause, from the run page
    page.wait_for_function("window.vsl.view3d && !window.vsl.view3d.playing")
    trace = page.evaluate("window.vsl.timeline.map((e) => [e.sample_index, e.t_s, e.cursor_t_s, "
                          "e.contact_force_n])")
    assert contact is not None, "the contact never showed in the 3D scene"
    assert contact["nodes"]["/head/force"]["force_n"] > 0
    assert contact["nodes"]["/head/force_label"]["text"].startswith("F = ")
    # smooth: the states pushed to the page went forward sample by sample (most steps one
    # sample; a 4 ms contact is 80 of them, at least half of them shown), through the
    # contact, and each moved the plots' cursor to the view's time. A loaded machine's
    # hiccup skips samples (a 1 s stall at ×0.001 skips 20, seen under make test-busy): the
    # bound on a step is that no hiccup skips the contact, not a time
    inside = [row for row in trace if 0.0 <= row[1] <= 0.004]
    assert len({row[0] for row in inside}) >= 40, sorted({row[0] for row in inside})
    steps = np.diff([row[0] for row in trace])
    assert steps.min() >= 0 and np.median(steps) == 1 and steps.max() < 80, steps.tolist()
    assert all(abs(row[2] - row[1]) < 0.5 / rate for row in trace), "cursor ≠ view"
    assert any((row[3] or 0) > 0 for row in inside)
    # the head and the contact project into the canvas (the docked panel is beside it)
    fov = 2 * np.arctan(np.tan(np.radians(75) / 2))  # viser's default vertical fov
    aspect = canvas["width"] / canvas["height"]
    for name in ("/head/skull", "/head/contact"):
        xy = _projected(contact["camera"], fov, aspect, contact["nodes"][name]["position"])
        assert np.all(np.abs(xy) < 1), (name, xy)
    # step from both sides: the run page's +1, then the view's own −1 moves the plots' cursor
    before = next(v for v in views(live_server) if v["client_id"] == cid)["sample_index"]
    page.click("#tl-fwd")
    page.wait_for_function(f"window.vsl.view3d.sample_index === {before + 1}")
    frame.get_by_role("button", name="−1 sample").click()
    page.wait_for_function(f"window.vsl.view3d.sample_index === {before}")
    page.wait_for_function(f"Math.abs(window.vsl.cursorT - {before / rate}) < {0.5 / rate}")
    # play and speed from the view: the run page shows them
    frame.get_by_role("button", name="1/100", exact=True).click()
    page.wait_for_function("window.vsl.view3d.speed === 0.01")
    assert page.input_value("#tl-speed") == "0.01"
    frame.get_by_role("button", name="Play / pause").click()
    page.wait_for_selector("#tl-play:has-text('Pause')")
    assert viser_input(frame, "speed ×").count() == 1
