"""The bridged rig: real emulator and server processes on 127.0.0.1, and protocol faults."""

from __future__ import annotations

import contextlib
import socket
import struct
import time

import msgpack
import pytest

from tests.vsl_lab.conftest import ROOT, ServerProcess, wait_item
from tests.vsl_lab.rig_peers import (
    SECRET,
    DeviceConn,
    Emulator,
    FakeDevice,
    RawClient,
    bridged_server,
    until,
)
from tests.waiting import wait_for
from vsl.impact import ImpactExperiment, simulate_impact
from vsl.sim import MotionExperiment, simulate_motion
from vsl_lab.rig.bridge import BridgedRig, parse_bridge_url
from vsl_lab.rig.protocol import encode

API = "/api/v1"


@pytest.fixture
def emulator(tmp_path):
    emu = Emulator(tmp_path / "emulator.log")
    emu.start()
    yield emu
    emu.stop()


@pytest.fixture
def bridged(tmp_path, emulator):
    srv = bridged_server(tmp_path, emulator.port)
    yield srv
    srv.stop()


@pytest.fixture
def paced(tmp_path):
    """An emulator paced in real time (``--speed 1``; the others run × 20) and a server bridged
    to it: a test that kills one side mid-run needs the run to last. At × 20 a 24 s motion
    ended in about 1.2 s, and on a loaded machine it had completed before the kill came."""
    emu = Emulator(tmp_path / "emulator.log", None, "--speed", "1")
    emu.start()
    srv = bridged_server(tmp_path, emu.port)
    yield srv, emu
    srv.stop()
    emu.stop()


def wait_connected(c, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        status = c.get(f"{API}/rig").json()
        if status["connected"] and not status["busy"]:
            return status
        time.sleep(0.1)
    raise AssertionError(f"rig not back: {status}")


def test_parity_with_the_simulated_rig(bridged):
    with bridged.client() as c:
        status = c.get(f"{API}/rig").json()
        assert status["mode"].startswith("bridge://") and status["connected"]
        m = c.post(f"{API}/queue/items", json={"kind": "motion", "controller": "PDESODF",
                                               "seed": 5}).json()
        i = c.post(f"{API}/queue/items", json={"kind": "impact", "covering": "foam",
                                               "seed": 5}).json()
        motion = c.get(f"{API}/runs/{wait_item(c, m['id'])['run_id']}").json()
        impact = c.get(f"{API}/runs/{wait_item(c, i['id'])['run_id']}").json()
    ref_run = simulate_motion(MotionExperiment(controller="PDESODF", seed=5))
    ref_m = ref_run.metrics
    ref_i = simulate_impact(ImpactExperiment(covering="foam", seed=5)).metrics
    # same code and seed on both sides: the metrics agree to rounding (tolerance 1e-12)
    assert motion["status"] == "completed" and motion["gaps"] == []
    assert motion["tracking_error_max_rad"] == pytest.approx(ref_m.tracking_error_max_rad,
                                                             rel=1e-12)
    assert motion["tip_deflection_rms_mm"] == pytest.approx(ref_m.tip_deflection_rms_mm,
                                                            rel=1e-12)
    assert impact["hic15"] == pytest.approx(ref_i.hic15, rel=1e-12)
    assert impact["peak_force_n"] == pytest.approx(ref_i.peak_force_n, rel=1e-12)
    assert motion["n_samples"] == ref_run.data.shape[0]


@contextlib.contextmanager
def bridged_pair(tmp_path, *emulator_args):
    """An emulator started with ``emulator_args`` and a server bridged to it, connected."""
    emu = Emulator(tmp_path / "e.log", None, *emulator_args)
    emu.start()
    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.env["VSL_LAB_RIG"] = f"bridge://127.0.0.1:{emu.port}"
    try:
        srv.start()
        with srv.client() as c:
            wait_connected(c)
            yield c
    finally:
        srv.stop()
        emu.stop()


def test_the_rig_enforces_its_own_limits(tmp_path):
    with bridged_pair(tmp_path, "--v-max-rad-s", "0.5") as c:
        item = c.post(f"{API}/queue/items", json={"kind": "motion"}).json()  # VC = 1 > 0.5
        ended = wait_item(c, item["id"])
        assert ended["state"] == "failed"
        assert "refused" in ended["error"] and "exceeds this rig's limit" in ended["error"]


def test_emulator_killed_mid_run_then_restarted(paced):
    bridged, emulator = paced
    with bridged.client() as c:
        item = c.post(f"{API}/queue/items", json={"kind": "motion", "settle_s": 20.0}).json()
        running = wait_item(c, item["id"], states=("running",))
        wait_for(lambda: c.get(f"{API}/runs/{running['run_id']}").json()["n_samples"] > 0,
                 120, "the first stored samples before the kill")  # a loaded machine is slow
        emulator.kill()
        ended = wait_item(c, item["id"])
        assert ended["state"] == "failed"
        assert "connection to the rig lost" in ended["error"]
        run = c.get(f"{API}/runs/{ended['run_id']}").json()
        assert run["n_samples"] > 0  # what arrived is kept
        assert c.get(f"{API}/rig").json()["connected"] is False
        nxt = c.post(f"{API}/queue/items", json={"kind": "impact"}).json()
        time.sleep(0.5)
        assert c.get(f"{API}/queue/items/{nxt['id']}").json()["state"] == "queued"
        emulator.start()
        wait_connected(c)
        assert wait_item(c, nxt["id"])["state"] == "completed"


def test_server_killed_mid_run_trips_the_watchdog(paced):
    bridged, emulator = paced
    with bridged.client() as c:
        item = c.post(f"{API}/queue/items", json={"kind": "motion", "settle_s": 20.0}).json()
        wait_item(c, item["id"], states=("running",))
        time.sleep(0.5)
    bridged.kill()
    wait_for(lambda: all(w in emulator.log.read_text() for w in ("watchdog", "stopping the arm")),
             30, "the emulator's watchdog stopping the arm")
    bridged.start()
    with bridged.client() as c:
        assert c.get(f"{API}/queue/items/{item['id']}").json()["state"] == "interrupted"
        status = wait_connected(c)
        assert "watchdog" in status["detail"]  # the rig reported the fault on reconnect


def test_gaps_in_the_sample_stream_are_recorded(tmp_path):
    with bridged_pair(tmp_path, "--drop-every", "4") as c:
        item = c.post(f"{API}/queue/items", json={"kind": "motion"}).json()
        run = c.get(f"{API}/runs/{wait_item(c, item['id'])['run_id']}").json()
        gaps = run["gaps"]
        assert gaps and all(g["missing_frames"] == 1 for g in gaps)
        # exact accounting: what arrived plus what the gaps say is missing is the whole run
        assert run["n_samples"] + sum(g["missing_samples"] for g in gaps) == 12285
        assert all(g["missing_samples"] > 0 for g in gaps)
        assert "lost" in run["error"]


@pytest.mark.parametrize(
    ("payload", "code"),
    [
        (b"\x00\x00\x00\x05hello", "protocol"),  # not msgpack
        (struct.pack(">I", 50_000_000), "protocol"),  # oversized
        (struct.pack(">I", 10) + b"\x81", "truncated"),  # then the write side closes
        (encode({"no": "type"}), "protocol"),
        (encode({"type": "hello", "protocol": 99}), "version"),
    ],
)
def test_bad_frames_end_in_a_clear_error_and_the_emulator_lives_on(emulator, payload, code):
    s = RawClient(emulator.port)
    assert s.read()["type"] == "challenge"
    s.sock.sendall(payload)
    if code == "truncated":
        s.sock.shutdown(socket.SHUT_WR)
    answer = s.read()
    assert answer["type"] == "error"
    if code == "truncated":
        assert answer["code"] == "protocol" and "inside a frame" in answer["message"]
    else:
        assert answer["code"] == code and answer["message"]
    s.close()
    good = RawClient(emulator.port)
    assert good.authenticate()["type"] == "welcome"  # still serving
    good.close()
    assert emulator.proc.poll() is None


def test_one_client_at_a_time(emulator):
    first = RawClient(emulator.port)
    assert first.authenticate()["type"] == "welcome"
    second = RawClient(emulator.port)
    answer = second.authenticate()
    assert answer["type"] == "error" and answer["code"] == "busy"
    first.close()
    second.close()


def _garbage(conn: DeviceConn) -> None:
    conn.send_raw(b"\x00\x00\x00\x03\xc1\xc1\xc1")


def _stall(conn: DeviceConn) -> None:
    time.sleep(5)  # socket open, no bytes


def test_a_stalled_rig_is_detected_and_reconnected():
    fake = FakeDevice(_stall)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET, silence_s=0.5)
    try:
        assert until(lambda: rig.status().connected)
        assert until(lambda: "silent" in rig.status().detail)
        assert not rig.ready()
        assert until(lambda: fake.connections >= 2)  # it keeps trying
    finally:
        rig.close()
        fake.close()


def test_malformed_frames_from_the_rig_do_not_crash_the_bridge():
    fake = FakeDevice(_garbage)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET)
    try:
        assert until(lambda: "undecodable" in rig.status().detail)  # the reason is shown
        assert until(lambda: fake.connections >= 2)  # and it reconnects
    finally:
        rig.close()
        fake.close()


@pytest.mark.parametrize("welcome", [{"limits": {"k_min_n_per_m": "soft"}},
                                     {"limits": [1, 2]}, {"faults": [1]}, {"status": "idle"}])
def test_a_malformed_welcome_does_not_kill_the_bridge(welcome):
    fake = FakeDevice(_stall, welcome=welcome)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET)
    try:
        assert until(lambda: "malformed" in rig.status().detail)
        assert until(lambda: fake.connections >= 2)  # the connection thread lives on
        assert not rig.status().connected
    finally:
        rig.close()
        fake.close()


def test_a_protocol_version_mismatch_is_a_clear_state():
    fake = FakeDevice(_stall, welcome={"protocol": 99})
    rig = BridgedRig("127.0.0.1", fake.port, SECRET)
    try:
        assert until(lambda: "version mismatch" in rig.status().detail)
        assert not rig.status().connected
    finally:
        rig.close()
        fake.close()


def test_bridge_urls():
    assert parse_bridge_url("bridge://rig:7700") == ("rig", 7700)
    for bad in ("tcp://rig:7700", "bridge://rig", "bridge://:7700", "bridge://rig:99999"):
        with pytest.raises(ValueError, match="bridge://host:port"):
            parse_bridge_url(bad)


def test_msgpack_frames_round_trip():
    data = encode({"type": "samples", "data": b"\x00" * 8, "n": 1})
    assert struct.unpack(">I", data[:4])[0] == len(data) - 4
    assert msgpack.unpackb(data[4:])["n"] == 1


def test_the_documented_hello_frame_is_what_the_client_sends():
    """The doc's worked example (fixed secret and nonces), byte for byte."""
    doc = (ROOT / "docs" / "rig-protocol.md").read_text()
    block = doc.split("The `hello` frame of the example, exactly")[1].split("```")[1]
    documented = bytes.fromhex(" ".join(block.split()))
    from tests.vsl_lab.rig_peers import client_proof

    secret = b"an example secret, 32 bytes long"
    device_nonce, client_nonce = bytes(range(32)), bytes(range(32, 64))
    proof = client_proof(secret, device_nonce, client_nonce)
    assert documented == encode({"type": "hello", "protocol": 2, "client": "vsl-lab/0.1.0",
                                 "nonce": client_nonce, "proof": proof})
    assert proof.hex() in doc.replace(" ", "")
