"""The runs table as a researcher uses it (issue 21 item 1), in Chromium against a real server
on a database of 57 runs written before it starts: the view in the address (bookmark, reload,
back button), pinned columns at 1440 px, the column chooser remembered, export of every
matching run, "select all N matching" for tags and compare, and every filter error shown."""

from __future__ import annotations

import csv
import io
import random
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from urllib.parse import quote

import pytest

from tests.browser.conftest import screenshot
from tests.vsl_lab.conftest import ADMIN, ServerProcess
from vsl_lab.db.engine import make_engine
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import Run

pytestmark = pytest.mark.browser
N = 57


def _rows() -> list[dict]:
    rng = random.Random(11)
    t0 = datetime(2026, 12, 1, tzinfo=UTC)
    rows = []
    for i in range(N):
        impact = i % 3 != 0
        rows.append({
            "status": "completed", "kind": "impact" if impact else "motion", "spec": {},
            "rig_mode": "sim", "software_version": "t", "channels": [], "gaps": [],
            "metrics_extra": {}, "sample_rate_hz": 2000.0, "n_samples": 0,
            "created_at": t0 + timedelta(minutes=i), "tags": [],
            "controller": rng.choice(["PD", "PDESO", "PDESODF"]),
            "covering": rng.choice(["rigid", "foam"]) if impact else None,
            "link_mode": rng.choice(["VSL", "CSL"]) if impact else None,
            "impact_speed_m_s": rng.choice([0.2, 0.3, 0.4]) if impact else None,
            "hic15": round(rng.uniform(0.001, 0.9), 6) if impact else None,
            "peak_force_n": round(rng.uniform(2, 90), 3) if impact else None,
            "tip_deflection_rms_mm": None if impact else round(rng.uniform(0.01, 0.5), 4)})
    return rows


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Iterator[tuple[ServerProcess, list[dict]]]:
    tmp = tmp_path_factory.mktemp("runs-table")
    db = tmp / "lab.sqlite3"
    upgrade(f"sqlite:///{db}")
    engine = make_engine(f"sqlite:///{db}")
    rows = _rows()
    with engine.begin() as conn:
        conn.execute(Run.__table__.insert(), rows)
    engine.dispose()
    srv = ServerProcess(db, tmp / "server.log")
    srv.start()
    with srv.client() as c:
        first = c.get("/api/v1/runs", params={"sort": "id", "limit": 1}).json()["items"][0]["id"]
    yield srv, [{**r, "id": first + i} for i, r in enumerate(rows)]
    srv.stop()


@pytest.fixture
def page(browser, lab):
    srv, _ = lab
    context = browser.new_context(viewport={"width": 1440, "height": 900}, accept_downloads=True)
    pg = context.new_page()
    pg.goto(srv.url + "/")
    pg.fill("#token", ADMIN)
    pg.click("#signin-form button[type=submit]")
    pg.wait_for_selector("#who:has-text('admin')")
    yield pg
    context.close()


def shown_ids(page) -> list[int]:
    return page.locator("#runs-table tbody tr").evaluate_all("rs => rs.map(r => +r.dataset.id)")


def impact_by_hic(rows, desc: bool) -> list[int]:
    imp = sorted((r for r in rows if r["kind"] == "impact"), key=lambda r: (r["hic15"], r["id"]),
                 reverse=desc)
    return [r["id"] for r in imp]


def test_the_address_holds_the_view_and_back_walks_through_views(page, lab):
    srv, rows = lab
    view = ("#/runs?filter=" + quote("kind = 'impact'") +
            "&sort=-hic15&columns=hic15,controller,covering&page=2")
    page.goto(srv.url + "/" + view)
    expected = impact_by_hic(rows, desc=True)
    page.wait_for_selector("#runs-page:has-text('page 2 of 2')")
    assert shown_ids(page) == expected[20:40]
    assert page.input_value("#runs-filter") == "kind = 'impact'"
    heads = page.locator("#runs-table thead th").evaluate_all("hs => hs.map(h => h.dataset.col)")
    assert heads == ["select", "id", "status", "kind", "hic15", "controller", "covering"]
    assert "▼" in page.inner_text("#runs-table th[data-col=hic15]")

    page.click("#runs-table th[data-col=hic15]")  # ascending, back to page 1
    page.wait_for_function("location.hash.includes('sort=hic15')")
    page.wait_for_selector("#runs-table th[data-col=hic15]:has-text('▲')")
    assert shown_ids(page) == impact_by_hic(rows, desc=False)[:20]
    assert "page=" not in page.evaluate("location.hash")

    page.go_back()  # the view before: descending, page 2
    page.wait_for_selector("#runs-page:has-text('page 2 of 2')")
    assert shown_ids(page) == expected[20:40]
    page.reload()  # the token is kept for the tab: signed in again at once
    page.wait_for_selector("#runs-page:has-text('page 2 of 2')")
    assert shown_ids(page) == expected[20:40]
    page.click("#runs-prev")
    page.wait_for_selector("#runs-page:has-text('page 1 of 2')")
    assert shown_ids(page) == expected[:20]


def test_pinned_columns_scroll_cue_and_remembered_chooser(page, lab):
    srv, _ = lab
    page.goto(srv.url + "/#/runs")
    page.wait_for_selector("#runs-count:has-text('57 runs')")
    page.click("#runs-columns-box summary")
    for name in ("peak_head_accel_g", "tracking_error_rms_rad", "peak_torque_nm", "created_at",
                 "duration_s", "software_version", "hic15_first_phase"):
        if page.locator(f"#runs-columns input[name={name}]").count():
            page.check(f"#runs-columns input[name={name}]")
            page.wait_for_selector(f"#runs-table th[data-col={name}]")
    assert "columns=" in page.evaluate("location.hash")
    page.wait_for_selector("#runs-scroll-hint:visible")
    wrap = page.locator("#runs-wrap")
    assert wrap.evaluate("w => w.scrollWidth > w.clientWidth + 100")
    first = "#runs-table tbody tr:first-child"
    before = {c: page.locator(f"{first} > :nth-child({c})").bounding_box()["x"] for c in (2, 4, 8)}
    wrap.evaluate("w => { w.scrollLeft = 300; }")
    page.wait_for_function("document.querySelector('#runs-wrap').classList.contains('scrolled')")
    after = {c: page.locator(f"{first} > :nth-child({c})").bounding_box()["x"] for c in (2, 4, 8)}
    assert after[2] == pytest.approx(before[2], abs=1)  # id pinned
    assert after[4] == pytest.approx(before[4], abs=1)  # kind pinned
    assert after[8] == pytest.approx(before[8] - 300, abs=2)  # the rest scrolls
    screenshot(page, "runs-table-pinned")

    page.uncheck("#runs-columns input[name=note]")
    page.wait_for_selector("#runs-table th[data-col=note]", state="detached")
    page.goto(srv.url + "/#/queue")
    page.wait_for_selector("#page-queue:visible")
    page.goto(srv.url + "/#/runs")  # no columns in the address: the remembered ones
    page.wait_for_selector("#runs-table th[data-col=peak_head_accel_g]")
    assert page.locator("#runs-table th[data-col=note]").count() == 0


def test_every_filter_error_is_shown_and_the_stale_rows_cleared(page, lab):
    srv, _ = lab
    page.goto(srv.url + "/#/runs")
    page.wait_for_selector("#runs-count:has-text('57 runs')")
    text = "hic15 < 'high' and colour = 'red' or controller = 'PDX'"
    page.fill("#runs-filter", text)
    page.click("#runs-form button[type=submit]")
    page.wait_for_selector("#runs-error li")
    items = page.locator("#runs-error li").all_inner_texts()
    assert len(items) == 3, items
    at = [text.index("'high'"), text.index("colour"), text.index("'PDX'")]
    assert f"@{at[0]}" in items[0] and "hic15 is a number" in items[0]
    assert f"@{at[1]}" in items[1] and "unknown field 'colour'" in items[1]
    assert f"@{at[2]}" in items[2] and "controller has no value 'PDX'" in items[2]
    assert page.locator("#runs-table tbody tr").count() == 0
    assert page.inner_text("#runs-count") == ""
    assert "invalid" in page.get_attribute("#runs-filter", "class")
    page.fill("#runs-filter", "kind = 'motion'")
    page.click("#runs-form button[type=submit]")
    page.wait_for_selector("#runs-count:has-text('19 runs')")
    assert page.inner_text("#runs-error") == ""


def test_export_holds_every_matching_run_not_the_page(page, lab):
    srv, rows = lab
    page.goto(srv.url + "/#/runs?filter=" + quote("kind = 'impact'") +
              "&sort=-hic15&columns=hic15,controller")
    page.wait_for_selector("#runs-count:has-text('38 runs')")
    with page.expect_download() as got:
        page.click("#runs-export-csv")
    text = open(got.value.path(), encoding="utf-8").read()
    table = list(csv.DictReader(io.StringIO(text)))
    assert list(table[0]) == ["id", "status", "kind", "hic15", "controller"]
    assert [int(r["id"]) for r in table] == impact_by_hic(rows, desc=True)  # 38, not 20
    by_id = {r["id"]: r for r in rows}
    assert all(float(r["hic15"]) == by_id[int(r["id"])]["hic15"] for r in table)
    page.wait_for_selector("#runs-bulk-status:has-text('exported 38 runs')")
    with page.expect_download() as got:
        page.click("#runs-export-parquet")
    import pyarrow.parquet as pq

    assert pq.read_table(got.value.path()).column("id").to_pylist() == impact_by_hic(rows, True)


def test_select_all_matching_tags_every_page_and_compares_the_filter(page, lab):
    srv, rows = lab
    page.goto(srv.url + "/#/runs?filter=" + quote("kind = 'impact'"))
    page.wait_for_selector("#runs-count:has-text('38 runs')")
    page.click("#runs-select-all")
    page.wait_for_selector("#runs-selection:has-text('All 38 runs matching')")
    assert page.inner_text("#runs-compare") == "Compare all 38 matching"
    page.fill("#runs-tag", "bulk-1")
    page.click("#runs-tag-add")
    page.wait_for_selector("#runs-bulk-status:has-text('Tagged 38 runs')")
    with srv.client() as c:
        tagged = c.get("/api/v1/runs", params={"filter": "tag = 'bulk-1'", "limit": 100}).json()
    assert sorted(r["id"] for r in tagged["items"]) == sorted(
        r["id"] for r in rows if r["kind"] == "impact")
    page.click("#runs-compare")
    page.wait_for_function("location.hash.startsWith('#/compare?filter=')")
    assert "impact" in page.evaluate("decodeURIComponent(location.hash)")
