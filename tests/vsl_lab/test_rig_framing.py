"""Frames that arrive in pieces keep their sync on both ends of the rig link (finding 9): split
at every byte boundary and delayed, one byte at a time, against the emulator process and a
bridge talking to a fake device; a partial frame is not activity for the silence rules."""

from __future__ import annotations

import time

import pytest

from tests.vsl_lab.rig_peers import (
    SECRET,
    DeviceConn,
    Emulator,
    FakeDevice,
    RawClient,
    closed_by_peer,
    frame,
    until,
)
from vsl_lab.rig.bridge import BridgedRig

DELAY_S = 0.05
"""Longer than the heartbeat interval, the read timeout both ends used to drop bytes after."""


@pytest.fixture
def emulator(tmp_path):
    emu = Emulator(tmp_path / "emulator.log")
    emu.start()
    yield emu
    emu.stop()


def test_the_emulator_reassembles_frames_in_any_pieces(emulator):
    client = RawClient(emulator.port)
    challenge = client.read()
    hello = frame(client.hello(device_nonce=challenge["nonce"]))
    for i in range(len(hello)):  # the handshake one byte at a time
        client.send_raw(hello[i:i + 1])
        time.sleep(0.004)
    assert client.read()["type"] == "welcome"
    request = frame({"type": "status_request"})
    for cut in range(1, len(request)):  # every byte boundary, with a delay in between
        client.send_raw(request[:cut])
        time.sleep(DELAY_S)
        client.send_raw(request[cut:])
        assert client.read_until("status")["type"] == "status", cut
    start = frame({"type": "start", "run_id": "split", "spec": {"kind": "impact"},
                   "speed_limit": {"hub_rad_s": 1.0, "margin": 0.05}})
    for i in range(len(start)):  # a start one byte at a time, a pause every 16 bytes
        client.send_raw(start[i:i + 1])
        time.sleep(DELAY_S if i % 16 == 15 else 0.0)
    client.start_heartbeats()
    assert client.read_until("started")["run_id"] == "split"
    finished = client.read_until("finished", 60)
    assert finished["status"] == "completed", finished
    client.close()


_STATUS_BYTES = len(frame({"type": "status", "busy": False, "k_link_n_per_m": 1000.0}))


def _split_everything(conn: DeviceConn) -> None:
    """Heartbeats in two writes 40 ms apart, then status frames cut at every byte."""
    for _ in range(25):
        beat = frame({"type": "heartbeat", "t": time.time()})
        conn.send_split(beat, [len(beat) // 2], 0.04)
    for _ in range(3):  # one byte at a time
        beat = frame({"type": "heartbeat", "t": time.time()})
        conn.send_split(beat, list(range(1, len(beat))), 0.005)
    for cut in range(1, _STATUS_BYTES):
        data = frame({"type": "status", "busy": False, "k_link_n_per_m": 1000.0 + cut})
        conn.send_split(data, [cut], DELAY_S)
    conn.heartbeat_for(1.0)


def test_the_bridge_keeps_one_connection_when_the_rig_splits_every_frame():
    fake = FakeDevice(_split_everything, split_handshake=True)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET)
    try:
        assert until(lambda: rig.status().connected, 20)
        last = 1000.0 + _STATUS_BYTES - 1
        assert until(lambda: rig.status().k_link_n_per_m == last, 30), rig.status()
        assert fake.connections == 1 and rig.status().connected  # no reconnect
        assert fake.conns[0].wait_for("heartbeat", 1.0) is not None  # and it talks back
    finally:
        rig.close()
        fake.close()


def _half_a_frame_then_silence(conn: DeviceConn) -> None:
    beat = frame({"type": "heartbeat", "t": time.time()})
    conn.send_raw(beat[: len(beat) // 2])
    time.sleep(5)


def test_a_partial_frame_does_not_count_as_life_on_the_bridge():
    fake = FakeDevice(_half_a_frame_then_silence)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET, silence_s=0.5)
    try:
        assert until(lambda: "silent" in rig.status().detail)
        assert until(lambda: fake.connections >= 2)
    finally:
        rig.close()
        fake.close()


def test_a_client_that_stalls_inside_a_frame_loses_control_of_the_emulator(emulator):
    hung = RawClient(emulator.port)
    assert hung.authenticate()["type"] == "welcome"
    request = frame({"type": "status_request"})
    hung.send_raw(request[:3])  # and nothing more
    assert closed_by_peer(hung.sock, 10.0)  # the device ends the session
    lab = RawClient(emulator.port)
    welcome = lab.authenticate()
    assert welcome["type"] == "welcome", welcome  # the rig is free again
    hung.close()
    lab.close()
