"""The calibrations pages in real Chromium: start a calibration from a filter, follow it, read
its parameter table and measured-against-model plots, make it active and go back."""

from __future__ import annotations

import pytest

from tests.browser.conftest import screenshot
from tests.vsl_lab.conftest import wait_item

API = "/api/v1"
SPEC = {"kind": "excitation", "multisine_s": 1.5, "rest_s": 0.2, "settle_s": 0.2,
        "moves_rad": [0.6, -0.6], "v_max_rad_s": 0.7,
        "imperfections": {"coulomb_friction_nm": 0.035, "strain_gauge_noise_m": 0.0}}


@pytest.fixture(scope="module")
def excited(live_server):
    with live_server.client() as c:
        r = c.post(f"{API}/queue/batch", json={"items": [
            {**SPEC, "stiffness_levels_n_per_m": [k], "seed": i}
            for i, k in enumerate((600.0, 3900.0))]})
        assert r.status_code == 201, r.text
        return [wait_item(c, it["id"], timeout_s=120)["run_id"] for it in r.json()["items"]]


def test_calibrate_from_the_dashboard_then_activate(page, live_server, excited):
    page.goto(live_server.url + "/#/calibrations")
    page.wait_for_selector("#cal-form")
    assert "nominal model is in use" in page.inner_text("#cal-active")
    for name in ("viscous_friction_nms_per_rad", "payload_mass_kg", "link_damping_nms_per_rad"):
        page.uncheck(f"input[name=fit][value={name}]")
    ids = ", ".join(map(str, excited))
    page.fill("#cal-filter", f"kind = 'excitation' and id in ({ids})")
    page.click("#cal-form button[type=submit]")
    page.wait_for_selector("#cal-params", timeout=120_000)
    row = page.locator("#cal-params tr[data-name=coulomb_friction_nm] td.estimate")
    estimate = float(row.inner_text().split("±")[0])
    assert abs(estimate - 0.035) < 0.01 * 0.035
    page.wait_for_function("() => window.vsl.plots['cal-torque_nm'] && "
                           "window.vsl.plots['cal-torque_nm'].data[0].length > 100")
    n = page.evaluate("() => window.vsl.plots['cal-torque_nm'].series.length")
    assert n == 4  # time, measured, nominal, calibrated
    labels = page.evaluate("() => window.vsl.plots['cal-tip_deflection_m'].axes.map(a => a.label)")
    assert labels == ["time [s]", "tip deflection δ_t [mm]"]
    assert page.locator("#cal-residuals tr").count() == 5
    # the verdict: residuals at the noise, and the held-out (last) run predicted as well
    assert "No lack of fit" in page.inner_text("#cal-verdict")
    held = page.inner_text("#cal-holdout-score")
    assert f"Held-out run(s) {excited[-1]}" in held and "at least as well" in held
    screenshot(page, "40-calibration")

    page.click("button.activate")
    page.wait_for_selector("#cal-summary .active-mark")
    page.goto(live_server.url + "/#/calibrations")
    page.wait_for_selector("#cal-deactivate")
    assert "is the rig's model" in page.inner_text("#cal-active")
    screenshot(page, "41-calibrations-list")
    page.click("#cal-deactivate")
    page.wait_for_function("() => document.querySelector('#cal-active').innerText"
                           ".includes('nominal model')")


def test_bad_calibrations_say_why_and_unknown_ids_say_so(page, live_server, excited):
    page.goto(live_server.url + "/#/calibrations")
    page.wait_for_selector("#cal-form")
    checked = page.locator("input[name=fit]:checked")
    while checked.count():
        checked.first.uncheck()
    page.click("#cal-form button[type=submit]")
    page.wait_for_selector("#cal-error:not(:empty)")
    assert "fit must name at least one parameter" in page.inner_text("#cal-error")
    page.fill("#cal-filter", "kind = 'impact'")
    page.check("input[name=fit][value=coulomb_friction_nm]")
    page.click("#cal-form button[type=submit]")
    page.wait_for_function("() => document.querySelector('#cal-error').innerText"
                           ".includes('no completed motion or excitation run')")
    page.goto(live_server.url + "/#/calibration/9999")
    page.wait_for_selector("#cal-missing")
    assert "no calibration 9999" in page.inner_text("#cal-missing")


def test_the_excitation_form_queues_one_and_names_a_bad_field(page, live_server):
    page.goto(live_server.url + "/#/new")
    page.click("button[data-form=excitation]")
    form = "#form-excitation"
    page.fill(f"{form} [name=stiffness_levels_n_per_m]", "50, 3900")
    page.click(f"{form} button[type=submit]")
    page.wait_for_selector(f"{form} .field-error")
    assert "stiffness_levels_n_per_m[0] must be within" in page.inner_text(f"{form} .field-error")
    page.fill(f"{form} [name=stiffness_levels_n_per_m]", "1000")
    page.fill(f"{form} [name=multisine_s]", "1")
    page.fill(f"{form} [name=moves_rad]", "0.5")
    page.click(f"{form} button[type=submit]")
    page.wait_for_selector("#submitted a")
    item_id = int(page.inner_text("#submitted a"))
    with live_server.client() as c:
        item = wait_item(c, item_id, timeout_s=120)
        assert item["state"] == "completed", item
        run = c.get(f"{API}/runs/{item['run_id']}").json()
    assert run["kind"] == "excitation"
    assert run["spec"]["stiffness_levels_n_per_m"] == [1000.0]
    assert run["spec"]["moves_rad"] == [0.5]


def test_a_calibration_explains_its_ids_activation_and_residuals_against_noise(
        page, live_server, excited):
    """Its ids, what activating does, and per channel the residual on both models beside the
    noise level the fit weighted by; a channel fitted worse than the nominal model says so."""
    with live_server.client() as c:
        made = c.post(f"{API}/calibrations", json={"run_ids": excited,
                                                   "fit": ["coulomb_friction_nm"]}).json()
        wait_item(c, made["item_id"], timeout_s=180)
        cal = c.get(f"{API}/calibrations/{made['id']}").json()
        view = c.get(f"{API}/calibrations/{made['id']}/fit",
                     params={"run_id": excited[0], "max_points": 1500}, timeout=180).json()
    assert cal["status"] == "completed", cal
    res = cal["result"]
    page.goto(f"{live_server.url}/#/calibration/{cal['id']}")
    page.wait_for_selector("#cal-fit-residuals")
    ids = page.inner_text("#cal-ids-help")
    assert "calibration_id" in ids and "queue item" in ids and "runs" in ids
    activating = page.inner_text("#cal-activate-help")
    assert "interlock" in activating and "simulated rig" in activating
    assert "worse" in page.inner_text("#cal-residual-help")

    def rows(table: str) -> dict[str, dict[str, object]]:
        return page.evaluate("""(t) => Object.fromEntries([...document.querySelectorAll(
            `${t} tr[data-channel]`)].map((r) => [r.dataset.channel, {
                worse: r.classList.contains('worse'), note: r.querySelector('.change').innerText,
                ratio: Number(r.querySelector('.ratio').innerText),
                noise: parseFloat(r.querySelector('.noise').innerText)}]))""", table)

    scale = {"tip_deflection_m": 1e3}  # shown in mm
    shown = rows("#cal-residuals")
    assert set(shown) == set(res["residual_rms"])
    for ch, row in shown.items():
        sigma = res["weights"][ch]
        assert row["noise"] == pytest.approx(sigma * scale.get(ch, 1), rel=1e-3)
        assert row["ratio"] == pytest.approx(res["residual_rms"][ch] / sigma, rel=1e-2)
        worse = res["residual_rms"][ch] > res["initial_residual_rms"][ch]
        assert row["worse"] is worse and ("worse" in row["note"]) is worse, (ch, row)
    per_run = rows("#cal-fit-residuals")
    assert set(per_run) == set(view["channels"])
    for ch, d in view["channels"].items():
        assert per_run[ch]["worse"] is (d["rms_calibrated"] > d["rms_nominal"]), (ch, d)
        assert per_run[ch]["ratio"] == pytest.approx(d["rms_calibrated"] / res["weights"][ch],
                                                     rel=1e-2)
    screenshot(page, "42-calibration-explained")
