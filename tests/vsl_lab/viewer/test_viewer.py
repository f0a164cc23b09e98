"""The viser view: the arm's geometry, live and replay, and who may see runs through it.

The access tests run a real server process and talk to the viewer port with a websocket
client that decodes viser's frames, as a browser or a hostile local process would.
"""

from __future__ import annotations

import math
import secrets
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from tests.vsl_lab.conftest import ADMIN, ServerProcess, auth, free_port
from tests.vsl_lab.viser_client import ViserClient, node_updates
from vsl.params import RigParams
from vsl_lab.lab import Lab
from vsl_lab.services import queue
from vsl_lab.services.auth import Principal
from vsl_lab.settings import Settings
from vsl_lab.specs import ImpactSpec, MotionSpec

LIVE_MOTION = {"kind": "motion", "controller": "PDESO", "realtime": True, "settle_s": 0.0}


def eventually(check: Callable[[], Any], timeout_s: float = 20.0, what: str = "") -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if value := check():
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what or check}")


# -- in process: the scene's geometry ------------------------------------------------------
@pytest.fixture
def lab(tmp_path):
    the_lab = Lab(Settings(database_url=f"sqlite:///{tmp_path / 'v.sqlite3'}",
                           viewer_port=free_port(), bootstrap_token="vsl_viewer_test_token_123"))
    the_lab.start()
    yield the_lab
    the_lab.stop()


def _wait(lab, item_id, state="completed", timeout_s=60):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with lab.factory() as s:
            item = queue.get(s, item_id)
            if item.state == state:
                return item
        time.sleep(0.05)
    raise AssertionError(f"item {item_id} not {state}")


def _signed_in(lab) -> tuple[ViserClient, Any]:
    """A websocket client with a ticket, and the viewer's record of its connection."""
    ws = ViserClient(lab.viewer.server.get_port())
    ws.sign_in(lab.viewer.tickets.issue(Principal(1, "admin", "admin")).secret)
    view = eventually(lambda: next((v for v in lab.viewer.clients() if v.scene is not None),
                                   None), what="an authorised client")
    return ws, view


def test_viewer_serves_on_localhost_with_arm_and_head_nodes(lab):
    server = lab.viewer.server
    assert server.get_host() == "127.0.0.1"
    assert httpx.get(f"http://127.0.0.1:{server.get_port()}/", timeout=10).status_code == 200
    nodes = {n["name"]: n for n in lab.viewer.scene.describe()}
    for name in ("/arm/hub", "/arm/seg1_a", "/arm/flex_a", "/arm/flex_b", "/arm/seg3_b",
                 "/arm/payload", "/head/skull", "/head/neck", "/head/contact", "/head/force"):
        assert name in nodes, name
    assert nodes["/arm/payload"]["visible"] and not nodes["/head/skull"]["visible"]
    assert nodes["/arm/payload"]["position"][0] == pytest.approx(RigParams().total_length_m,
                                                                 rel=0.1)


def test_a_client_cannot_publish_the_viewer_through_a_share_url(lab):
    ws = ViserClient(lab.viewer.server.get_port())
    ws.mark()
    ws.send({"type": "ShareUrlRequest"})  # what viser's share button sends
    eventually(lambda: lab.viewer.server.refused_share_requests == 1, what="the refusal")
    time.sleep(0.3)
    assert not [m for m in ws.received() if m.get("type") == "ShareUrlUpdated"
                and m.get("share_url")]
    ws.close()


def test_live_run_moves_a_signed_in_clients_arm_at_a_bounded_rate(lab):
    ws, view = _signed_in(lab)
    item = queue.submit(lab.factory, lab.bus, [MotionSpec(realtime=True, settle_s=0.0)],
                        "test", lab.rig.limits, lab.settings.hic_max)[0]
    lab.worker.notify()
    _wait(lab, item.id, "running")
    start_frames, t0 = lab.viewer.frames_sent, time.monotonic()
    deadline = t0 + 60.0  # at least 1 s, a frame and a visible turn, however loaded

    def turned() -> bool:
        hub = view.scene.hub.wxyz
        return abs(2 * math.atan2(hub[3], hub[0])) > 0.01

    while (lab.viewer.frames_sent == start_frames or time.monotonic() - t0 < 1.0
           or not turned()):
        assert time.monotonic() < deadline, "the client's arm did not move"
        time.sleep(0.02)
    frames, elapsed = lab.viewer.frames_sent - start_frames, time.monotonic() - t0
    assert 1 <= frames <= 60 * elapsed + 2  # decimated to at most 60 Hz
    hub = view.scene.hub.wxyz
    assert abs(2 * math.atan2(hub[3], hub[0])) > 0.01  # the client's hub turned
    shared = lab.viewer.scene.hub.wxyz
    assert 2 * math.atan2(shared[3], shared[0]) == 0.0  # the shared scene stays at rest
    assert lab.viewer.last_latency_s is not None and lab.viewer.last_latency_s < 0.5
    lab.worker.abort()
    _wait(lab, item.id, "aborted")
    ws.close()


def test_replay_of_an_impact_shows_the_head_and_follows_the_slider(lab):
    item = queue.submit(lab.factory, lab.bus, [ImpactSpec()], "test", lab.rig.limits,
                        lab.settings.hic_max)[0]
    lab.worker.notify()
    done = _wait(lab, item.id)
    ws, view = _signed_in(lab)
    assert view.load_run(done.run_id)
    scene = view.scene
    assert scene.head.visible and scene.neck.visible
    assert len(view.plots) == 3  # tip deflection, head acceleration, force (uPlot in viser)
    replay = view.replay
    t, data = replay.t, replay.data
    k = int(np.argmax(data["contact_force_n"]))
    view.set_state(None, float(t[k]), 1.0, False)
    assert replay.index == k
    assert scene.force.visible and scene.contact.visible
    # with a head the tip is drawn where the PRBM puts it (the bend exaggerated behind it)
    p = RigParams()
    q1, q2 = data["q1_rad"][k], data["q2_rad"][k]
    c = p.payload_radius_m + (1 - p.prb_gamma) * p.flexible_length_m
    d = p.prb_gamma * p.flexible_length_m
    true = np.array([c * math.cos(q1) + d * math.cos(q1 + q2),
                     c * math.sin(q1) + d * math.sin(q1 + q2)])
    # on the true tip's bearing, at the radius of the exaggerated bend |c + d e^{i N q2}|
    radius = abs(c + d * np.exp(1j * q2 * scene.exaggeration))
    bearing = math.atan2(true[1], true[0])
    np.testing.assert_allclose(scene.payload.position[:2],
                               [radius * math.cos(bearing), radius * math.sin(bearing)],
                               atol=1e-9)
    assert np.linalg.norm(np.array(scene.payload.position[:2]) - true) < 5e-4
    assert not view.load_run(99999)  # an unknown run is reported, not raised
    ws.close()


# -- a real server: who sees what through the viewer port ----------------------------------
def _serve(tmp: Path, ttl_s: float | None = None) -> ServerProcess:
    srv = ServerProcess(tmp / "lab.sqlite3", tmp / "server.log")
    srv.env["VSL_LAB_VIEWER_ENABLED"] = "true"
    srv.env["VSL_LAB_VIEWER_PORT"] = str(free_port())
    if ttl_s is not None:
        srv.env["VSL_LAB_VIEWER_TICKET_TTL_S"] = str(ttl_s)
    srv.start()
    return srv


@pytest.fixture(scope="module")
def srv(tmp_path_factory) -> Iterator[ServerProcess]:
    s = _serve(tmp_path_factory.mktemp("viewer"))
    yield s
    s.stop()


def _port(srv: ServerProcess) -> int:
    with srv.client() as c:
        return int(c.get("/api/v1/viewer").json()["url"].rsplit(":", 1)[1])


def _token(srv: ServerProcess, role: str = "viewer") -> tuple[str, int]:
    with srv.client() as c:
        r = c.post("/api/v1/tokens", json={"name": f"{role}-{secrets.token_hex(3)}",
                                           "role": role})
        assert r.status_code == 201, r.text
        return r.json()["token"], r.json()["id"]


def _ticket(srv: ServerProcess, token: str) -> str:
    r = httpx.post(f"{srv.url}/api/v1/viewer/ticket", headers=auth(token), timeout=10)
    assert r.status_code == 200, r.text
    return str(r.json()["ticket"])


@pytest.fixture(scope="module")
def runs(srv) -> dict[str, int]:
    """Run ids of a completed impact and a completed motion test."""
    out = {}
    with srv.client() as c:
        for kind, spec in (("impact", {"kind": "impact"}),
                           ("motion", {"kind": "motion", "controller": "PDESO"})):
            item = c.post("/api/v1/queue/items", json=spec).json()
            done = eventually(lambda i=item: (x := c.get(f"/api/v1/queue/items/{i['id']}")
                                              .json())["state"] == "completed" and x,
                              60, f"{kind} run")
            out[kind] = done["run_id"]
    return out


class LiveRun:
    def __init__(self, srv: ServerProcess) -> None:
        self.c = srv.client()
        self.item = self.c.post("/api/v1/queue/items", json=LIVE_MOTION).json()
        eventually(lambda: self.c.get(f"/api/v1/queue/items/{self.item['id']}")
                   .json()["state"] == "running", 60, "a running item")

    def stop(self) -> None:
        self.c.post("/api/v1/queue/abort")
        eventually(lambda: self.c.get(f"/api/v1/queue/items/{self.item['id']}")
                   .json()["state"] not in ("queued", "running"), 60, "the run to end")
        self.c.close()


def _has_run_data(messages: list[dict]) -> bool:
    return any(m.get("type") == "GuiUplotMessage" for m in messages)


def test_without_a_ticket_no_run_series_and_no_live_state_reach_a_client(srv, runs):
    hostile = ViserClient(_port(srv))
    baseline = hostile.mark()
    eventually(lambda: any(m["type"] == "GuiButtonMessage" for m in hostile.gui().values()),
               what="the GUI")
    # everything the GUI it was sent allows: every number set to a stored run, every text
    # to a forged ticket, every button pressed, and a made-up element
    gui = hostile.gui()
    for label, m in gui.items():
        if m["type"] == "GuiNumberMessage":
            hostile.set(label, runs["impact"])
        elif m["type"] == "GuiTextMessage":
            hostile.set(label, "vslt_" + secrets.token_urlsafe(24))
    for label, m in gui.items():
        if m["type"] == "GuiButtonMessage":
            hostile.click(label)
    hostile.send({"type": "GuiUpdateMessage", "uuid": secrets.token_hex(8),
                  "updates": {"value": runs["motion"]}})
    live = LiveRun(srv)
    time.sleep(1.5)
    during = hostile.received(baseline)
    live.stop()
    hostile.close()
    assert not _has_run_data(during)
    assert not node_updates(during, "/arm/flex_a") and not node_updates(during, "/arm/payload")
    text = hostile.texts()
    assert "(live)" not in text and f"run {runs['impact']}" not in text
    assert "run id" not in hostile.gui() and "Refused: unknown ticket" in text


def test_a_ticket_admits_one_client_to_runs_and_the_live_state_once(srv, runs):
    assert httpx.post(f"{srv.url}/api/v1/viewer/ticket", timeout=10).status_code == 401
    token, _ = _token(srv, "viewer")
    ticket = _ticket(srv, token)
    ws = ViserClient(_port(srv))
    ws.sign_in(ticket)
    ws.wait_gui("run id")
    ws.wait_text("Signed in as viewer-")
    ws.set("run id", runs["impact"])
    ws.click("Load run")
    eventually(lambda: any("HIC15" in str(m["props"].get("title")) for m in ws.received()
                           if m["type"] == "GuiUplotMessage"), what="the run's HIC15 plot")
    ws.set("follow live", True)
    mark = ws.mark()
    live = LiveRun(srv)
    eventually(lambda: len(node_updates(ws.received(mark), "/arm/flex_a")) >= 10,
               what="live updates")
    # the same ticket again, from another connection: refused, nothing shown
    replay = ViserClient(_port(srv))
    replay.sign_in(ticket)
    eventually(lambda: "already used" in replay.texts(), what="the refusal")
    time.sleep(0.5)
    seen = replay.after_replay()
    live.stop()
    ws.close()
    replay.close()
    assert "run id" not in replay.gui() and not _has_run_data(seen)
    assert not node_updates(seen, "/arm/flex_a")


def _refused(ws: ViserClient, secret: str, why: str) -> None:
    ws.sign_in(secret)
    eventually(lambda: "Refused" in (t := ws.texts()) and why in t, what=why)
    assert "run id" not in ws.gui(), why
    ws.close()


def test_expired_and_forged_tickets_are_refused(tmp_path):
    srv = _serve(tmp_path, ttl_s=1.0)
    try:
        token, _ = _token(srv, "viewer")
        port = _port(srv)
        cases = []
        expired = _ticket(srv, token)
        time.sleep(1.5)
        cases.append((expired, "expired"))
        cases.append(("vslt_" + secrets.token_urlsafe(24), "unknown ticket"))
        cases.append((expired[:-1] + ("A" if expired[-1] != "A" else "B"), "unknown ticket"))
        for secret, why in cases:
            _refused(ViserClient(port), secret, why)
    finally:
        srv.stop()


def _client_nodes(srv: ServerProcess) -> dict[int, dict]:
    with srv.client() as c:
        scene = c.get("/api/v1/viewer/scene").json()
    return {cl["client_id"]: {"run": cl["replay_run_id"],
                              **{n["name"]: n for n in cl["nodes"]}} for cl in scene["clients"]
            if cl["authorised"]}


def test_two_clients_controls_are_independent(srv, runs):
    token, _ = _token(srv, "viewer")
    a, b = ViserClient(_port(srv)), ViserClient(_port(srv))
    before = set(_client_nodes(srv))
    a.sign_in(_ticket(srv, token))
    a.wait_gui("run id")
    (ida,) = set(eventually(lambda: set(_client_nodes(srv)) - before or None))
    b.sign_in(_ticket(srv, token))
    b.wait_gui("run id")
    (idb,) = set(eventually(lambda: set(_client_nodes(srv)) - before - {ida} or None))
    a.set("run id", runs["impact"])
    a.click("Load run")
    b.set("run id", runs["motion"])
    b.click("Load run")
    # a's impact replay shows the head, b's motion replay does not (each browser its own);
    # under load the run id is recorded a moment before the head's visibility, so wait for both
    nodes = eventually(lambda: (n := _client_nodes(srv))[ida]["run"] == runs["impact"]
                       and n[idb]["run"] == runs["motion"]
                       and n[ida]["/head/skull"]["visible"]
                       and not n[idb]["/head/skull"]["visible"] and n,
                       what="both replays, the head only in a's")
    b_payload = nodes[idb]["/arm/payload"]["position"]
    a_payload = nodes[ida]["/arm/payload"]["position"]
    eventually(lambda: _has_run_data(b.received()) and "replay t" in b.texts(), what="b's replay")
    time.sleep(0.5)  # viser sends in windows: let b's own replay arrive before the mark
    mark_b = b.mark()
    slider = a.gui()["time [s]"]
    a.set("time [s]", float(slider["props"]["max"]) * 0.5)
    a.set("deflection × ", 200.0)
    moved = eventually(lambda: (n := _client_nodes(srv))[ida]["/arm/payload"]["position"]
                       != a_payload and n, what="a's arm to move")
    time.sleep(0.5)
    after = _client_nodes(srv)
    assert after[idb]["/arm/payload"]["position"] == b_payload
    assert moved[ida]["/arm/payload"]["position"] != b_payload
    late = b.received(mark_b)
    assert not node_updates(late, "/arm/payload") and not _has_run_data(late)
    assert not [m for m in late if m.get("type") == "GuiUpdateMessage"
                and m.get("updates", {}).get("value") == 200.0]
    a.close()
    b.close()


def test_a_revoked_token_signs_its_browser_out_and_its_tickets_are_refused(srv, runs):
    token, token_id = _token(srv, "viewer")
    ws = ViserClient(_port(srv))
    ws.sign_in(_ticket(srv, token))
    ws.wait_gui("run id")
    unused = _ticket(srv, token)
    with srv.client() as c:
        assert c.delete(f"/api/v1/tokens/{token_id}").status_code in (200, 204)
    _refused(ViserClient(_port(srv)), unused, "revoked")
    eventually(lambda: "revoked" in ws.texts(), what="the sign-out")
    assert "run id" not in ws.gui() and "ticket" in ws.gui()
    mark = ws.mark()
    ws.set("run id" if "run id" in ws.gui() else "ticket", str(runs["impact"]))
    time.sleep(0.5)
    assert not _has_run_data(ws.received(mark))
    ws.close()


def test_the_ticket_route_needs_the_viewer_to_be_enabled(client):
    r = client.post("/api/v1/viewer/ticket", headers=auth(ADMIN))
    assert r.status_code == 409 and "disabled" in r.json()["message"]


@pytest.mark.safety
def test_a_ticket_in_the_address_signs_that_connection_in_once(srv, runs):
    """The dashboard opens the 3D view with its ticket in the websocket's address: that
    connection is signed in as it opens, for the ticket's token; the same address again (a
    reload, a reconnect), a forged ticket or an expired one are refused and show nothing."""
    token, _ = _token(srv, "viewer")
    r = httpx.post(f"{srv.url}/api/v1/viewer/ticket", headers=auth(token), timeout=10)
    ticket = r.json()
    query = ticket["view_url"].split("?websocket=", 1)[1]
    ws_path = httpx.URL(httpx.QueryParams(f"w={query}")["w"]).raw_path.decode()
    assert ws_path == f"/?vsl_ticket={ticket['ticket']}"
    ws = ViserClient(_port(srv), ws_path)
    ws.wait_gui("run id")  # signed in without typing anything
    ws.wait_text("Signed in as viewer-")
    with httpx.Client(base_url=srv.url, headers=auth(token), timeout=10) as c:
        mine = eventually(lambda: c.get("/api/v1/viewer/replay").json()["clients"],
                          what="the browser among the token's")
        assert [m["ticket_tag"] for m in mine] == [ticket["tag"]]
        r = c.post("/api/v1/viewer/replay", json={"run_id": runs["impact"], "t_s": 0.0,
                                                   "client_id": mine[0]["client_id"]})
        assert r.status_code == 200, r.text
    for path, why in ((ws_path, "already used"),
                      ("/?vsl_ticket=vslt_" + secrets.token_urlsafe(24), "unknown ticket")):
        again = ViserClient(_port(srv), path)
        eventually(lambda a=again, w=why: "address was refused" in (t := a.texts()) and w in t,
                   what=why)
        seen = again.after_replay()
        again.close()
        assert "run id" not in again.gui() and not _has_run_data(seen)
    ws.close()
