"""The run page, the rig panel and signing in and out, in a real browser: stiffness and
pressure on their own axes, PNGs with title, legend and run id, an unknown run's message, the
pressure in sane kPa, the sign-in help and the sign-out, the submit form's real-time note."""

from __future__ import annotations

import io
import re
import time

import numpy as np
import pytest
from PIL import Image

from tests.browser.conftest import screenshot
from tests.vsl_lab.conftest import ADMIN

pytestmark = pytest.mark.browser
READY = "window.vsl && window.vsl.ready === true"


@pytest.fixture(scope="module")
def motion_run(live_server):
    with live_server.client() as c:
        item = c.post("/api/v1/queue/items", json={"kind": "motion", "controller": "PDESO"}).json()
        deadline = time.monotonic() + 60
        while (it := c.get(f"/api/v1/queue/items/{item['id']}").json())["state"] != "completed":
            assert time.monotonic() < deadline
            time.sleep(0.1)
        return c.get(f"/api/v1/runs/{it['run_id']}").json()


def test_stiffness_and_pressure_have_their_own_axes_and_units(page, live_server, motion_run):
    rid = motion_run["id"]
    page.goto(live_server.url + f"/#/run/{rid}")
    page.wait_for_function(READY)
    axes = page.evaluate("window.vsl.plots.stiffness.axes.map((a) => [a.scale, a.label, a.side])")
    assert axes == [["x", "time t [s]", 2], ["k", "link stiffness K_L [N/m]", 3],
                    ["kpa", "pressure p [kPa]", 1]]
    with live_server.client() as c:
        s = c.get(f"/api/v1/runs/{rid}/series",
                  params={"channels": "k_link_n_per_m,pressure_pa"}).json()["channels"]
    k, p = page.evaluate("window.vsl.plots.stiffness.data.slice(1).map((a) => Array.from(a))")
    np.testing.assert_allclose(k, s["k_link_n_per_m"], rtol=1e-6)
    np.testing.assert_allclose(p, np.array(s["pressure_pa"]) / 1000, rtol=1e-6)
    scales = page.evaluate("['k', 'kpa'].map((n) => [window.vsl.plots.stiffness.scales[n].min, "
                           "window.vsl.plots.stiffness.scales[n].max])")
    assert scales[0][1] >= max(s["k_link_n_per_m"]) and scales[1][1] >= max(p)
    assert scales[1][1] < scales[0][1] / 10  # kPa on its own scale, not squashed under N/m
    screenshot(page, "30-run-stiffness-pressure")


def test_a_plot_png_carries_title_legend_and_run_id(page, live_server, motion_run):
    rid = motion_run["id"]
    page.goto(live_server.url + f"/#/run/{rid}")
    page.wait_for_function(READY)
    parts = page.evaluate("""async () => {
        const { composePng } = await import('/static/plots.js');
        const { legend, runIds, title } = composePng(window.vsl.plots.stiffness);
        return { legend, runIds, title };
    }""")
    assert parts == {"legend": ["K_L [N/m]", "p [kPa]"], "runIds": [rid],
                     "title": f"run {rid}: link stiffness and pressure"}
    with page.expect_download() as dl:
        page.click(".plot[data-plot=stiffness] button.png")
    assert dl.value.suggested_filename == f"run-{rid}-stiffness.png"
    img = Image.open(io.BytesIO(open(dl.value.path(), "rb").read())).convert("L")
    canvas_h = page.evaluate("window.vsl.plots.stiffness.ctx.canvas.height")
    assert img.height > canvas_h + 40  # a title band above, legend and run id below
    band = np.asarray(img)[: img.height - canvas_h - 40]
    assert (band < 128).sum() > 200  # text is drawn in the title band (white otherwise)
    footer = np.asarray(img)[-25:]
    assert (footer < 160).sum() > 100  # the "VSL Lab · run N" line


def test_an_unknown_run_shows_a_message(page, live_server):
    page.goto(live_server.url + "/#/run/987654")
    page.wait_for_function(READY)
    assert "There is no run 987654" in page.inner_text("#run-plots .not-found")
    assert page.is_hidden("#run-actions")
    screenshot(page, "31-unknown-run")


def test_rig_pressure_reads_in_sane_kpa(page, live_server):
    with live_server.client() as c:
        pa = c.get("/api/v1/rig").json()["pressure_pa"]
    page.wait_for_function("document.querySelector('#rig-p').textContent !== '–'")
    text = page.inner_text("#rig-p")
    assert re.fullmatch(r"0|\d+\.\d{1,2}", text), text  # never "7.74e-8"
    assert float(text) == pytest.approx(pa / 1000, abs=0.05)


def test_sign_in_says_where_the_first_token_is_and_sign_out_works(browser, live_server):
    context = browser.new_context()
    pg = context.new_page()
    try:
        pg.goto(live_server.url + "/")
        help_text = pg.inner_text("#signin-help")
        assert "printed by vsl-lab serve" in help_text
        assert "data/vsl_lab.admin-token" in help_text
        pg.fill("#token", ADMIN)
        pg.click("#signin-form button[type=submit]")
        pg.wait_for_selector("#signout:not([hidden])")
        pg.goto(live_server.url + "/#/new")
        assert "finishes in milliseconds" in pg.inner_text("#form-motion .realtime-hint")
        pg.click("#signout")
        pg.wait_for_selector("#signin:not([hidden])")
        assert pg.is_hidden("#app") and pg.is_hidden("#signout")
        assert pg.evaluate("sessionStorage.getItem('vsl_token')") is None
        pg.reload()
        assert pg.is_visible("#signin") and pg.is_hidden("#app")
        screenshot(pg, "32-signed-out")
    finally:
        context.close()


def test_a_run_without_samples_says_so(page, live_server):
    with live_server.client() as c:
        item = c.post("/api/v1/queue/items", json={"kind": "impact", "store_series": False}).json()
        deadline = time.monotonic() + 60
        while (it := c.get(f"/api/v1/queue/items/{item['id']}").json())["state"] != "completed":
            assert time.monotonic() < deadline
            time.sleep(0.1)
    page.goto(live_server.url + f"/#/run/{it['run_id']}")
    page.wait_for_function(READY)
    assert "This run has no stored samples" in page.inner_text("#run-plots")
    assert "HIC15 = " in page.inner_text("#run-summary")  # its metrics are there
