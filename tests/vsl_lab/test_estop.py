"""E-STOP tells the truth (findings 3 and 4 of issue 10).

200 only when the rig confirmed the stop; otherwise 503 saying to use the hardware stop. After
an e-stop the queue stays paused until an operator resumes it, a reset does not resume it, and a
full disk does not make an e-stop fail.
"""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from tests.vsl_lab.conftest import ADMIN, ServerProcess, auth, free_port, wait_item
from vsl_lab.api.app import create_app
from vsl_lab.db.models import KeyValue
from vsl_lab.settings import Settings

pytestmark = pytest.mark.safety

API = "/api/v1"


def test_estop_holds_the_queue_until_resumed(client: TestClient) -> None:
    running = client.post(f"{API}/queue/items", json={"kind": "motion", "realtime": True}).json()
    wait_item(client, running["id"], states=("running",))
    r = client.post(f"{API}/rig/estop")
    assert r.status_code == 200, r.text
    assert r.json()["estopped"] and r.json()["queue_held"]
    assert wait_item(client, running["id"])["state"] == "aborted"
    assert client.get(f"{API}/queue").json()["paused"] is True
    # reset clears the rig's e-stop, not the queue's pause
    r = client.post(f"{API}/rig/reset")
    assert r.status_code == 200 and not r.json()["estopped"]
    assert any("paused" in n for n in r.json()["notes"])
    waiting = client.post(f"{API}/queue/items", json={"kind": "impact"}).json()
    time.sleep(1.0)
    assert client.get(f"{API}/queue/items/{waiting['id']}").json()["state"] == "queued"
    assert client.get(f"{API}/queue").json()["paused"] is True
    assert client.post(f"{API}/queue/resume").status_code == 200
    assert wait_item(client, waiting["id"])["state"] == "completed"


def test_estop_without_a_rig_answers_503_and_pauses(tmp_path: Path) -> None:
    """A bridged rig that is not there cannot confirm: a real server process says so."""
    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.env["VSL_LAB_RIG"] = f"bridge://127.0.0.1:{free_port()}"
    srv.start()
    try:
        with srv.client() as c:
            r = c.post(f"{API}/rig/estop")
            assert r.status_code == 503, r.text
            body = r.json()
            assert "hardware stop" in body["message"].lower()
            assert "did not confirm" in body["message"]
            assert c.get(f"{API}/queue").json()["paused"] is True
            assert c.get(f"{API}/rig").json()["estopped"] is True
    finally:
        srv.stop()


def test_estop_on_a_full_disk_still_stops_and_answers(tmp_path: Path) -> None:
    path = tmp_path / "full.sqlite3"
    settings = Settings(database_url=f"sqlite:///{path}", viewer_enabled=False,
                        bootstrap_token=ADMIN, sqlite_max_pages=60)
    with TestClient(create_app(settings)) as c:
        c.headers.update(auth(ADMIN))
        _fill(c.app.state.lab.factory)  # type: ignore[attr-defined]
        r = c.post(f"{API}/rig/estop")
        assert r.status_code == 200, r.text
        assert r.json()["estopped"] is True
        assert any("full" in n for n in r.json()["notes"]), r.json()
        assert c.get(f"{API}/rig").json()["queue_held"]


def _fill(factory: sessionmaker[Session]) -> None:
    """Write padding, in ever smaller rows, until not even a small row fits."""
    i = 0
    for size in (1500, 300, 60, 10, 1):
        while i < 100_000:
            i += 1
            try:
                with factory.begin() as session:
                    session.add(KeyValue(key=f"pad-{i}", value="x" * size))
            except OperationalError as exc:
                assert "full" in str(exc)
                break


def test_a_viewer_cannot_estop_and_is_told_why(client: TestClient) -> None:
    token = client.post(f"{API}/tokens", json={"name": "v", "role": "viewer"}).json()["token"]
    r = client.post(f"{API}/rig/estop", headers=auth(token))
    assert r.status_code == 403 and "operator" in r.json()["message"]
    assert client.get(f"{API}/rig").json()["estopped"] is False


def test_estop_over_http_on_a_real_server(server: ServerProcess) -> None:
    with server.client() as c:
        r = c.post(f"{API}/rig/estop")
        assert r.status_code == 200
        assert "stopped" in " ".join(r.json()["notes"])
        assert httpx.get(f"{server.url}{API}/rig", headers=auth(ADMIN)).json()["estopped"]


def test_estop_does_not_wait_for_the_shared_threadpool(settings: Settings) -> None:
    """Found by an attacker: a viewer's slow reads filled the request threadpool and an e-stop
    waited 5–9 s behind them. With every thread of the shared pool taken, an e-stop still
    answers (and a plain read, which needs that pool, does not)."""
    import asyncio

    import anyio.to_thread

    from vsl_lab.lab import Lab

    # the longest e-stop wait the settings allow: on a busy machine writing the e-stop to the
    # database can take longer than the default 0.5 s (an honest 503, but not this test's
    # question); an e-stop queued behind the full pool still never answers (wait_for below)
    settings = settings.model_copy(update={"estop_timeout_s": 10.0})
    lab = Lab(settings)
    lab.start()
    app = create_app(settings, lab=lab)

    async def scenario() -> tuple[httpx.Response, bool]:
        limiter = anyio.to_thread.current_default_thread_limiter()
        borrowers = [object() for _ in range(int(limiter.total_tokens))]
        for b in borrowers:
            await limiter.acquire_on_behalf_of(b)
        try:
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport, base_url="http://lab",
                                         headers=auth(ADMIN)) as c:
                stop = await asyncio.wait_for(c.post(f"{API}/rig/estop"), timeout=30)
                try:
                    await asyncio.wait_for(c.get(f"{API}/rig"), timeout=1.0)
                    read_blocked = False
                except TimeoutError:
                    read_blocked = True
            return stop, read_blocked
        finally:
            for b in borrowers:
                limiter.release_on_behalf_of(b)

    try:
        stop, read_blocked = asyncio.run(scenario())
    finally:
        lab.stop()
    assert read_blocked  # the pool really was full
    assert stop.status_code == 200, stop.text
