"""Deleting "all N matching" from the runs table, in Chromium against a real server: the confirm
dialog states the count, every matching run (on every page) is deleted, the table then shows the
rest."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from urllib.parse import quote

import pytest

from tests.vsl_lab.conftest import ADMIN, ServerProcess
from vsl_lab.db.engine import make_engine
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import Run

pytestmark = pytest.mark.browser
N = 75


def _rows() -> list[dict]:
    t0 = datetime(2026, 12, 1, tzinfo=UTC)
    return [{"status": "completed", "kind": "impact" if i % 3 else "motion", "spec": {},
             "rig_mode": "sim", "software_version": "t", "channels": [], "gaps": [],
             "metrics_extra": {}, "sample_rate_hz": 2000.0, "n_samples": 0,
             "created_at": t0 + timedelta(minutes=i), "tags": [],
             "covering": ("foam" if i % 2 else "rigid") if i % 3 else None}
            for i in range(N)]


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Iterator[tuple[ServerProcess, list[dict]]]:
    tmp = tmp_path_factory.mktemp("runs-delete")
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


def shown_ids(page) -> list[int]:
    return page.locator("#runs-table tbody tr").evaluate_all("rs => rs.map(r => +r.dataset.id)")


def test_delete_all_matching_deletes_every_page_of_the_filter(browser, lab):
    srv, rows = lab
    doomed = {r["id"] for r in rows if r["kind"] == "impact" and r["covering"] == "foam"}
    rest = sorted((r["id"] for r in rows if r["id"] not in doomed), reverse=True)
    assert len(doomed) == 25  # more than a page of 20
    context = browser.new_context(viewport={"width": 1440, "height": 900})
    page = context.new_page()
    dialogs: list[str] = []

    def accept(d):
        dialogs.append(d.message)
        d.accept()

    page.on("dialog", accept)
    page.goto(srv.url + "/")
    page.fill("#token", ADMIN)
    page.click("#signin-form button[type=submit]")
    page.wait_for_selector("#who:has-text('admin')")
    page.goto(srv.url + "/#/runs?filter=" + quote("kind = 'impact' and covering = 'foam'"))
    page.wait_for_selector("#runs-count:has-text('25 runs')")
    assert page.is_disabled("#runs-delete")
    page.click("#runs-select-all")
    page.wait_for_selector("#runs-selection:has-text('All 25 runs matching')")
    assert page.inner_text("#runs-delete") == "Delete all 25 matching"
    page.click("#runs-delete")
    page.wait_for_selector("#runs-bulk-status:has-text('Deleted 25 runs')")
    assert len(dialogs) == 1 and "Delete 25 runs" in dialogs[0]
    page.wait_for_selector("#runs-count:has-text('0 runs')")
    assert shown_ids(page) == []
    with srv.client() as c:
        left = c.get("/api/v1/runs", params={"sort": "-id", "limit": 1000}).json()
    assert [r["id"] for r in left["items"]] == rest
    page.goto(srv.url + "/#/runs")  # the table shows the rest
    page.wait_for_selector(f"#runs-count:has-text('{len(rest)} runs')")
    assert shown_ids(page) == rest[:20]
    context.close()
