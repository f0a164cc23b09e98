"""The viser viewer's server starts in the lab process, on localhost, as a display."""

import httpx

from tests.vsl_lab.conftest import free_port
from vsl_lab.lab import Lab
from vsl_lab.settings import Settings


def test_viewer_serves_on_localhost(tmp_path):
    port = free_port()
    lab = Lab(Settings(database_url=f"sqlite:///{tmp_path / 'v.sqlite3'}", viewer_port=port,
                       bootstrap_token="vsl_viewer_test_token_123"))
    lab.start()
    try:
        assert lab.viewer is not None
        assert lab.viewer.get_host() == "127.0.0.1"
        r = httpx.get(f"http://127.0.0.1:{lab.viewer.get_port()}/", timeout=10)
        assert r.status_code == 200
    finally:
        lab.stop()
