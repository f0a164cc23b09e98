"""The replay API (``/api/v1/viewer/replay``) against a real server and a signed-in browser
(a websocket client that speaks viser's protocol), and the replay's clock on its own."""

from __future__ import annotations

import math
import secrets
import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from tests.vsl_lab.conftest import ADMIN, ServerProcess, auth, free_port
from tests.vsl_lab.viser_client import ViserClient
from vsl_lab.viewer.replay import Replay

RATE = 20_000.0  # an impact's sample rate [Hz]


def eventually(check, timeout_s: float = 20.0, what: str = ""):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if value := check():
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what or check}")


# -- the clock on its own --------------------------------------------------------------------
def _replay(n: int = 500, first: int = -200, rate: float = RATE) -> Replay:
    t = (first + np.arange(n)) / rate
    return Replay({"id": 7, "kind": "impact"}, t, {"x": np.arange(n, dtype=float)}, rate)


def test_the_shown_time_is_always_a_sample_index_over_the_rate():
    rng = np.random.default_rng(13)
    r = _replay()
    for t_s in rng.uniform(-0.02, 0.03, 300):
        r.seek(float(t_s))
        assert r.t_s == r.sample_index / RATE
        assert r.row()["x"] == r.index  # the row drawn is the sample shown
        nearest = min(max(round(t_s * RATE), -200), 299)
        assert r.sample_index == nearest
        before = r.sample_index
        r.step(+1)
        assert r.sample_index == min(before + 1, 299) and not r.playing
        r.step(-1)
        assert r.sample_index == max(min(before + 1, 299) - 1, -200)


def test_playing_advances_speed_times_wall_time_whatever_the_frame_length():
    rng = np.random.default_rng(5)
    for speed in (0.01, 0.1, 1.0, 2.0):
        r = _replay(n=500_000, first=0)
        r.set_speed(speed)
        r.play(True)
        frames = rng.uniform(0.001, 0.05, 400)
        for dt in frames:
            r.advance(float(dt))
        # the carried fraction loses nothing: whole samples of speed × total time × rate
        assert r.index == math.floor(speed * frames.sum() * RATE + 1e-6)
    r = _replay(n=50)
    r.play(True)
    r.advance(1.0)
    assert r.index == 49 and not r.playing  # stops at the end
    with pytest.raises(ValueError, match="speed"):
        r.set_speed(3.0)


# -- the API against a real server -----------------------------------------------------------
@pytest.fixture(scope="module")
def srv(tmp_path_factory) -> Iterator[ServerProcess]:
    tmp = tmp_path_factory.mktemp("replay")
    s = ServerProcess(tmp / "lab.sqlite3", tmp / "server.log")
    s.env["VSL_LAB_VIEWER_ENABLED"] = "true"
    s.env["VSL_LAB_VIEWER_PORT"] = str(free_port())
    s.start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def impact(srv) -> dict:
    with srv.client() as c:
        item = c.post("/api/v1/queue/items", json={"kind": "impact", "covering": "foam",
                                                   "impact_speed_m_s": 0.4}).json()
        done = eventually(lambda: (x := c.get(f"/api/v1/queue/items/{item['id']}").json())
                          ["state"] == "completed" and x, 90, "the impact")
        return c.get(f"/api/v1/runs/{done['run_id']}").json()


def _viewer_token(srv) -> str:
    with srv.client() as c:
        r = c.post("/api/v1/tokens", json={"name": f"v-{secrets.token_hex(3)}", "role": "viewer"})
        assert r.status_code == 201, r.text
        return str(r.json()["token"])


def _browser(srv, token: str) -> tuple[ViserClient, int]:
    """A signed-in browser and its client id (as GET /viewer/replay reports it)."""
    h = auth(token)
    before = {c["client_id"] for c in httpx.get(f"{srv.url}/api/v1/viewer/replay", headers=h,
                                                 timeout=10).json()["clients"]}
    port = int(httpx.get(f"{srv.url}/api/v1/viewer", headers=h, timeout=10)
               .json()["url"].rsplit(":", 1)[1])
    ws = ViserClient(port)
    ws.sign_in(httpx.post(f"{srv.url}/api/v1/viewer/ticket", headers=h, timeout=10)
               .json()["ticket"])
    ws.wait_gui("run id")
    new = eventually(lambda: {c["client_id"] for c in httpx.get(
        f"{srv.url}/api/v1/viewer/replay", headers=h, timeout=10).json()["clients"]} - before,
        what="the browser in GET /viewer/replay")
    (client_id,) = new
    return ws, client_id


def _state(srv, token: str, client_id: int) -> dict:
    r = httpx.get(f"{srv.url}/api/v1/viewer/replay", headers=auth(token), timeout=10)
    assert r.status_code == 200, r.text
    return next(c for c in r.json()["clients"] if c["client_id"] == client_id)


def test_post_shows_a_run_at_a_sample_and_the_3d_views_own_controls_move_what_get_reports(
        srv, impact):
    token = _viewer_token(srv)  # the viewer role suffices
    ws, cid = _browser(srv, token)
    try:
        assert _state(srv, token, cid)["run_id"] is None
        rate = impact["sample_rate_hz"]
        r = httpx.post(f"{srv.url}/api/v1/viewer/replay", headers=auth(token), timeout=30,
                       json={"run_id": impact["id"], "t_s": 0.001234, "speed": 0.01,
                             "playing": False, "client_id": cid})
        assert r.status_code == 200, r.text
        (state,) = r.json()["clients"]
        assert state["run_id"] == impact["id"] and state["speed"] == 0.01
        assert not state["playing"] and state["sample_index"] == round(0.001234 * rate)
        assert state["t_s"] == state["sample_index"] / rate
        assert state["duration_s"] == pytest.approx(impact["n_samples"] / rate)
        assert _state(srv, token, cid) == state
        # the 3D view's own time slider: GET follows it, to the sample
        ws.set("time [s]", 0.0052)
        moved = eventually(lambda: (s := _state(srv, token, cid))["sample_index"]
                           == round(0.0052 * rate) and s, what="the slider's time in GET")
        assert moved["t_s"] == moved["sample_index"] / rate
        ws.set("step", "+1 sample")
        eventually(lambda: _state(srv, token, cid)["sample_index"] == moved["sample_index"] + 1,
                   what="one sample on")
        ws.set("step", "−1 sample")
        ws.set("step", "−1 sample")
        eventually(lambda: _state(srv, token, cid)["sample_index"] == moved["sample_index"] - 1,
                   what="two samples back")
        ws.set("speed", "1/10")
        eventually(lambda: _state(srv, token, cid)["speed"] == 0.1, what="the speed preset")
        assert "t = " in ws.wait_text(" s · sample ")  # seconds, not dates
        # playing at 1/100: never faster than speed × wall time (a load may only slow it)
        start = _state(srv, token, cid)
        t0 = time.monotonic()
        httpx.post(f"{srv.url}/api/v1/viewer/replay", headers=auth(token), timeout=30,
                   json={"run_id": impact["id"], "t_s": start["t_s"], "speed": 0.01,
                         "playing": True, "client_id": cid}).raise_for_status()
        later = eventually(lambda: (s := _state(srv, token, cid))["sample_index"]
                           > start["sample_index"] and s, what="the replay to advance")
        elapsed = time.monotonic() - t0
        assert later["playing"]
        assert later["sample_index"] - start["sample_index"] <= 0.01 * elapsed * rate + 1
    finally:
        ws.close()


def test_a_command_for_every_browser_reaches_those_signed_in_and_those_signing_in_after(
        srv, impact):
    token = _viewer_token(srv)
    ws1, c1 = _browser(srv, token)
    try:
        r = httpx.post(f"{srv.url}/api/v1/viewer/replay", headers=auth(token), timeout=30,
                       json={"run_id": impact["id"], "t_s": 0.0, "speed": 0.5,
                             "playing": False, "client_id": None})
        assert r.status_code == 200, r.text
        assert c1 in {c["client_id"] for c in r.json()["clients"]}
        ws2, c2 = _browser(srv, token)  # "open in 3D" before the 3D page signed in
        try:
            late = eventually(lambda: (s := _state(srv, token, c2))["run_id"] == impact["id"]
                              and s, what="the late browser to open the run")
            assert late["sample_index"] == 0 and late["speed"] == 0.5
        finally:
            ws2.close()
    finally:
        ws1.close()


def test_a_token_neither_sees_nor_moves_the_browsers_of_another(srv, impact):
    mine, other = _viewer_token(srv), _viewer_token(srv)
    ws, cid = _browser(srv, mine)
    try:
        url = f"{srv.url}/api/v1/viewer/replay"
        listed = httpx.get(url, headers=auth(other), timeout=10).json()["clients"]
        assert cid not in {c["client_id"] for c in listed}
        r = httpx.post(url, headers=auth(other), timeout=30,
                       json={"run_id": impact["id"], "t_s": 0.0, "speed": 1.0,
                             "playing": True, "client_id": cid})
        assert r.status_code == 404 and "your token" in r.json()["message"], r.text
        r = httpx.post(url, headers=auth(other), timeout=30,
                       json={"run_id": impact["id"], "t_s": 0.0, "speed": 1.0,
                             "playing": True, "client_id": None})
        assert r.status_code == 200 and r.json()["clients"] == []
        time.sleep(0.5)
        assert _state(srv, mine, cid)["run_id"] is None  # untouched
        admin = httpx.get(url, headers=auth(ADMIN), timeout=10).json()["clients"]
        assert cid in {c["client_id"] for c in admin}  # an admin sees every browser
    finally:
        ws.close()


def test_bad_replay_commands_get_clear_errors(srv, impact):
    token = _viewer_token(srv)
    url = f"{srv.url}/api/v1/viewer/replay"
    good = {"run_id": impact["id"], "t_s": 0.0, "speed": 1.0, "playing": False,
            "client_id": None}
    assert httpx.post(url, json=good, timeout=10).status_code == 401
    assert httpx.get(url, timeout=10).status_code == 401
    r = httpx.post(url, headers=auth(token), json={**good, "run_id": 999_999}, timeout=10)
    assert r.status_code == 404 and "999999" in r.json()["message"]
    r = httpx.post(url, headers=auth(token), json={**good, "client_id": 987_654}, timeout=10)
    assert r.status_code == 404 and "client_id 987654" in r.json()["message"]
    for bad in ({"speed": 0.0001}, {"speed": 2.5}, {"t_s": "soon"}, {"run_id": 0},
                {"playing": "maybe"}, {"colour": "red"}, {"step": 1.5}, {"step": 20_000}):
        r = httpx.post(url, headers=auth(token), json={**good, **bad}, timeout=10)
        assert r.status_code == 422, (bad, r.text)
        assert r.json()["message"], bad
    r = httpx.post(url, headers=auth(token), content=b'{"run_id": 1, "t_s": NaN}',
                   timeout=10)
    assert r.status_code == 422, r.text


def test_the_replay_routes_need_the_viewer_to_be_enabled(client):
    for method in ("get", "post"):
        r = getattr(client, method)("/api/v1/viewer/replay", headers=auth(ADMIN),
                                    **({"json": {"run_id": 1, "t_s": 0.0, "speed": 1.0,
                                                 "playing": False, "client_id": None}}
                                       if method == "post" else {}))
        assert r.status_code == 409 and "disabled" in r.json()["message"], r.text
