"""Compare in a real browser: the selected runs (or a filter's), never the whole database; time
series overlaid on one time axis; metrics against parameters with labelled axes."""

from __future__ import annotations

from statistics import mean
from urllib.parse import quote

import numpy as np
import pytest

from tests.browser.conftest import screenshot
from tests.browser.seed import seed

pytestmark = pytest.mark.browser
READY = "window.vsl && window.vsl.ready === true"


@pytest.fixture(scope="module")
def runs(live_server):
    return seed(live_server)


def plot_data(page, name: str) -> list[list[float | None]]:
    return page.evaluate(f"window.vsl.plots[{name!r}].data.map((a) => Array.from(a))")


def axis_labels(page, name: str) -> list[str]:
    return page.evaluate(f"window.vsl.plots[{name!r}].axes.map((a) => a.label)")


def test_the_selected_runs_and_only_they_are_compared(page, live_server, runs):
    motion = {(r["controller"], r["seed"]): r for r in runs["motion"]}
    chosen = [motion[("PD", 0)], motion[("PDESODF", 0)]]
    page.goto(live_server.url + "/#/runs")
    page.fill("#runs-filter", "kind = 'motion'")
    page.click("#runs-form button[type=submit]")
    page.wait_for_selector("#runs-count:has-text('6 runs')")
    for r in chosen:
        page.check(f"#runs-table tr[data-id='{r['id']}'] input[type=checkbox]")
    page.click("#runs-compare")
    page.wait_for_function(READY)
    ids = sorted(r["id"] for r in chosen)
    assert page.evaluate("location.hash") == f"#/compare?ids={ids[0]},{ids[1]}"
    assert sorted(page.evaluate("window.vsl.compared.map((r) => r.id)")) == ids
    # ψ per controller: categorical bars of exactly the chosen runs (an unrelated PDESODF run
    # with another seed is in the database and must not shift the bar), on an axis from 0
    _, psi = plot_data(page, "cmp-psi")
    assert page.evaluate("window.vsl.plots['cmp-psi'].axes[0].values(null, [0, 1])") == [
        "PD", "PDESODF"]
    assert psi == pytest.approx([motion[("PD", 0)]["tip_deflection_rms_mm"],
                                 motion[("PDESODF", 0)]["tip_deflection_rms_mm"]], rel=1e-12)
    assert psi[1] != pytest.approx(mean([motion[("PDESODF", s)]["tip_deflection_rms_mm"]
                                         for s in (0, 1)]), rel=1e-6)
    assert page.evaluate("window.vsl.plots['cmp-psi'].scales.y.min") == 0
    assert axis_labels(page, "cmp-psi") == ["controller", "tip deflection RMS ψ [mm]"]
    # the hub angles overlaid on one time axis in seconds, each run's own samples
    data = plot_data(page, "cmp-angle")
    assert axis_labels(page, "cmp-angle") == ["time t [s]", "hub angle q1 [deg]"]
    assert len(data) == 1 + len(chosen)
    with live_server.client() as c:
        for k, r in enumerate(sorted(chosen, key=lambda r: ids.index(r["id"]))):
            s = c.get(f"/api/v1/runs/{r['id']}/series", params={
                "channels": "q1_rad", "decimate": max(1, -(-r["n_samples"] // 3000))}).json()
            shown = [(t, v) for t, v in zip(data[0], data[1 + k], strict=True) if v is not None]
            assert [t for t, _ in shown] == pytest.approx(s["t_s"])
            np.testing.assert_allclose([v for _, v in shown], np.degrees(s["channels"]["q1_rad"]),
                                       rtol=1e-9)
    assert page.locator("#compare-table tr[data-id]").count() == 2
    screenshot(page, "20-compare-selected")


def test_a_filter_compares_every_run_it_matches_grouped_by_link_and_covering(page, live_server,
                                                                             runs):
    flt = "kind = 'impact' and impact_speed_m_s >= 0.3"
    page.goto(live_server.url + f"/#/compare?filter={quote(flt)}")
    page.wait_for_function(READY)
    matching = [r for r in runs["impact"] if r["impact_speed_m_s"] >= 0.3]
    assert sorted(page.evaluate("window.vsl.compared.map((r) => r.id)")) == sorted(
        r["id"] for r in matching)
    assert page.input_value("#compare-filter") == flt
    assert page.locator("#compare-plots .compare-series").count() == 1  # drawn once
    xs, *groups = plot_data(page, "cmp-hic")
    assert xs == [0.3, 0.4, 0.5]
    labels = page.evaluate("window.vsl.plots['cmp-hic'].series.slice(1).map((s) => s.label)")
    assert labels == ["CSL, foam: HIC15", "CSL, rigid: HIC15", "VSL, foam: HIC15",
                      "VSL, rigid: HIC15"]
    for label, ys in zip(labels, groups, strict=True):
        mode, cover = label.split(":")[0].split(", ")
        want = [next(r["hic15"] for r in matching if r["link_mode"] == mode
                     and r["covering"] == cover and r["impact_speed_m_s"] == v) for v in xs]
        assert ys == pytest.approx(want, rel=1e-12)
    assert axis_labels(page, "cmp-hic") == ["impact speed [m/s]", "HIC15"]
    # HIC spans decades (foam ≈ 1e-4, rigid ≈ 1e-2): a log axis on demand, same values
    assert page.evaluate("window.vsl.plots['cmp-hic'].scales.y.distr") == 1
    page.check("#compare-log")
    page.wait_for_function("window.vsl.plots['cmp-hic'].scales.y.distr === 3")
    assert plot_data(page, "cmp-hic") == [xs, *groups]
    assert page.evaluate("window.vsl.plots['cmp-hic'].scales.y.min") > 0
    assert axis_labels(page, "cmp-peakforce") == ["impact speed [m/s]", "peak contact force [N]"]
    assert axis_labels(page, "cmp-accel") == ["time t [s]", "head acceleration |a| [g]"]
    assert axis_labels(page, "cmp-force") == ["time t [s]", "contact force F [N]"]
    assert len(plot_data(page, "cmp-force")) == 1 + len(matching)
    assert "cmp-psi" not in page.evaluate("Object.keys(window.vsl.plots)")  # no motion runs
    # the user's own plot: any metric against any parameter, from the registry
    page.select_option(".chooser select[name=y]", "peak_head_accel_g")
    page.select_option(".chooser select[name=x]", "impact_speed_m_s")
    page.select_option(".chooser select[name=by]", "covering")
    xs, *groups = plot_data(page, "cmp-custom")
    assert axis_labels(page, "cmp-custom") == ["impact speed [m/s]", "peak head acceleration [g]"]
    foam = [mean(r["peak_head_accel_g"] for r in matching
                 if r["covering"] == "foam" and r["impact_speed_m_s"] == v) for v in xs]
    assert groups[0] == pytest.approx(foam, rel=1e-12)  # foam sorts before rigid
    screenshot(page, "21-compare-filter")


def test_compare_without_a_choice_or_with_a_bad_filter_says_what_to_do(page, live_server, runs):
    page.goto(live_server.url + "/#/compare")
    page.wait_for_function(READY)
    assert "Select runs in the Runs table" in page.inner_text("#compare-note")
    assert page.evaluate("Object.keys(window.vsl.plots)") == []
    page.fill("#compare-filter", "hic15 <")
    page.click("#compare-form button[type=submit]")
    page.wait_for_selector("#compare-note:has-text('Nothing to compare')")
    assert "HTTP 422" in page.inner_text("#compare-note")
