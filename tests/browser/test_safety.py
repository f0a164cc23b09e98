"""The dashboard's safety state in a real browser: e-stopped, unconfirmed e-stop, paused queue,
and the errors of failed actions."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator

import pytest

from tests.browser.conftest import screenshot, sign_in
from tests.vsl_lab.conftest import ADMIN, ServerProcess, free_port

pytestmark = pytest.mark.browser
RED = "rgb(196, 22, 28)"


def _background(page, selector: str) -> str:
    return str(page.eval_on_selector(selector, "e => getComputedStyle(e).backgroundColor"))


def test_estop_shows_a_red_banner_and_the_queue_waits_until_resumed(browser, live_server):
    page = sign_in(browser, live_server, ADMIN)
    c = live_server.client()
    try:
        page.goto(live_server.url + "/#/new")
        assert page.is_hidden("#safety-banner")
        page.click("#estop")
        page.wait_for_selector("#safety-banner.estopped:has-text('E-STOPPED')")
        banner = page.inner_text("#safety-banner")
        assert "queue is paused" in banner and "new items will wait" in banner
        assert _background(page, "#safety-banner") == RED
        assert page.is_visible("#banner-reset") and page.is_visible("#banner-resume")
        page.wait_for_selector("#form-motion .paused-note:has-text('new items will wait')")
        screenshot(page, "10-estopped")
        # a submission while e-stopped is accepted and says it will wait
        page.click(".tab[data-form=impact]")
        page.fill("#form-impact [name=impact_speed_m_s]", "0.2")
        page.wait_for_selector("#form-impact .paused-note:has-text('new items will wait')")
        page.click("#form-impact button[type=submit]")
        page.wait_for_selector("#submitted:has-text('the queue is paused')")
        item_id = int(re.findall(r"\d+", page.inner_text("#submitted"))[0])
        # reset clears the rig's e-stop, not the pause
        page.click("#banner-reset")
        page.wait_for_selector("#safety-banner.paused:has-text('Queue paused')")
        assert not c.get("/api/v1/rig").json()["estopped"]
        assert c.get("/api/v1/queue").json()["paused"]
        assert page.is_hidden("#banner-reset") and page.is_visible("#form-impact .paused-note")
        time.sleep(1.0)
        assert c.get(f"/api/v1/queue/items/{item_id}").json()["state"] == "queued"
        screenshot(page, "11-reset-queue-still-paused")
        page.click("#banner-resume")
        page.wait_for_selector("#safety-banner", state="hidden")
        assert page.is_hidden("#form-impact .paused-note")
        deadline = time.monotonic() + 60
        while c.get(f"/api/v1/queue/items/{item_id}").json()["state"] != "completed":
            assert time.monotonic() < deadline
            time.sleep(0.1)
    finally:
        c.post("/api/v1/rig/reset")
        c.post("/api/v1/queue/resume")
        c.close()
        page.context.close()


def test_a_failed_action_shows_its_error(browser, live_server):
    with live_server.client() as c:
        token = c.post("/api/v1/tokens", json={"name": "watcher", "role": "viewer"}).json()["token"]
    page = sign_in(browser, live_server, token)
    page.click("#estop")
    page.wait_for_selector("#estop-alert:has-text('HTTP 403')")
    text = page.inner_text("#estop-alert")
    assert "E-STOP NOT CONFIRMED" in text and "operator role" in text
    assert _background(page, "#estop-alert") == RED
    page.goto(live_server.url + "/#/queue")
    page.click("#pause")
    page.wait_for_selector("#action-error:has-text('Pause failed')")
    assert "operator role" in page.inner_text("#action-error")
    screenshot(page, "12-viewer-token-refused")
    page.context.close()


@pytest.fixture
def unreachable_rig(tmp_path) -> Iterator[ServerProcess]:
    """A server bridged to a port where nothing listens: an e-stop cannot be confirmed."""
    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.env["VSL_LAB_RIG"] = f"bridge://127.0.0.1:{free_port()}"
    srv.start()
    yield srv
    srv.stop()


def test_an_unconfirmed_estop_is_shown_in_red_with_use_the_hardware_stop(browser,
                                                                         unreachable_rig):
    page = sign_in(browser, unreachable_rig, ADMIN)
    page.click("#estop")
    page.wait_for_selector("#estop-alert:not([hidden])")
    text = page.inner_text("#estop-alert")
    assert "E-STOP NOT CONFIRMED" in text and "use the hardware stop" in text.lower()
    assert page.get_attribute("#estop-alert", "data-status") == "503"
    assert _background(page, "#estop-alert") == RED
    page.wait_for_selector("#safety-banner:not([hidden])")  # and the queue holds
    banner = page.inner_text("#safety-banner")
    assert "not connected" in banner and "torque off" not in banner  # no claim that it stopped
    screenshot(page, "13-estop-unconfirmed")
    page.context.close()


def test_a_revoked_token_signs_the_dashboard_out(browser, live_server):
    """Finding 12 as a person sees it: the stream of a revoked token ends, and the page goes
    back to the sign-in form saying why, instead of retrying forever."""
    c = live_server.client()
    made = c.post("/api/v1/tokens", json={"name": "short-lived", "role": "viewer"}).json()
    page = sign_in(browser, live_server, made["token"])
    try:
        assert page.is_visible("#app")
        assert c.delete(f"/api/v1/tokens/{made['id']}").status_code in (200, 204)
        page.wait_for_selector("#signin:not([hidden])", timeout=15_000)
        assert "revoked" in page.inner_text("#signin-error")
        assert page.evaluate("sessionStorage.getItem('vsl_token')") is None
        screenshot(page, "14-revoked-token-signed-out")
    finally:
        page.context.close()
        c.close()
