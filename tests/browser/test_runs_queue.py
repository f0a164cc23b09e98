"""The runs table and the queue page in a real browser: columns from the registry, sorting,
pages with the total count, tags and notes edited in place, run ↔ queue item links; the queue's
history, move up and down, resubmit and edit-and-resubmit."""

from __future__ import annotations

import json
import time

import pytest

from tests.browser.conftest import screenshot
from tests.browser.seed import seed

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def runs(live_server):
    return seed(live_server, motion_seeds=(0, 1))  # 16 + 6 = 22 runs: two pages of 20


def row_ids(page) -> list[int]:
    return page.locator("#runs-table tbody tr").evaluate_all("rs => rs.map(r => +r.dataset.id)")


def test_columns_sorting_and_pages(page, live_server, runs):
    with live_server.client() as c:
        registry = c.get("/api/v1/registry").json()
    page.goto(live_server.url + "/#/runs")
    page.wait_for_selector("#runs-count:has-text('22 runs')")
    assert page.inner_text("#runs-page") == "page 1 of 2"
    assert page.locator("#runs-table tbody tr").count() == 20
    # the chooser offers every metric and parameter of the registry, labelled with units
    offered = page.locator("#runs-columns input").evaluate_all("els => els.map(e => e.name)")
    assert {m["name"] for m in registry["metrics"]} | {p["name"] for p in registry["parameters"]
                                                       } <= set(offered)
    page.click("#runs-columns-box summary")
    page.check("#runs-columns input[name=peak_head_accel_g]")
    page.wait_for_selector("#runs-table th[data-col=peak_head_accel_g]:has-text('[g]')")
    page.uncheck("#runs-columns input[name=note]")
    page.wait_for_selector("#runs-table th[data-col=note]", state="detached")
    # click-to-sort: ascending, then descending, as the API sorts
    page.fill("#runs-filter", "kind = 'impact'")
    page.click("#runs-form button[type=submit]")
    page.wait_for_selector("#runs-count:has-text('16 runs')")
    page.click("#runs-table th[data-col=hic15]")
    page.wait_for_selector("#runs-table th[data-col=hic15]:has-text('▲')")
    with live_server.client() as c:
        asc = c.get("/api/v1/runs", params={"filter": "kind = 'impact'", "sort": "hic15",
                                            "limit": 20}).json()["items"]
    ids = row_ids(page)
    assert ids == [r["id"] for r in asc]
    page.click("#runs-table th[data-col=hic15]")
    page.wait_for_selector("#runs-table th[data-col=hic15]:has-text('▼')")
    ids = row_ids(page)
    assert ids == [r["id"] for r in reversed(asc)]
    # previous / next over everything
    page.fill("#runs-filter", "")
    page.click("#runs-table th[data-col=impact_speed_m_s]")
    page.wait_for_selector("#runs-page:has-text('page 1 of 2')")
    first = set(row_ids(page))
    page.click("#runs-next")
    page.wait_for_selector("#runs-page:has-text('page 2 of 2')")
    second = set(row_ids(page))
    assert len(second) == 2 and not first & second
    assert first | second == {r["id"] for r in runs["impact"] + runs["motion"]}
    assert page.is_disabled("#runs-next") and page.is_enabled("#runs-prev")
    page.click("#runs-prev")
    page.wait_for_selector("#runs-page:has-text('page 1 of 2')")
    screenshot(page, "22-runs-table")


def test_tags_and_notes_are_edited_in_place_and_errors_shown(page, live_server, runs):
    run = runs["impact"][-1]  # on the first page (newest first)
    page.goto(live_server.url + "/#/runs")
    page.wait_for_selector(f"#runs-table tr[data-id='{run['id']}']")
    if not page.locator("#runs-table th[data-col=note]").count():
        page.click("#runs-columns-box summary")
        page.check("#runs-columns input[name=note]")
    cell = f"#runs-table tr[data-id='{run['id']}'] .editable.tags"
    page.click(cell)
    page.fill(f"{cell} input", "fig16, foam-test")
    page.press(f"{cell} input", "Enter")
    page.wait_for_selector(f"{cell}:has-text('fig16, foam-test')")
    note = f"#runs-table tr[data-id='{run['id']}'] .editable.note"
    page.click(note)
    page.fill(f"{note} input", "first of the speed series")
    page.press(f"{note} input", "Enter")
    page.wait_for_selector(f"{note}:has-text('first of the speed series')")
    with live_server.client() as c:
        stored = c.get(f"/api/v1/runs/{run['id']}").json()
    assert stored["tags"] == ["fig16", "foam-test"]
    assert stored["note"] == "first of the speed series"
    assert page.url.endswith("#/runs")  # editing does not open the run
    page.click(cell)
    page.fill(f"{cell} input", "no spaces allowed")
    page.press(f"{cell} input", "Enter")
    page.wait_for_selector(f"{cell} .field-error:has-text('not saved')")
    error = page.inner_text("#runs-error")
    assert "tags not saved" in error and "tags must be" in error and "HTTP 422" in error
    screenshot(page, "23-runs-edit-in-place")


def test_a_run_links_to_its_queue_item_and_back(page, live_server, runs):
    run = runs["motion"][0]
    page.goto(live_server.url + f"/#/run/{run['id']}")
    page.wait_for_function("window.vsl && window.vsl.ready === true")
    page.click("#run-links a.item-link")
    page.wait_for_selector("#queue-item:not([hidden]) h3")
    with live_server.client() as c:
        item = c.get(f"/api/v1/runs/{run['id']}").json()["queue_item_id"]
        assert c.get(f"/api/v1/queue/items/{item}").json()["run_id"] == run["id"]
    assert page.evaluate("location.hash") == f"#/queue?item={item}"
    assert page.inner_text("#queue-item h3") == f"Item {item} completed"
    page.click("#queue-item a.run-link")
    page.wait_for_function(f"window.vsl.ready === true && window.vsl.run.id === {run['id']}")
    # and the runs table's column links each run to its item
    page.goto(live_server.url + "/#/runs")
    page.wait_for_selector(f"#runs-table tr[data-id='{run['id']}'] td.queue_item a")
    assert page.get_attribute(f"#runs-table tr[data-id='{run['id']}'] td.queue_item a",
                              "href") == f"#/queue?item={item}"


def test_queue_history_move_down_and_up_resubmit_and_edit(page, live_server, runs):
    c = live_server.client()
    try:
        assert c.post("/api/v1/queue/pause").status_code == 200
        made = c.post("/api/v1/queue/batch", json={"items": [
            {"kind": "impact", "impact_speed_m_s": v} for v in (0.21, 0.22, 0.23)]}).json()
        a, b, d = (it["id"] for it in made["items"])
        page.goto(live_server.url + "/#/queue")
        page.wait_for_selector(f"#queue-table tr[data-item='{a}']")
        assert page.locator("#queue-states").inner_text().split(" · ")[:2] == ["queued", "running"]

        def order() -> list[int]:
            items = c.get("/api/v1/queue/items").json()["items"]
            return [it["id"] for it in sorted((i for i in items if i["state"] == "queued"),
                                              key=lambda i: i["position"])]

        assert order() == [a, b, d]
        assert page.is_disabled(f"#queue-table tr[data-item='{a}'] button.up")
        page.click(f"#queue-table tr[data-item='{a}'] button.down")
        page.wait_for_function(f"document.querySelector(\"#queue-table tr[data-item='{a}'] "
                               "td:nth-child(3)\").textContent === '2'")
        assert order() == [b, a, d]
        page.click(f"#queue-table tr[data-item='{d}'] button.up")
        page.wait_for_function(f"document.querySelector(\"#queue-table tr[data-item='{d}'] "
                               "td:nth-child(3)\").textContent === '2'")
        assert order() == [b, d, a]
        assert page.is_disabled(f"#queue-table tr[data-item='{a}'] button.down")
        # the history: finished items with links to their runs, state words as the API's
        done = c.get("/api/v1/queue/history", params={"limit": 20}).json()["items"]
        first = page.locator("#history-table tbody tr").first
        assert first.get_attribute("data-item") == str(done[0]["id"])
        assert first.locator(".state").inner_text() == done[0]["state"] == "completed"
        assert first.locator("a.run-link").get_attribute("href") == f"#/run/{done[0]['run_id']}"
        # resubmit a finished item: a new queued item with the same spec
        before = {it["id"] for it in c.get("/api/v1/queue/items").json()["items"]}
        first.locator("button.resubmit").click()
        page.wait_for_function("location.hash.startsWith('#/queue?item=')")
        new = int(page.evaluate("location.hash").split("=")[1])
        assert new not in before
        assert c.get(f"/api/v1/queue/items/{new}").json()["spec"] == done[0]["spec"]
        page.wait_for_selector(f"#queue-item h3:has-text('Item {new}')")
        # edit and resubmit: a bad value shows the API's error, a good one queues the edit
        page.locator("#queue-item button.edit").click()
        spec = json.loads(page.input_value("#queue-item textarea"))
        assert spec["kind"] == "motion"  # the last seeded item
        page.fill("#queue-item textarea", json.dumps({**spec, "v_max_rad_s": 5}))
        page.click("#queue-item button.submit-edited")
        page.wait_for_selector("#queue-item .spec-editor .form-error:has-text('HTTP 422')")
        error = page.inner_text("#queue-item .spec-editor .form-error")
        assert "v_max_rad_s = 5 rad/s exceeds" in error
        screenshot(page, "24-queue-edit-refused")
        page.fill("#queue-item textarea", json.dumps({**spec, "v_max_rad_s": 0.9}))
        page.click("#queue-item button.submit-edited")
        page.wait_for_function(f"location.hash.startsWith('#/queue?item=') && "
                               f"location.hash !== '#/queue?item={new}'")
        edited = int(page.evaluate("location.hash").split("=")[1])
        assert c.get(f"/api/v1/queue/items/{edited}").json()["spec"]["v_max_rad_s"] == 0.9
        page.wait_for_selector(f"#queue-table tr[data-item='{edited}']")
        screenshot(page, "25-queue-history")
    finally:
        c.post("/api/v1/queue/resume")
        c.close()
    deadline = time.monotonic() + 60
    while c_items_left(live_server):
        assert time.monotonic() < deadline
        time.sleep(0.2)


def c_items_left(server) -> int:
    with server.client() as c:
        return int(c.get("/api/v1/queue").json()["queued"])
