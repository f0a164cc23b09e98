"""The viser view without a browser: the server's scene during a live run and a replay."""

import math
import time

import httpx
import numpy as np
import pytest

from tests.vsl_lab.conftest import free_port
from vsl.params import RigParams
from vsl_lab.lab import Lab
from vsl_lab.services import queue
from vsl_lab.settings import Settings
from vsl_lab.specs import ImpactSpec, MotionSpec


@pytest.fixture
def lab(tmp_path):
    the_lab = Lab(Settings(database_url=f"sqlite:///{tmp_path / 'v.sqlite3'}",
                           viewer_port=free_port(), bootstrap_token="vsl_viewer_test_token_123"))
    the_lab.start()
    yield the_lab
    the_lab.stop()


def _nodes(viewer):
    return set(viewer.server.scene._handle_from_node_name)


def _wait(lab, item_id, state="completed", timeout_s=60):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with lab.factory() as s:
            item = queue.get(s, item_id)
            if item.state == state:
                return item
        time.sleep(0.05)
    raise AssertionError(f"item {item_id} not {state}")


def test_viewer_serves_on_localhost_with_arm_and_head_nodes(lab):
    server = lab.viewer.server
    assert server.get_host() == "127.0.0.1"
    assert httpx.get(f"http://127.0.0.1:{server.get_port()}/", timeout=10).status_code == 200
    nodes = _nodes(lab.viewer)
    for name in ("/arm/hub", "/arm/seg1_a", "/arm/flex_a", "/arm/flex_b", "/arm/seg3_b",
                 "/arm/payload", "/head/skull", "/head/neck", "/head/contact", "/head/force"):
        assert name in nodes, name


def test_live_run_moves_the_arm_at_a_bounded_rate(lab):
    item = queue.submit(lab.factory, lab.bus, [MotionSpec(realtime=True, settle_s=0.0)],
                        "test", lab.rig.limits, lab.settings.hic_max)[0]
    lab.worker.notify()
    _wait(lab, item.id, "running")
    start_frames = lab.viewer.frames_sent
    time.sleep(1.0)
    frames = lab.viewer.frames_sent - start_frames
    assert 1 <= frames <= 62  # decimated to at most 60 Hz
    hub = lab.viewer.scene.hub.wxyz
    assert abs(2 * math.atan2(hub[3], hub[0])) > 0.01  # the hub turned
    assert lab.viewer.last_latency_s is not None and lab.viewer.last_latency_s < 0.5
    lab.worker.abort()
    _wait(lab, item.id, "aborted")


def test_replay_of_an_impact_shows_the_head_and_follows_the_slider(lab):
    item = queue.submit(lab.factory, lab.bus, [ImpactSpec()], "test", lab.rig.limits,
                        lab.settings.hic_max)[0]
    lab.worker.notify()
    done = _wait(lab, item.id)
    viewer = lab.viewer
    assert viewer.load_run(done.run_id)
    assert viewer.scene.head.visible and viewer.scene.neck.visible
    assert len(viewer.plots) == 2  # tip deflection and head acceleration (uPlot in viser)
    _, t, data = viewer._replay
    k = int(np.argmax(data["contact_force_n"]))
    viewer.slider.value = float(t[k])
    viewer._show_replay(float(t[k]))
    assert viewer.scene.force.visible and viewer.scene.contact.visible
    # the payload sits where the PRBM puts the tip (exaggerated deflection)
    p = RigParams()
    q1, q2 = data["q1_rad"][k], data["q2_rad"][k] * viewer.scene.exaggeration
    c = p.payload_radius_m + (1 - p.prb_gamma) * p.flexible_length_m
    d = p.prb_gamma * p.flexible_length_m
    expected = [c * math.cos(q1) + d * math.cos(q1 + q2), c * math.sin(q1) + d * math.sin(q1 + q2)]
    np.testing.assert_allclose(viewer.scene.payload.position[:2], expected, atol=1e-9)
    assert not viewer.load_run(99999)  # an unknown run is reported, not raised


def decode_viser(frame: bytes) -> list[dict]:
    """One viser websocket frame: [u64 raw size][u64 zstd size][zstd msgpack]…"""
    import struct

    import msgpack
    import zstandard

    raw, packed = struct.unpack("<QQ", frame[:16])
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + packed], max_output_size=raw)
    return list(msgpack.unpackb(inner, raw=False)["messages"])


def test_a_websocket_client_receives_the_scene_and_live_updates(lab):
    import threading

    import viser
    from websockets.sync.client import connect

    received: list[bytes] = []
    stop = threading.Event()

    def listen() -> None:
        url = f"ws://127.0.0.1:{lab.viewer.server.get_port()}"
        with connect(url, subprotocols=[f"viser-v{viser.__version__}"]) as ws:
            while not stop.is_set():
                try:
                    msg = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                received.append(msg if isinstance(msg, bytes) else msg.encode())

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    time.sleep(1.0)
    initial = [m for frame in received for m in decode_viser(frame)]
    names = {m.get("name") for m in initial}
    assert {"/arm/flex_a", "/arm/flex_b", "/arm/payload", "/head/skull"} <= names
    before = len(received)
    item = queue.submit(lab.factory, lab.bus, [MotionSpec(realtime=True, settle_s=0.0)],
                        "test", lab.rig.limits, lab.settings.hic_max)[0]
    lab.worker.notify()
    _wait(lab, item.id, "running")
    time.sleep(1.0)
    live = len(received) - before
    stop.set()
    th.join(2)
    lab.worker.abort()
    _wait(lab, item.id, "aborted")
    assert live >= 10  # the arm moves in the client while the run streams
    updates = [m for frame in received[before:] for m in decode_viser(frame)
               if m.get("name") == "/arm/flex_a"]
    assert len(updates) >= 10
