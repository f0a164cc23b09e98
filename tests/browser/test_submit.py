"""The sweep form in a real browser: the server expands it (values rounded to the step's
precision), a zero step or an empty field is a field error, and the batch is queued."""

from __future__ import annotations

import re

import pytest

from tests.browser.conftest import screenshot

pytestmark = pytest.mark.browser


def test_a_sweep_is_expanded_by_the_server_and_bad_steps_are_field_errors(page, live_server):
    page.goto(live_server.url + "/#/new")
    page.click(".tab[data-form=sweep]")
    page.fill("#form-sweep [name=step]", "0.1")
    page.dispatch_event("#form-sweep [name=step]", "change")
    page.wait_for_selector("#sweep-preview:has-text('5 items')")
    assert page.inner_text("#sweep-preview") == (
        "5 items: impact_speed_m_s = 0.1, 0.2, 0.3, 0.4, 0.5")
    page.fill("#form-sweep [name=step]", "0")
    page.dispatch_event("#form-sweep [name=step]", "change")
    page.wait_for_selector("#form-sweep [name=step].invalid")
    assert page.locator("#form-sweep .field-error").count() >= 1
    assert page.inner_text("#sweep-preview") == ""
    page.fill("#form-sweep [name=step]", "")
    page.click("#form-sweep button[type=submit]")
    page.wait_for_selector("#form-sweep [name=step].invalid")
    screenshot(page, "34-sweep-refused")
    page.fill("#form-sweep [name=step]", "0.1")
    page.click("#form-sweep button[type=submit]")
    page.wait_for_selector("#submitted:has-text('queued item')")
    ids = [int(x) for x in re.findall(r"\d+", page.inner_text("#submitted"))]
    assert len(ids) == 5
    with live_server.client() as c:
        speeds = [c.get(f"/api/v1/queue/items/{i}").json()["spec"]["impact_speed_m_s"]
                  for i in ids]
    assert speeds == [0.1, 0.2, 0.3, 0.4, 0.5]  # not 0.30000000000000004
    assert page.get_attribute("#submitted a", "href") == f"#/queue?item={ids[0]}"
