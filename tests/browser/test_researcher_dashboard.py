"""The dashboard for researchers, in real Chromium at 1440×900: the rig panel and its E-STOP stay
in view at the bottom of every page, ``/docs`` can authorise (a bearer scheme, clean operation
ids), the sweep form offers each kind's fields (excitation's too), ``/favicon.ico`` is served and
the run page's charts line up."""

from __future__ import annotations

import re
from collections.abc import Iterator

import httpx
import pytest

from tests.browser.conftest import screenshot
from tests.vsl_lab.conftest import ADMIN, wait_item
from tests.waiting import wait_for

pytestmark = pytest.mark.browser
READY = "window.vsl && window.vsl.ready === true"
VIEWPORT = {"width": 1440, "height": 900}
FIELDS = "#form-sweep [name=field] option"
SCROLLED_TO_THE_BOTTOM = """() => { const end = document.documentElement.scrollHeight;
    window.scrollTo(0, end); return Math.abs(window.scrollY + innerHeight - end) < 2; }"""


@pytest.fixture
def page(browser, live_server) -> Iterator[object]:
    """Signed in as admin, at 1440×900 (the lab's screen)."""
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    pg.goto(live_server.url + "/")
    pg.fill("#token", ADMIN)
    pg.click("#signin-form button[type=submit]")
    pg.wait_for_selector("#who:has-text('admin')")
    yield pg
    context.close()


@pytest.fixture(scope="module")
def runs(live_server) -> dict[str, int]:
    """A motion run and an impact run, by kind."""
    with live_server.client() as c:
        c.timeout = httpx.Timeout(300)  # the interlock's first check of a kind compiles
        r = c.post("/api/v1/queue/batch", json={"items": [
            {"kind": "motion", "controller": "PDESO"}, {"kind": "impact"}]})
        assert r.status_code == 201, r.text
        done = [wait_item(c, it["id"], timeout_s=120) for it in r.json()["items"]]
    assert [d["state"] for d in done] == ["completed", "completed"], done
    return {"motion": done[0]["run_id"], "impact": done[1]["run_id"]}


def _estop_in_view(page) -> dict:
    """Where the E-STOP button is, and whether it is the element under its own centre."""
    return page.evaluate("""() => {
        const b = document.querySelector('#estop').getBoundingClientRect();
        const x = b.left + b.width / 2, y = b.top + b.height / 2;
        return { top: b.top, bottom: b.bottom, height: innerHeight,
                 onTop: document.elementFromPoint(x, y) === document.querySelector('#estop'),
                 rigTop: document.querySelector('#rig').getBoundingClientRect().top };
    }""")


@pytest.mark.safety
def test_estop_and_rig_panel_stay_in_view_at_the_bottom_of_every_page(page, live_server, runs):
    pages = {"new": "#page-new", "queue": "#page-queue", "runs": "#page-runs",
             f"run/{runs['motion']}": "#run-plots .plot",
             f"compare?ids={runs['motion']},{runs['impact']}": "#compare-table tr",
             "calibrations": "#cal-form", "view": "#page-view"}
    longest = 0
    for route, ready in pages.items():
        page.goto(f"{live_server.url}/#/{route}")
        page.wait_for_function("(name) => window.vsl.page === name", arg=route.split("/")[0]
                               .split("?")[0])
        page.wait_for_selector(ready, state="attached")
        if route.startswith(("run/", "compare")):
            page.wait_for_function(READY)
        longest = max(longest, page.evaluate("document.documentElement.scrollHeight"))
        page.wait_for_function(SCROLLED_TO_THE_BOTTOM)  # scrolls again if the page grew
        where = _estop_in_view(page)
        assert 0 <= where["top"] and where["bottom"] <= where["height"], (route, where)
        assert where["onTop"], (route, where)  # not covered by anything
        assert where["rigTop"] >= 0, (route, where)  # the whole panel, from its title
    assert longest > 2 * VIEWPORT["height"]  # the run page is long: the check meant something
    page.goto(f"{live_server.url}/#/run/{runs['motion']}")
    page.wait_for_selector("#run-plots .plot")
    page.evaluate("window.scrollTo(0, document.documentElement.scrollHeight)")
    screenshot(page, "60-estop-at-the-bottom-of-the-run-page")


def test_openapi_has_a_bearer_scheme_and_clean_unique_operation_ids(page, live_server):
    doc = page.request.get(live_server.url + "/api/v1/openapi.json").json()
    schemes = doc["components"]["securitySchemes"]
    assert {s["type"]: s["scheme"] for s in schemes.values()} == {"http": "bearer"}
    name = next(iter(schemes))
    ops = [(path, method, op) for path, item in doc["paths"].items()
           for method, op in item.items()]
    ids = [op["operationId"] for _p, _m, op in ops]
    assert len(ids) > 30 and len(set(ids)) == len(ids)
    for i in ids:
        assert re.fullmatch(r"[a-z_]+-[a-z_]+", i), i
    assert "queue-submit_item" in ids
    for path, method, op in ops:
        headers = [p["name"].lower() for p in op.get("parameters", []) if p["in"] == "header"]
        assert "authorization" not in headers, (path, method)
        if path != "/api/v1/health":  # every route but the health check takes a token
            assert op.get("security") == [{name: []}], (path, method)


def test_docs_authorize_button_signs_a_request_in(page, live_server):
    page.goto(live_server.url + "/docs")
    page.click("button.authorize")
    page.fill(".modal-ux input[type=text], .modal-ux input[type=password]", ADMIN)
    page.click(".modal-ux button.authorize[type=submit]")
    page.click(".modal-ux button.btn-done")
    op = "#operations-auth-auth-me"
    page.click(f"{op} .opblock-summary")
    page.click(f"{op} button.try-out__btn")
    page.click(f"{op} button.execute")
    status = page.locator(f"{op} .live-responses-table tbody .response-col_status").first
    status.wait_for()
    assert status.inner_text().strip() == "200"
    assert '"role": "admin"' in page.inner_text(f"{op} .live-responses-table")
    screenshot(page, "61-docs-authorized")


def test_the_sweep_form_lists_the_chosen_kinds_fields_excitation_too(page, live_server):
    page.goto(live_server.url + "/#/new")
    page.wait_for_function(f"document.querySelectorAll('{FIELDS}').length > 1")
    page.click(".tab[data-form=sweep]")
    page.select_option("#form-sweep [name=base]", "excitation")
    offered = page.eval_on_selector_all(FIELDS, "os => os.map(o => o.value)")
    # the oracle: the excitation form's own number fields (its lists are not sweepable)
    numbers = page.eval_on_selector_all("#form-excitation input[type=number]",
                                        "els => els.map(e => e.name)")
    assert {"multisine_s", "f_min_hz", "f_max_hz", "tones", "rest_s"} <= set(numbers)
    assert set(numbers) <= set(offered), set(numbers) - set(offered)
    assert "target_angle_rad" not in offered  # an excitation has no target angle
    assert "impact_speed_m_s" not in offered
    page.select_option("#form-sweep [name=field]", "tones")
    for name, value in (("start", "4"), ("stop", "6"), ("step", "1")):
        page.fill(f"#form-sweep [name={name}]", value)
    page.dispatch_event("#form-sweep [name=step]", "change")
    page.wait_for_selector("#sweep-preview:has-text('3 items')")
    assert page.inner_text("#sweep-preview") == "3 items: tones = 4, 5, 6"
    page.select_option("#form-sweep [name=base]", "impact")
    assert "impact_speed_m_s" in page.eval_on_selector_all(FIELDS, "os => os.map(o => o.value)")
    page.goto(live_server.url + "/#/runs")
    page.click("#runs-help summary")
    assert "'excitation'" in page.inner_text("#runs-help-fields")  # kind's words, all of them


def test_favicon_is_served_and_shown(page, live_server):
    r = page.request.get(live_server.url + "/favicon.ico")
    assert r.status == 200 and r.headers["content-type"].startswith("image/svg+xml")
    failed: list[str] = []
    page.on("response", lambda resp: failed.append(resp.url) if resp.status >= 400 else None)
    page.reload()
    page.wait_for_selector("#who:has-text('admin')")
    href = page.get_attribute("link[rel=icon]", "href")
    width = page.evaluate("""(src) => new Promise((ok, bad) => {
        const img = new Image(); img.onload = () => ok(img.naturalWidth); img.onerror = bad;
        img.src = src; })""", href)
    assert width > 0
    assert not failed, failed


def test_the_run_pages_charts_line_up_the_stiffness_one_too(page, live_server, runs):
    page.goto(f"{live_server.url}/#/run/{runs['motion']}")
    page.wait_for_function(READY)
    page.wait_for_function("window.vsl.plots.stiffness && window.vsl.plots.angle")
    areas = page.evaluate("""() => ['angle', 'error', 'velocity', 'tip', 'torque', 'stiffness']
        .map((n) => { const r = window.vsl.plots[n].over.getBoundingClientRect();
                      return [n, Math.round(r.left), Math.round(r.width),
                              Math.round(window.vsl.plots[n].axes[1]._size)]; })""")
    stiffness = areas[-1]
    for name, left, width, axis in areas:
        assert (left, width, axis) == tuple(stiffness[1:]), (name, areas)


def test_an_idle_lab_reads_idle_and_a_paused_one_paused(page, live_server) -> None:
    """Issue 21 item 5: the queue's header said "running · 0 queued" for an idle lab; it now
    says what the API's ``GET /queue`` says, and nothing else."""
    with live_server.client() as c:
        q = wait_for(lambda: (got := c.get("/api/v1/queue").json())["running_item_id"] is None
                     and not got["queued"] and got, 180, "an idle queue", 0.1)
        assert q["paused"] is False
        page.goto(live_server.url + "/#/queue")
        page.wait_for_selector("#queue-state:has-text('queued')")
        assert page.inner_text("#queue-state") == "idle · 0 queued"
        assert c.post("/api/v1/queue/pause").status_code == 200
        try:
            page.goto(live_server.url + "/#/runs")
            page.goto(live_server.url + "/#/queue")
            page.wait_for_selector("#queue-state:has-text('paused')")
            assert page.inner_text("#queue-state") == "paused · 0 queued"
        finally:
            c.post("/api/v1/queue/resume")


QUEUE_VIEW = """() => {
    const rows = [...document.querySelectorAll('#queue-table tbody tr')].map((tr) => ({
        id: tr.dataset.item, state: tr.querySelector('.state').textContent,
        position: tr.children[2].textContent, bar: tr.querySelector('progress') !== null }));
    return { header: document.querySelector('#queue-state').textContent, rows };
}"""


def test_the_live_queue_during_a_sweep_agrees_with_itself(page, live_server) -> None:
    """Issue 21 item 5: during a sweep an item was listed twice at position 1, queued items
    showed full progress bars and the header's count disagreed with the table. Sampled while
    24 impacts run: each item once, positions 1…n for the queued ones, bars only on running
    items, and the header's count is the table's."""
    import time

    with live_server.client() as c:
        c.timeout = httpx.Timeout(300)
        c.post("/api/v1/queue/pause")
        r = c.post("/api/v1/queue/batch", json={"items": [
            {"kind": "impact", "seed": s, "covering": "foam" if s % 2 else "rigid"}
            for s in range(24)]})
        assert r.status_code == 201, r.text
        ids = [it["id"] for it in r.json()["items"]]
        page.goto(live_server.url + "/#/queue")
        page.wait_for_selector(f"#queue-table tr[data-item='{ids[-1]}']")
        c.post("/api/v1/queue/resume")
        seen_running, deadline = 0, time.monotonic() + 300
        while c.get(f"/api/v1/queue/items/{ids[-1]}").json()["state"] in ("queued", "running"):
            assert time.monotonic() < deadline
            view = page.evaluate(QUEUE_VIEW)
            rows = view["rows"]
            assert len({r["id"] for r in rows}) == len(rows), view
            queued = [r for r in rows if r["state"] == "queued"]
            assert [r["position"] for r in queued] == [str(i + 1) for i in range(len(queued))], view
            assert not any(r["bar"] for r in queued), view
            assert view["header"].endswith(f" · {len(queued)} queued"), view
            seen_running += any(r["state"] == "running" for r in rows)
            time.sleep(0.05)
        assert seen_running > 0  # the samples saw the queue move
        for item_id in ids:
            wait_item(c, item_id)
