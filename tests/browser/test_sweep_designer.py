"""The sweep designer in Chromium (issue 21 item 7): a 2 × 2 design (stiffness × speed) in one
trip through the form, the item count and total planned duration shown before submitting, the
interlock's refusals shown per cell (nothing queued, the submit button off), then the design
queued as one batch; and Latin hypercube samples within bounds."""

from __future__ import annotations

import math
import re
from collections.abc import Iterator

import pytest

from tests.browser.conftest import screenshot, sign_in
from tests.vsl_lab.conftest import ADMIN, ServerProcess
from vsl.planning import plan_rest_to_rest

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[ServerProcess]:
    tmp = tmp_path_factory.mktemp("designer")
    srv = ServerProcess(tmp / "lab.sqlite3", tmp / "server.log")
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture
def page(browser, server):
    pg = sign_in(browser, server, ADMIN, width=1440)
    pg.wait_for_selector("#who:has-text('admin')")
    pg.goto(server.url + "/#/new")
    pg.click(".tab[data-form=design]")
    yield pg
    pg.context.close()


def set_factor(page, i: int, field: str, values: str) -> None:
    page.select_option(f"#design-factors select[name=field][data-factor='{i}']", field)
    page.select_option(f"#design-factors select[name=mode][data-factor='{i}']", "list")
    page.fill(f"#design-factors input[name=values][data-factor='{i}']", values)


def cells(page) -> list[dict]:
    return page.locator("#design-cells tbody tr").evaluate_all(
        "rs => rs.map(r => ({cls: r.className, verdict: r.querySelector('.verdict').innerText,"
        " values: [...r.querySelectorAll('td')].slice(1, 3).map(t => +t.innerText)}))")


def test_a_two_by_two_design_shows_count_duration_and_refusals_before_queuing(page, server):
    page.select_option("#form-design [name=base]", "motion")
    set_factor(page, 0, "k_max_n_per_m", "300, 3900")
    set_factor(page, 1, "v_max_rad_s", "0.5, 2.5")
    page.wait_for_selector("#design-summary .count:has-text('4 items')", timeout=120_000)
    page.wait_for_function("document.querySelectorAll('#design-cells tbody tr').length === 4")
    got = cells(page)
    assert [c["values"] for c in got] == [[300, 0.5], [300, 2.5], [3900, 0.5], [3900, 2.5]]
    durations = [plan_rest_to_rest(math.pi, v, 1.0, 1.0).duration_s + 1.0
                 for _, v in [c["values"] for c in got]]
    total = float(re.findall(r"[\d.]+", page.inner_text("#design-summary .total-duration"))[0])
    assert total == pytest.approx(sum(durations), rel=5e-3)
    with server.client() as c:  # the oracle: each cell submitted on its own, queue paused
        c.post("/api/v1/queue/pause")
        assert c.get("/api/v1/queue/items").json()["count"] == 0  # the dry run queued nothing
        alone = [c.post("/api/v1/queue/items", json={
            "kind": "motion", "k_max_n_per_m": k, "v_max_rad_s": v}) for k, v in
            [cell["values"] for cell in got]]
        c.post("/api/v1/queue/clear")
        c.post("/api/v1/queue/resume")
    accepted = [r.status_code == 201 for r in alone]
    assert [cl["cls"] == "accepted" for cl in got] == accepted
    assert 0 < accepted.count(False) < 4
    for cl, r in zip(got, alone, strict=True):
        if r.status_code != 201:
            assert r.json()["errors"][0]["message"] in cl["verdict"]
    assert page.is_disabled("#design-submit")
    assert "refused by the interlock" in page.inner_text("#design-summary")
    screenshot(page, "design-refused")

    set_factor(page, 1, "v_max_rad_s", "0.5, 0.8")
    page.wait_for_selector("#design-summary:has-text('every cell passes the interlock')",
                           timeout=120_000)
    page.wait_for_selector("#design-submit:enabled")
    page.click("#design-submit")
    page.wait_for_selector("#submitted:has-text('queued item')", timeout=120_000)
    ids = [int(x) for x in re.findall(r"\d+", page.inner_text("#submitted"))]
    assert len(ids) == 4
    with server.client() as c:
        specs = [c.get(f"/api/v1/queue/items/{i}").json()["spec"] for i in ids]
    assert [(s["k_max_n_per_m"], s["v_max_rad_s"]) for s in specs] == [
        (300, 0.5), (300, 0.8), (3900, 0.5), (3900, 0.8)]
    page.wait_for_selector(f"#submit-follow li[data-item='{ids[0]}']")


def test_a_latin_hypercube_stays_within_bounds_one_sample_per_stratum(page):
    page.select_option("#form-design [name=method]", "lhs")
    page.fill("#form-design [name=samples]", "6")
    page.fill("#design-factors input[name=low][data-factor='0']", "0.1")
    page.fill("#design-factors input[name=high][data-factor='0']", "0.4")
    page.wait_for_function("document.querySelectorAll('#design-cells tbody tr').length === 6",
                           timeout=120_000)
    page.wait_for_selector("#design-summary .count:has-text('6 items')")
    speeds = [c["values"][0] for c in cells(page)]
    assert all(0.1 <= v <= 0.4 for v in speeds)
    assert sorted(min(5, math.floor((v - 0.1) / 0.3 * 6)) for v in speeds) == list(range(6))
    page.fill("#design-factors input[name=high][data-factor='0']", "0.05")  # below low
    page.wait_for_selector("#design-factors .field-error:has-text('low < high')")
    assert page.locator("#design-cells tbody tr").count() == 0
    assert page.is_disabled("#design-submit")
