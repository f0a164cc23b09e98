"""The campaign pages in real Chromium: start a campaign from the form, then read its Pareto
front (violators greyed), best-so-far curve, parallel coordinates and trial table, follow a
trial to its run and to the 3D replay."""

from __future__ import annotations

import json

import pytest

from tests.browser.conftest import screenshot
from tests.vsl_lab.campaigns.helpers import motion_campaign

pytestmark = pytest.mark.browser
PSI_MAX_MM = 0.02
"""A bound some trials break (ψ grows with v_max_rad_s), so that some points are grey."""


def test_campaign_page(page, live_server) -> None:  # type: ignore[no-untyped-def]
    body = motion_campaign(10, 2.0, parallel=3)
    body["base"] = {**body["base"], "store_series": True}
    body["constraints"] = [{"metric": "tip_deflection_rms_mm", "max": PSI_MAX_MM}]
    page.goto(live_server.url + "/#/campaigns")
    page.wait_for_selector("#campaign-form")
    page.fill("#campaign-spec", json.dumps(body))
    page.click("#campaign-start")
    page.wait_for_selector("#campaign-state", timeout=30_000)
    page.wait_for_function("() => window.vsl.campaign && window.vsl.campaign.state === 'completed'",
                           timeout=300_000)
    view = page.evaluate("() => window.vsl.campaign")
    trials = view["trials"]
    measured = [t for t in trials if t["values"]]
    refused = [t for t in trials if t["state"] == "infeasible"]
    assert refused and measured  # v_max up to 2 rad/s: the interlock refuses some
    # the Pareto front: one point per measured trial, those breaking the bound greyed
    points = page.locator("svg[data-plot=pareto] circle")
    assert points.count() == len(measured)
    grey = page.locator("svg[data-plot=pareto] circle.violator")
    assert grey.count() == sum(t["constraints"][0] > 0 for t in measured) > 0
    best = {int(n) for n in page.locator("svg[data-plot=pareto] circle.best")
            .evaluate_all("els => els.map(e => e.dataset.trial)")}
    assert best == set(view["best"])
    for t in measured:  # a best point is feasible and no feasible point dominates it
        if t["number"] in best:
            assert t["constraints"][0] <= 0
    # best so far: never worse, ends at the best feasible ψ
    curve = page.evaluate("() => window.vsl.campaignPlots.best.y")
    finite = [y for y in curve if y is not None]
    assert finite == sorted(finite, reverse=True)
    assert finite[-1] == min(t["values"][0] for t in measured if t["constraints"][0] <= 0)
    assert page.evaluate("() => !!window.vsl.plots['campaign-best']")
    # parallel coordinates: every trial, the refused ones grey
    assert page.locator("svg[data-plot=parallel] .pc").count() == len(trials)
    assert page.locator("svg[data-plot=parallel] .pc.violator").count() >= len(refused)
    # the table: a refused trial says which field and why; a measured one links its run
    row = page.locator(f"#campaign-trials tr[data-trial='{refused[0]['number']}']")
    assert "v_max_rad_s" in row.inner_text() and "limit" in row.inner_text()
    screenshot(page, "campaign")
    run_id = measured[0]["run_ids"][0]
    page.click(f"#campaign-trials tr[data-trial='{measured[0]['number']}'] a.trial-run")
    page.wait_for_function(f"() => window.vsl.run && window.vsl.run.id === {run_id}")
    assert page.evaluate("() => location.hash") == f"#/run/{run_id}"
    page.go_back()
    page.wait_for_selector(f"#campaign-trials tr[data-trial='{measured[0]['number']}'] .trial-3d")
    with page.expect_response(lambda r: r.url.endswith("/api/v1/viewer/replay")
                              and r.request.method == "POST") as answer:
        page.click(f"#campaign-trials tr[data-trial='{measured[0]['number']}'] .trial-3d")
    assert answer.value.ok and answer.value.request.post_data_json["run_id"] == run_id
    page.wait_for_function("() => location.hash === '#/view'")
