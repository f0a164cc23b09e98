"""The dashboard in a real browser: sign in, submit, watch, inspect plots, compare, 3D view."""

import math
import time

import numpy as np
import pytest

from tests.browser.conftest import screenshot
from tests.browser.viser_page import paste_ticket, viser_input

pytestmark = pytest.mark.browser


def test_a_wrong_token_is_refused(browser, live_server):
    context = browser.new_context()
    pg = context.new_page()
    pg.goto(live_server.url + "/")
    pg.fill("#token", "vsl_not_a_real_token_at_all")
    pg.click("#signin-form button[type=submit]")
    pg.wait_for_selector("#signin-error:has-text('unknown or revoked')")
    assert pg.is_hidden("#app")
    context.close()


def test_submit_watch_and_inspect_a_motion_run(page, live_server):
    page.goto(live_server.url + "/#/new")
    page.wait_for_selector("#motion-preview:has-text('planned duration 5.142 s')")
    assert "safe velocity limit" in page.inner_text("#motion-preview")
    # a validation message appears next to the field it concerns
    page.fill("#form-motion [name=v_max_rad_s]", "5")
    page.click("#form-motion button[type=submit]")
    page.wait_for_selector("#form-motion .field-error")
    assert "HIC-derived limit" in page.inner_text("#form-motion .field-error")
    assert page.get_attribute("#form-motion [name=v_max_rad_s]", "class") == "invalid"
    page.fill("#form-motion [name=v_max_rad_s]", "1")
    page.select_option("#form-motion [name=controller]", "PDESO")
    page.check("#form-motion [name=realtime]")
    page.click("#form-motion button[type=submit]")
    page.wait_for_selector("#submitted:has-text('queued item')")
    item_id = int(page.inner_text("#submitted").split()[-1])
    screenshot(page, "01-new-experiment")

    page.goto(live_server.url + "/#/queue")
    page.wait_for_selector(f"#queue-table progress[data-item='{item_id}']")
    row = page.locator("#queue-table tbody tr", has_text=str(item_id)).first
    assert row.locator(".state").inner_text() in ("queued", "running")
    time.sleep(1.5)
    screenshot(page, "02-queue-live")
    with live_server.client() as c:
        deadline = time.monotonic() + 60
        while c.get(f"/api/v1/queue/items/{item_id}").json()["state"] != "completed":
            assert time.monotonic() < deadline
            time.sleep(0.2)
        run_id = c.get(f"/api/v1/queue/items/{item_id}").json()["run_id"]
        run = c.get(f"/api/v1/runs/{run_id}").json()
        series = c.get(f"/api/v1/runs/{run_id}/series",
                       params={"channels": "q1_rad,tip_deflection_m"}).json()
    page.wait_for_selector(f"#queue-table progress[data-item='{item_id}']", state="detached")

    page.goto(live_server.url + "/#/runs")
    page.wait_for_selector(f"#runs-table tr[data-id='{run_id}']")
    page.click(f"#runs-table tr[data-id='{run_id}']")
    page.wait_for_function("window.vsl && window.vsl.ready === true")
    screenshot(page, "03-run-detail")
    # the plots hold the run's data, not just a canvas
    q1_deg = page.evaluate("Array.from(window.vsl.plots.angle.data[1])")
    tip_mm = page.evaluate("Array.from(window.vsl.plots.tip.data[1])")
    assert len(q1_deg) == run["n_samples"] == len(series["t_s"])
    np.testing.assert_allclose(q1_deg, np.degrees(series["channels"]["q1_rad"]), rtol=1e-6,
                               atol=1e-9)
    np.testing.assert_allclose(tip_mm, np.array(series["channels"]["tip_deflection_m"]) * 1e3,
                               rtol=1e-6, atol=1e-12)
    title = page.inner_text("#run-plots")
    assert f"ψ = {run['tip_deflection_rms_mm']:.4g} mm" in title
    assert {"angle", "error", "velocity", "tip", "torque", "stiffness"} <= set(
        page.evaluate("Object.keys(window.vsl.plots)"))
    assert "t [s]" in page.inner_text("#run-plots")

    page.goto(live_server.url + f"/#/compare?ids={run_id}")
    page.wait_for_function("window.vsl && window.vsl.ready === true")
    psi = page.evaluate("Array.from(window.vsl.plots['cmp-psi'].data[1])")
    assert math.isclose(psi[0], run["tip_deflection_rms_mm"], rel_tol=1e-9)  # the one run
    assert page.locator("#compare-table td", has_text=str(run_id)).count() >= 1
    screenshot(page, "04-compare")


def test_impact_run_shows_hic_window_and_the_3d_view_holds_arm_and_head(page, live_server):
    with live_server.client() as c:
        item = c.post("/api/v1/queue/items", json={"kind": "impact", "covering": "foam"}).json()
        deadline = time.monotonic() + 60
        while (it := c.get(f"/api/v1/queue/items/{item['id']}").json())["state"] != "completed":
            assert time.monotonic() < deadline
            time.sleep(0.1)
        run = c.get(f"/api/v1/runs/{it['run_id']}").json()
    page.goto(live_server.url + f"/#/run/{run['id']}")
    page.wait_for_function("window.vsl && window.vsl.ready === true")
    assert f"HIC15 = {run['hic15']:.4g}" in page.inner_text("#run-summary")
    force = page.evaluate("Array.from(window.vsl.plots.force.data[1])")
    assert max(force) == pytest.approx(run["peak_force_n"], rel=1e-6)
    screenshot(page, "05-impact-run")

    page.goto(live_server.url + "/#/view")
    page.wait_for_function("document.querySelector('#viewer').src.startsWith('http')")
    page.wait_for_selector("#view-ticket-code:has-text('vslt_')")
    ticket = page.inner_text("#view-ticket-code")
    frame = page.frame_locator("#viewer")
    frame.locator("canvas").first.wait_for(timeout=30_000)
    # the view shows the arm at rest and a ticket field; the ticket opens the replay
    assert viser_input(frame, "run id").count() == 0  # no replay before the ticket
    paste_ticket(frame, ticket)
    viser_input(frame, "run id").fill(str(run["id"]))

    def loaded() -> dict | None:
        with live_server.client() as c:
            clients = c.get("/api/v1/viewer/scene").json()["clients"]
        return next((cl for cl in clients if cl["replay_run_id"] == run["id"]), None)

    deadline = time.monotonic() + 30
    while (mine := loaded()) is None:  # viser sends an input's value at most every 50 ms:
        assert time.monotonic() < deadline, "the embedded view did not load the run"
        frame.get_by_role("button", name="Load run").click()  # a click may overtake it
        time.sleep(0.5)
    nodes = {n["name"]: n for n in mine["nodes"]}
    assert {"/arm/hub", "/arm/flex_a", "/arm/flex_b", "/arm/payload", "/head/skull",
            "/head/neck"} <= set(nodes)
    assert nodes["/head/skull"]["visible"]  # an impact run: the head is placed
    frame.get_by_text("HIC15").first.wait_for(timeout=10_000)  # the run's uPlot panel
    time.sleep(1.0)
    screenshot(page, "06-3d-view")
