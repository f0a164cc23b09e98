"""``/docs`` works offline: Swagger UI's files come from this server (npm's swagger-ui-dist),
and real Chromium renders the API's operations without one request to another host."""

from __future__ import annotations

import os
import re
from pathlib import Path
from urllib.parse import urlparse

import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import ServerProcess

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def test_docs_html_references_only_this_server(client: TestClient) -> None:
    r = client.get("/docs", headers={"Authorization": ""})
    assert r.status_code == 200, r.text
    html = r.text
    assert "http://" not in html and "https://" not in html and "//cdn" not in html
    refs = re.findall(r"""(?:src|href)=["']([^"']+)["']""", html)
    assert len(refs) >= 3
    for ref in refs:
        assert ref.startswith("/") and not ref.startswith("//"), ref
        asset = client.get(ref)
        assert asset.status_code == 200, ref
    assert "validatorUrl" in html  # Swagger UI's online validator is off
    assert client.get("/redoc").status_code == 404  # ReDoc would load from a CDN


@pytest.mark.browser
def test_chromium_renders_docs_without_leaving_the_server(tmp_path: Path) -> None:
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing")
        pytest.skip("chromium not installed")
    from playwright.sync_api import sync_playwright

    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.start()
    hosts: list[str] = []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                                         args=["--no-sandbox", "--disable-gpu",
                                               "--disable-background-networking"])
            page = browser.new_page()
            page.on("request", lambda req: hosts.append(urlparse(req.url).netloc))
            page.goto(srv.url + "/docs")
            page.wait_for_selector(".opblock-summary-path[data-path='/api/v1/registry']",
                                   timeout=30_000)
            title = page.text_content(".swagger-ui .info .title") or ""
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "docs-offline.png"))
            browser.close()
    finally:
        srv.stop()
    assert "VSL Lab" in title
    assert hosts and set(hosts) == {f"127.0.0.1:{srv.port}"}, set(hosts)
