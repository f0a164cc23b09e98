"""Compare in a real browser: the selected runs (or a filter's), never the whole database; time
series overlaid on one time axis; metrics against parameters with labelled axes."""

from __future__ import annotations

from statistics import mean
from urllib.parse import quote

import numpy as np
import pytest

from tests.browser.conftest import screenshot
from tests.browser.seed import seed
from tests.waiting import wait_for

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
    assert labels == ["CSL, rigid: HIC15", "VSL, rigid: HIC15", "CSL, foam: HIC15",
                      "VSL, foam: HIC15"]  # the paper's order
    for label, ys in zip(labels, groups, strict=True):
        mode, cover = label.split(":")[0].split(", ")
        want = [next(r["hic15"] for r in matching if r["link_mode"] == mode
                     and r["covering"] == cover and r["impact_speed_m_s"] == v) for v in xs]
        assert ys == pytest.approx(want, rel=1e-12)
    assert axis_labels(page, "cmp-hic") == ["impact speed [m/s]", "HIC15"]
    # HIC spans decades (foam ≈ 1e-4, rigid ≈ 1e-2): a log axis by itself, linear on demand,
    # the same values either way
    assert page.evaluate("window.vsl.plots['cmp-hic'].scales.y.distr") == 3
    assert page.evaluate("window.vsl.plots['cmp-hic'].scales.y.min") > 0
    page.select_option("#compare-scale", "linear")
    page.wait_for_function("window.vsl.plots['cmp-hic'].scales.y.distr === 1")
    assert plot_data(page, "cmp-hic") == [xs, *groups]
    page.select_option("#compare-scale", "auto")
    page.wait_for_function("window.vsl.plots['cmp-hic'].scales.y.distr === 3")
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


def _ticks(page, name: str) -> list[tuple[float, str]]:
    """(split, label) of the y axis ticks uPlot drew, the labels it hid left out."""
    splits, values = page.evaluate(
        f"[window.vsl.plots[{name!r}].axes[1]._splits, window.vsl.plots[{name!r}].axes[1]._values]")
    return [(s, v) for s, v in zip(splits, values, strict=True) if v]


def _peak_within(t: np.ndarray, y: np.ndarray, phase: list[float]) -> float:
    inside = (t >= phase[0] - 1e-12) & (t <= phase[1] + 1e-12)
    return float(np.max(y[inside]))


def test_compare_reads_like_the_papers_impact_figures(page, live_server, runs):
    """Issue 21 item 4: every chosen run; log axes whose ticks read as their values where values
    span decades; a colour and a marker shape per group, in the legend too; values on bars; no
    label cut; and the impacts by contact phase (first and second contact)."""
    chosen = runs["impact"] + runs["motion"]  # 22 runs: more than the 12 overlaid before
    ids = sorted(r["id"] for r in chosen)
    page.goto(live_server.url + f"/#/compare?ids={','.join(map(str, ids))}")
    page.wait_for_function(READY, timeout=60_000)
    # the time series of every chosen run, none left out (the first 12 were, before)
    assert page.evaluate("window.vsl.plots['cmp-force'].vslMeta.runIds") == [
        r["id"] for r in sorted(runs["impact"], key=lambda r: r["id"])]
    assert sorted(page.evaluate("window.vsl.plots['cmp-tip'].vslMeta.runIds")) == ids
    assert "all 22 runs" in page.inner_text("#compare-cap")
    # log axes where the values span decades, ticks that read as the values they mark
    for name in ("cmp-hic", "cmp-peakforce", "cmp-force", "cmp-phase-peaks"):
        assert page.evaluate(f"window.vsl.plots[{name!r}].scales.y.distr") == 3, name
        ticks = _ticks(page, name)
        assert len(ticks) >= 2, (name, ticks)
        for split, text in ticks:
            assert float(text) == pytest.approx(split, rel=0.01), (name, split, text)
    # one colour and one marker shape per link mode and covering, the shape in the legend
    for name in ("cmp-hic", "cmp-peakforce"):
        series = page.evaluate(f"window.vsl.plots[{name!r}].vslMeta.legend.map((s) => "
                               "[s.label, s.color, s.marker])")
        assert [s[0].split(":")[0] for s in series] == ["CSL, rigid", "VSL, rigid", "CSL, foam",
                                                        "VSL, foam"]
        assert len({s[1] for s in series}) == 4 and len({s[2] for s in series}) == 4
        glyphs = page.locator(f".plot[data-plot={name}] .u-legend .u-marker[data-marker]")
        assert glyphs.count() == 4
        assert len(set(glyphs.all_inner_texts())) == 4
    # ψ per controller: each bar carries its value (the mean of the chosen runs of it)
    want = {k: mean(r["tip_deflection_rms_mm"] for r in runs["motion"] if r["controller"] == k)
            for k in ("PD", "PDESO", "PDESODF")}
    labels = page.evaluate("window.vsl.plots['cmp-psi'].vslMeta.barLabels.map((l) => l.text)")
    assert [float(x) for x in labels] == pytest.approx([want[k] for k in ("PD", "PDESO",
                                                                          "PDESODF")], rel=5e-3)
    # no axis label longer than the plotting area it runs along (it was cut: "ψ [mm")
    fits = page.evaluate("""Object.entries(window.vsl.plots).flatMap(([n, u]) => {
        const g = document.createElement('canvas').getContext('2d');
        return u.axes.filter((a) => a.label && (a.side === 1 || a.side === 3)).map((a) => {
          g.font = Array.isArray(a.labelFont) ? a.labelFont[0] : a.labelFont;
          return [n, a.label, g.measureText(a.label).width, u.bbox.height / uPlot.pxRatio]; }); })
    """.replace("uPlot.pxRatio", "devicePixelRatio"))
    assert fits and all(width <= height for _, _, width, height in fits), [
        f for f in fits if f[2] > f[3]]
    # the impacts by contact phase: rigid and foam, force and acceleration over time, and the
    # peak force of each phase against the series' own samples
    names = page.evaluate("Object.keys(window.vsl.plots)")
    for cover in ("rigid", "foam"):
        for q in ("force", "accel"):
            assert f"cmp-phase-{cover}-{q}" in names
    groups = ["CSL, rigid", "VSL, rigid", "CSL, foam", "VSL, foam"]
    assert page.evaluate("window.vsl.plots['cmp-phase-peaks'].axes[0].values(null, [0, 1, 2, 3])"
                         ) == groups
    peaks: dict[str, list[list[float]]] = {g: [[], []] for g in groups}
    with live_server.client() as c:
        for r in runs["impact"]:
            s = c.get(f"/api/v1/runs/{r['id']}/series",
                      params={"channels": "contact_force_n"}).json()
            t, force = np.array(s["t_s"]), np.array(s["channels"]["contact_force_n"])
            phases = r["metrics_extra"]["phases_s"]
            assert len(phases) == (2 if r["covering"] == "rigid" else 1), phases
            for k, phase in enumerate(phases[:2]):
                peaks[f"{r['link_mode']}, {r['covering']}"][k].append(
                    _peak_within(t, force, phase))
    _, first, second = plot_data(page, "cmp-phase-peaks")
    assert first == pytest.approx([mean(peaks[g][0]) for g in groups], rel=1e-6)
    assert second[:2] == pytest.approx([mean(peaks[g][1]) for g in groups[:2]], rel=1e-6)
    assert second[2:] == [None, None]  # foam has no second contact
    texts = page.evaluate("window.vsl.plots['cmp-phase-peaks'].vslMeta.barLabels.length")
    assert texts == 6
    rigid = [r for r in runs["impact"] if r["covering"] == "rigid"]
    assert page.locator("table.phase-table tr[data-phase='2']").count() == len(rigid)
    screenshot(page, "22-compare-paper-impacts")


def test_past_the_cap_compare_says_which_runs_it_overlays(page, live_server, runs):
    """More chosen runs than are overlaid: a message says how many are drawn of how many; the
    metric charts still take every chosen run. (Runs at 0.21–0.29 m/s: no other test's filter
    matches them.)"""
    cap = page.evaluate("import('/static/pages/compare_plots.js').then((m) => m.MAX_OVERLAID)")
    extra = [{"kind": "impact", "covering": "foam", "impact_speed_m_s": 0.21 + 0.08 * i / cap,
              "force_threshold_n": 1.0} for i in range(max(1, cap - len(runs["impact"]) + 1))]
    with live_server.client() as c:
        r = c.post("/api/v1/queue/batch", json={"items": extra}, timeout=120)
        assert r.status_code in (201, 202), r.text
    flt = "kind = 'impact'"
    with live_server.client() as c:
        done = f"{flt} and status = 'completed'"
        wait_for(lambda: c.get("/api/v1/runs", params={"filter": done, "limit": 1})
                 .json()["count"] >= cap + 1, 300, "the extra impacts' completion", 0.2)
    page.goto(live_server.url + f"/#/compare?filter={quote(flt)}")
    page.wait_for_function(READY, timeout=120_000)
    n = len(page.evaluate("window.vsl.compared"))
    assert n == cap + 1
    note = page.inner_text("#compare-cap")
    assert f"first {cap} of these {n} runs" in note and f"show all {n}" in note
    assert len(page.evaluate("window.vsl.plots['cmp-force'].vslMeta.runIds")) == cap
    assert len(page.evaluate("window.vsl.plots['cmp-hic'].vslMeta.runIds")) == n
