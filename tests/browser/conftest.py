"""A real server (viewer on) and headless Chromium from Debian, driven by Playwright."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.vsl_lab.conftest import ADMIN, ServerProcess, free_port

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    """One Chromium per module, not per session: Playwright's sync API keeps an asyncio loop
    running on the main thread while it is open, which breaks every later test that calls
    ``asyncio.run()`` or opens Playwright itself (e.g. tests/vsl_lab/test_offline_docs.py)."""
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing; .ci/run installs Debian's chromium")
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def live_server(tmp_path_factory) -> Iterator[ServerProcess]:
    tmp = tmp_path_factory.mktemp("browser")
    srv = ServerProcess(tmp / "lab.sqlite3", tmp / "server.log")
    srv.env["VSL_LAB_VIEWER_ENABLED"] = "true"
    srv.env["VSL_LAB_VIEWER_PORT"] = str(free_port())
    srv.start()
    yield srv
    srv.stop()


def sign_in(browser, server: ServerProcess, token: str, width: int = 1400):
    """A page of a new browser context ``width`` px wide, signed in with ``token`` (close its
    context after)."""
    context = browser.new_context(viewport={"width": width, "height": 1000})
    pg = context.new_page()
    pg.goto(server.url + "/")
    pg.fill("#token", token)
    pg.click("#signin-form button[type=submit]")
    pg.wait_for_selector("#who:not(:empty)")
    return pg


@pytest.fixture
def page(browser, live_server):
    pg = sign_in(browser, live_server, ADMIN)
    pg.wait_for_selector("#who:has-text('admin')")
    yield pg
    pg.context.close()


def screenshot(page, name: str) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


def clean_artifacts() -> None:
    shutil.rmtree(ARTIFACTS, ignore_errors=True)
