"""The head, contact point and force arrow of the 3D view, checked against the impact model,
live (a real-time foam impact at 0.4 m/s) and in replay; the camera's framing; the replay of a
run that ended too fast to be watched live."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from tests.vsl_lab.conftest import free_port
from tests.vsl_lab.viser_client import ViserClient
from tests.waiting import wait_for
from vsl.impact import IMPACT_CHANNELS, ImpactExperiment, simulate_impact
from vsl.params import RigParams
from vsl.stepper import MotionStepper
from vsl_lab.lab import Lab
from vsl_lab.services import queue, runs
from vsl_lab.services.auth import Principal
from vsl_lab.settings import Settings
from vsl_lab.specs import ImpactSpec
from vsl_lab.viewer.head import (
    arm_lengths,
    arrow,
    arrow_length_m,
    contact,
    force_from_arrow_m,
    head_angle_rad,
)
from vsl_lab.viewer.scene import HEAD_RADIUS_M

P = RigParams()


def _columns(result) -> dict[str, np.ndarray]:
    return {c: result.data[:, i].astype(float) for i, c in enumerate(IMPACT_CHANNELS)}


@pytest.mark.parametrize("covering", ["foam", "rigid"])
def test_the_head_stands_where_the_model_put_it_and_the_contact_is_on_its_surface(covering):
    exp = ImpactExperiment(covering=covering, impact_speed_m_s=0.4)
    d = _columns(simulate_impact(exp, P))
    # oracle: θ_h is the planned hub angle half-way through the approach's cruise
    stepper = MotionStepper(exp.motion_experiment(P), P)
    theta = float(stepper.trajectory.sample(np.array(0.5 * stepper.trajectory.duration_s))[0])
    rng = np.random.default_rng(1)
    for i in rng.integers(0, len(d["q1_rad"]), 50):  # any sample gives θ_h
        got = head_angle_rad(P, d["q1_rad"][i], d["q2_rad"][i], d["head_position_m"][i],
                             d["penetration_m"][i])
        assert got == pytest.approx(theta, abs=2e-5)  # float32 records
    touching = np.flatnonzero(d["contact_force_n"] > 0)
    first = int(touching[0])
    for i in [first, *touching[:: max(1, len(touching) // 20)]]:
        g = contact(P, theta, d["q1_rad"][i], d["q2_rad"][i], d["head_position_m"][i],
                    HEAD_RADIUS_M)
        assert np.linalg.norm(g.surface - g.centre) == pytest.approx(HEAD_RADIUS_M)
        # the tip is inside the head by the recorded penetration, along the path's tangent
        np.testing.assert_allclose(g.tip - g.surface, d["penetration_m"][i] * g.tangent,
                                   atol=2e-6)
        c, dd = arm_lengths(P)
        assert np.linalg.norm(g.tip) == pytest.approx(
            abs(c + dd * np.exp(1j * d["q2_rad"][i])), abs=1e-12)
    g0 = contact(P, theta, d["q1_rad"][first], d["q2_rad"][first],
                 d["head_position_m"][first], HEAD_RADIUS_M)
    assert np.linalg.norm(g0.tip - g0.surface) < 1e-4  # at first contact, the tip itself


def test_the_force_arrow_follows_its_scale_and_stays_outside_the_skull():
    g = contact(P, 1.0, 1.0, 0.0, 0.0, HEAD_RADIUS_M)
    lengths = {}
    for force in (0.5, 1.0, 5.0, 10.0, 100.0, 300.0):
        tail, head = arrow(g, force)
        length = float(np.linalg.norm(head - tail))
        lengths[force] = length
        assert force_from_arrow_m(length) == pytest.approx(force)
        # stated scale: 5 cm at 1 N, +5 cm per decade (linear below 1 N)
        assert length == pytest.approx(0.05 * force if force < 1 else
                                       0.05 + 0.05 * math.log10(force))
        for s in np.linspace(0, 1, 21):  # every point of the shaft, outside the skull
            assert np.linalg.norm(tail + s * (head - tail) - g.centre) >= HEAD_RADIUS_M - 1e-12
        np.testing.assert_allclose(head, g.surface)  # it points at the contact point
    # 5 N and 100 N both longer than the payload's ball (2 cm), 100 N not 20× 5 N
    assert 0.02 < lengths[5.0] < lengths[100.0] < 3 * lengths[5.0]
    assert arrow_length_m(0.0) == 0.0


# -- the viewer in process ---------------------------------------------------------------------
@pytest.fixture
def lab(tmp_path):
    the_lab = Lab(Settings(database_url=f"sqlite:///{tmp_path / 'v.sqlite3'}",
                           viewer_port=free_port(), bootstrap_token="vsl_viewer_test_token_123"))
    the_lab.start()
    yield the_lab
    the_lab.stop()


def _signed_in(lab) -> tuple[ViserClient, object]:
    ws = ViserClient(lab.viewer.server.get_port())
    before = {id(v) for v in lab.viewer.clients() if v.scene is not None}
    ws.sign_in(lab.viewer.tickets.issue(Principal(1, "admin", "admin")).secret)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        for v in lab.viewer.clients():
            if v.scene is not None and id(v) not in before:
                return ws, v
        time.sleep(0.05)
    raise AssertionError("no authorised client")


def _submit(lab, spec):
    item = queue.submit(lab.factory, lab.bus, [spec], "test", lab.rig.limits,
                        lab.settings.hic_max)[0]
    lab.worker.notify()
    return item


def _wait(lab, item_id, timeout_s=90):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with lab.factory() as s:
            item = queue.get(s, item_id)
            if item.state not in ("queued", "running"):
                return item
        time.sleep(0.01)
    raise AssertionError(f"item {item_id} did not end")


def _check_contact_nodes(nodes: dict[str, dict]) -> None:
    """The contact point on the skull's surface, the arrow ending there, scaled to F (within
    10 µm: viser keeps a node's position when a new one is within its float tolerance)."""
    skull = np.array(nodes["/head/skull"]["position"])
    point = np.array(nodes["/head/contact"]["position"])
    assert np.linalg.norm(point - skull) == pytest.approx(HEAD_RADIUS_M, abs=1e-5)
    tail, head = (np.array(p) for p in nodes["/head/force"]["points"])
    np.testing.assert_allclose(head, point, atol=1e-5)
    assert np.linalg.norm(head - tail) == pytest.approx(
        arrow_length_m(nodes["/head/force"]["force_n"]))
    assert np.linalg.norm(tail - skull) > HEAD_RADIUS_M
    # the neck stands under the skull
    neck = np.array(nodes["/head/neck"]["position"])
    assert nodes["/head/neck"]["visible"]
    np.testing.assert_allclose(neck[:2], skull[:2]) and neck[2] < skull[2] - HEAD_RADIUS_M


@pytest.mark.parametrize("covering", ["foam", "rigid"])
def test_a_live_real_time_impact_draws_the_head_the_contact_and_the_force(lab, covering):
    ws, view = _signed_in(lab)
    item = _submit(lab, ImpactSpec(covering=covering, impact_speed_m_s=0.4, realtime=True))
    seen: list[dict] = []  # what the browser's scene held, sampled while the run is live
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        with view.lock:
            label = str(view.scene.label.text)
            if "(live)" in label:
                seen.append({"label": label, **{n["name"]: n for n in view.scene.describe()}})
        with lab.factory() as s:
            if queue.get(s, item.id).state not in ("queued", "running"):
                break
        time.sleep(0.002)
    assert _wait(lab, item.id).state == "completed"
    assert seen, "no live frame was drawn"
    assert all(f["/head/skull"]["visible"] and f["/head/neck"]["visible"] for f in seen)
    before = [f for f in seen if not f["/head/contact"]["visible"]]
    during = [f for f in seen if f["/head/contact"]["visible"]]
    assert before and during, (len(before), len(during))
    for f in during:
        assert f["/head/force"]["visible"] and f["/head/force"]["force_n"] > 0
        _check_contact_nodes(f)
    # a frame during the contact shows its strongest moment: the run's peak force is drawn
    with lab.factory() as s:
        run = runs.get_run(s, _wait(lab, item.id).run_id)
        peak = float(run.peak_force_n)
    assert view.live_stats["frames_with_contact"] >= 1
    assert view.live_stats["peak_force_n"] == pytest.approx(peak, rel=1e-6)
    # what the browser itself was sent: the head shown, the contact shown, live labels (viser
    # sends from its own thread: on a loaded machine the last messages arrive after the run)
    def shown() -> set[str]:
        return {m["name"] for m in ws.received()
                if m.get("type") == "SetSceneNodeVisibilityMessage" and m.get("visible")}

    wanted = {"/head/skull", "/head/neck", "/head/contact", "/head/force"}
    wait_for(lambda: wanted <= shown(), 30, f"the browser to be sent {sorted(wanted)} shown")
    # watched live: then loaded for replay, paused at the first contact
    deadline = time.monotonic() + 20
    while view.replay_run_id is None:
        assert time.monotonic() < deadline, "the watched run was not loaded for replay"
        time.sleep(0.05)
    with view.lock:
        assert not view.replay.playing and view.replay.t_s == 0.0
        assert "paused at the first contact" in str(view.status.content)
    ws.close()


def test_replay_shows_the_contact_at_peak_force_and_the_camera_frames_arm_and_head(lab):
    done = _wait(lab, _submit(lab, ImpactSpec(covering="rigid", impact_speed_m_s=0.4)).id)
    ws, view = _signed_in(lab)
    assert view.load_run(done.run_id)
    r = view.replay
    k = int(np.argmax(r.data["contact_force_n"]))
    view.set_state(None, float(r.t[k]), 0.01, False)
    nodes = {n["name"]: n for n in view.scene.describe()}
    assert nodes["/head/force"]["force_n"] == pytest.approx(float(r.data["contact_force_n"][k]))
    _check_contact_nodes(nodes)
    # the contact disc lies on the skull: its axis along the surface's normal there
    w, *xyz = view.scene.contact.wxyz
    q, z = np.array(xyz), np.array([0.0, 0.0, 1.0])
    axis = z + 2 * w * np.cross(q, z) + 2 * np.cross(q, np.cross(q, z))
    normal = (np.array(nodes["/head/skull"]["position"])
              - np.array(nodes["/head/contact"]["position"])) / HEAD_RADIUS_M
    np.testing.assert_allclose(axis, normal, atol=1e-9)
    # the exaggeration, lowered from 20 so that the link's ringing is drawn within 20°
    factor = view.scene.exaggeration
    assert factor * float(np.max(np.abs(r.data["q2_rad"]))) <= 0.35 < 20 * float(
        np.max(np.abs(r.data["q2_rad"])))
    assert nodes["/arm/exaggeration"]["text"] == f"deflection ×{factor:g}"
    # the camera looks at the middle of hub and head, and sees both (60° field of view)
    cam = view.describe()["camera"]
    eye, target = np.array(cam["position"]), np.array(cam["look_at"])
    axis = (target - eye) / np.linalg.norm(target - eye)
    angles = {}
    for name in ("/arm/hub", "/arm/payload", "/head/skull"):
        to = np.array(nodes[name]["position"]) - eye
        angles[name] = math.degrees(math.acos(float(to @ axis) / np.linalg.norm(to)))
    assert max(angles.values()) < 30, angles  # all in view
    assert max(angles.values()) > 12, angles  # and not a small part of it
    skull = np.array(nodes["/head/skull"]["position"])
    assert np.linalg.norm(target[:2] - 0.5 * skull[:2]) < 0.05
    view.step(-1)
    assert view.replay.index == k - 1
    ws.close()


def test_a_run_that_ends_before_it_could_be_watched_is_replayed_at_once(lab):
    ws, view = _signed_in(lab)
    ws2, other = _signed_in(lab)
    other.follow.value = False  # this one is looking at something else: left alone
    done = _wait(lab, _submit(lab, ImpactSpec(covering="foam")).id)
    deadline = time.monotonic() + 20
    while view.replay_run_id != done.run_id:
        assert time.monotonic() < deadline, "the ended run was not replayed"
        time.sleep(0.05)
    with view.lock:  # the replay is opened under the view's lock
        assert "ended before it could be watched live" in str(view.status.content)
        assert view.replay.speed == 0.05 and view.replay.playing and view.follow.value
    assert other.replay_run_id is None
    ws.close()
    ws2.close()


def test_a_cursor_posting_its_time_does_not_reload_the_run_each_time(lab):
    done = _wait(lab, _submit(lab, ImpactSpec(covering="foam")).id)
    time.sleep(0.6)  # the viewer has seen it end, with nobody signed in: nothing replayed
    ws, _ = _signed_in(lab)
    loads = []
    real = lab.viewer.loader
    lab.viewer.loader = lambda run_id: (loads.append(run_id), real(run_id))[1]
    caller = Principal(1, "admin", "admin")
    for i in range(20):  # the dashboard's cursor, moving
        states = lab.viewer.set_replay(done.run_id, -0.01 + i * 0.001, 1.0, False, None, caller)
        assert states[0]["sample_index"] == round((-0.01 + i * 0.001) * 20_000)
    assert loads == [done.run_id]  # read once
    ws.close()
