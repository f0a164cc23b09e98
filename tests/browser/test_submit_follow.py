"""Where an experiment is submitted, the researcher follows it (issue 21 item 6): the item's
state and progress, then its key results and a link to its run; the run links back to the
item, and the queue's rows link to their runs."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest

from tests.browser.conftest import screenshot, sign_in
from tests.vsl_lab.conftest import ADMIN, ServerProcess

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[ServerProcess]:
    tmp = tmp_path_factory.mktemp("follow")
    srv = ServerProcess(tmp / "lab.sqlite3", tmp / "server.log")
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture
def page(browser, server):
    pg = sign_in(browser, server, ADMIN, width=1440)
    pg.wait_for_selector("#who:has-text('admin')")
    yield pg
    pg.context.close()


def test_the_form_follows_the_item_to_its_results_and_run(page, server):
    with server.client() as c:  # two items that never run: item numbers ≠ run numbers
        assert c.post("/api/v1/queue/pause").status_code == 200
        for _ in range(2):
            it = c.post("/api/v1/queue/items", json={"kind": "impact"}).json()
            assert c.post(f"/api/v1/queue/items/{it['id']}/cancel").status_code == 200
        assert c.post("/api/v1/queue/resume").status_code == 200
    page.goto(server.url + "/#/new")
    page.click(".tab[data-form=impact]")
    page.click("#form-impact button[type=submit]")
    page.wait_for_selector("#submitted:has-text('queued item')", timeout=240_000)
    item_id = int(re.findall(r"\d+", page.inner_text("#submitted"))[0])
    row = f"#submit-follow li[data-item='{item_id}']"
    page.wait_for_selector(row)
    assert page.get_attribute(f"{row} a.item-link", "href") == f"#/queue?item={item_id}"
    page.wait_for_selector(f"{row}.completed a.run-link", timeout=240_000)
    page.wait_for_selector(f"{row} dd[data-metric=hic15]")
    with server.client() as c:
        item = c.get(f"/api/v1/queue/items/{item_id}").json()
        run = c.get(f"/api/v1/runs/{item['run_id']}").json()
    assert run["id"] != item_id
    assert page.get_attribute(f"{row} a.run-link", "href") == f"#/run/{run['id']}"
    assert page.inner_text(f"{row} a.run-link") == f"run {run['id']}"
    shown = {el.get_attribute("data-metric"): float(el.inner_text())
             for el in page.locator(f"{row} dd.metric").all()}
    for name in ("hic15", "peak_force_n", "peak_head_accel_g"):
        assert shown[name] == pytest.approx(run[name], rel=1e-3), name
    assert "tip_deflection_rms_mm" not in shown  # a motion metric: not an impact's result
    screenshot(page, "submit-follow")

    page.click(f"{row} a.run-link")  # the run links back to its item
    page.wait_for_selector(f"#run-links a.item-link[href='#/queue?item={item_id}']")
    page.goto(server.url + f"/#/queue?item={item_id}")  # and the queue to the run
    page.wait_for_selector(f"#history-table tr[data-item='{item_id}'] a.run-link")
    assert page.get_attribute(f"#history-table tr[data-item='{item_id}'] a.run-link",
                              "href") == f"#/run/{run['id']}"


def test_a_running_queue_item_links_to_its_run(page, server):
    with server.client() as c:  # real time: it runs for seconds, long enough to be seen
        c.post("/api/v1/queue/pause")  # an item that never runs: item numbers ≠ run numbers
        never = c.post("/api/v1/queue/items", json={"kind": "impact"}).json()
        c.post(f"/api/v1/queue/items/{never['id']}/cancel")
        c.post("/api/v1/queue/resume")
        item = c.post("/api/v1/queue/items", json={"kind": "motion", "realtime": True,
                                                    "target_angle_rad": 1.0}).json()
    page.goto(server.url + "/#/queue")
    link = f"#queue-table tr[data-item='{item['id']}'] a.run-link"
    href = page.wait_for_selector(link, timeout=240_000).get_attribute("href")
    with server.client() as c:
        live = c.get(f"/api/v1/queue/items/{item['id']}").json()
    assert live["run_id"] is not None
    assert live["run_id"] != item["id"]
    assert href == f"#/run/{live['run_id']}"
