"""The 3D view in real Chromium (the viser page itself): the head, contact point and force
arrow live and in replay, the framing, the replay clock and its API, the replay of an ended run.
Screenshots go to test-artifacts/3d-*.png."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tests.browser.conftest import screenshot
from tests.browser.viser_page import paste_ticket
from vsl_lab.viewer.head import arrow_length_m
from vsl_lab.viewer.scene import HEAD_RADIUS_M


def _eventually(check, timeout_s: float = 30.0, what: str = ""):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if value := check():
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what or check}")


def _run(c, spec: dict) -> dict:
    item = c.post("/api/v1/queue/items", json=spec).json()
    done = _eventually(lambda: (x := c.get(f"/api/v1/queue/items/{item['id']}").json())
                       ["state"] == "completed" and x, 120, "the run")
    return c.get(f"/api/v1/runs/{done['run_id']}").json()


def _open_view(browser, srv) -> tuple[object, int]:
    """The 3D view's own page in a fresh browser, signed in; its viser client id."""
    with srv.client() as c:
        before = {x["client_id"] for x in c.get("/api/v1/viewer/replay").json()["clients"]}
        url = c.get("/api/v1/viewer").json()["url"]
        ticket = c.post("/api/v1/viewer/ticket").json()["ticket"]
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    page = context.new_page()
    page.goto(url)
    page.locator("canvas").first.wait_for(timeout=30_000)
    paste_ticket(page, ticket)

    def new_client():
        with srv.client() as c:
            now = {x["client_id"] for x in c.get("/api/v1/viewer/replay").json()["clients"]}
        return now - before

    (cid,) = _eventually(new_client, what="the browser among the signed-in views")
    return page, cid


def _item_run(c, item_id: int) -> int:
    return int(c.get(f"/api/v1/queue/items/{item_id}").json()["run_id"])


def _nodes(srv, cid: int) -> dict:
    with srv.client() as c:
        scene = c.get("/api/v1/viewer/scene").json()
    mine = next(x for x in scene["clients"] if x["client_id"] == cid)
    return {"camera": mine["camera"], **{n["name"]: n for n in mine["nodes"]}}


def _replay_state(srv, cid: int) -> dict:
    with srv.client() as c:
        return next(x for x in c.get("/api/v1/viewer/replay").json()["clients"]
                    if x["client_id"] == cid)


def test_replay_at_the_contact_with_the_force_arrow_and_sample_steps(browser, live_server):
    with live_server.client() as c:
        run = _run(c, {"kind": "impact", "covering": "rigid", "impact_speed_m_s": 0.4})
        series = c.get(f"/api/v1/runs/{run['id']}/series",
                       params={"channels": "contact_force_n"}).json()
    t, force = np.array(series["t_s"]), np.array(series["channels"]["contact_force_n"])
    k = int(np.argmax(force))
    page, cid = _open_view(browser, live_server)
    try:
        r = live_server.client().post(
            "/api/v1/viewer/replay", json={"run_id": run["id"], "t_s": float(t[k]),
                                           "speed": 0.01, "playing": False, "client_id": cid})
        assert r.status_code == 200, r.text
        nodes = _eventually(lambda: (n := _nodes(live_server, cid))["/head/contact"]["visible"]
                            and n, what="the contact in the browser's scene")
        skull = np.array(nodes["/head/skull"]["position"])
        point = np.array(nodes["/head/contact"]["position"])
        assert np.linalg.norm(point - skull) == pytest.approx(HEAD_RADIUS_M, abs=1e-9)
        tail, head = (np.array(p) for p in nodes["/head/force"]["points"])
        assert nodes["/head/force"]["force_n"] == pytest.approx(float(force[k]), rel=1e-6)
        assert np.linalg.norm(head - tail) == pytest.approx(arrow_length_m(float(force[k])))
        # the scene's labels (drawn into the canvas: see the screenshot) and the GUI's text
        assert nodes["/arm/exaggeration"]["text"].startswith("deflection ×")
        assert nodes["/head/force_label"]["text"] == f"F = {force[k]:.3g} N"
        page.get_by_text(f"t = {t[k]:.6f} s · sample").first.wait_for(timeout=30_000)
        page.get_by_text("+5 cm per tenfold force").first.wait_for(timeout=30_000)
        time.sleep(1.0)  # let the frame render
        screenshot(page, "3d-replay-contact")
        before = _replay_state(live_server, cid)["sample_index"]
        page.get_by_role("button", name="+1 sample").click()
        after = _eventually(lambda: (s := _replay_state(live_server, cid))["sample_index"]
                            == before + 1 and s, what="one sample on")
        assert after["t_s"] == after["sample_index"] / run["sample_rate_hz"]
        page.get_by_text(f"t = {after['t_s']:.6f} s · sample").first.wait_for(timeout=30_000)
        page.get_by_role("button", name="1/100", exact=True).click()
        page.get_by_role("button", name="Play / pause").click()
        playing = _eventually(lambda: (s := _replay_state(live_server, cid))["playing"] and s,
                              what="playing")
        assert playing["speed"] == 0.01
    finally:
        page.context.close()


def test_a_live_real_time_foam_impact_shows_the_head_and_the_contact(browser, live_server):
    page, cid = _open_view(browser, live_server)
    try:
        with live_server.client() as c:
            item = c.post("/api/v1/queue/items", json={
                "kind": "impact", "covering": "foam", "impact_speed_m_s": 0.4,
                "realtime": True}).json()
            frames = []
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                n = _nodes(live_server, cid)
                if "(live)" in n["/label"]["text"]:
                    frames.append(n)
                    if n["/head/contact"]["visible"] and not any(
                            f["/head/contact"]["visible"] for f in frames[:-1]):
                        screenshot(page, "3d-live-contact")  # as soon as the contact shows
                if c.get(f"/api/v1/queue/items/{item['id']}").json()["state"] not in (
                        "queued", "running"):
                    break
        assert frames, "no live frame reached the browser's scene"
        assert all(f["/head/skull"]["visible"] and f["/head/neck"]["visible"] for f in frames)
        screenshot(page, "3d-live-after-contact")
        # every live frame drawn in this browser's scene: the head in all, the contact in some
        with live_server.client() as c:
            run = c.get(f"/api/v1/runs/{_item_run(c, item['id'])}").json()
            scene = c.get("/api/v1/viewer/scene").json()
        live = next(x for x in scene["clients"] if x["client_id"] == cid)["live"]
        assert live["run_id"] == run["id"] and live["frames"] >= 3
        assert live["frames_with_head"] == live["frames"]
        assert live["frames_with_contact"] >= 1, live
        assert 0 < live["peak_force_n"] <= run["peak_force_n"] + 1e-6
        cam = frames[-1]["camera"]  # aimed at the arm and the head
        skull = np.array(frames[-1]["/head/skull"]["position"])
        assert np.linalg.norm(np.array(cam["look_at"][:2]) - 0.5 * skull[:2]) < 0.05
    finally:
        page.context.close()


def test_a_fast_run_is_replayed_in_the_3d_view_as_soon_as_it_ends(browser, live_server):
    page, cid = _open_view(browser, live_server)
    try:
        with live_server.client() as c:
            run = _run(c, {"kind": "impact", "covering": "foam"})
        state = _eventually(lambda: (s := _replay_state(live_server, cid))["run_id"]
                            == run["id"] and s, what="the ended run's replay")
        assert state["speed"] == 0.05
        page.get_by_text("ended before it could be watched live").first.wait_for(
            timeout=30_000)
        time.sleep(0.5)
        screenshot(page, "3d-ended-run-replayed")
    finally:
        page.context.close()
