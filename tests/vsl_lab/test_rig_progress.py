"""A bridged run cannot hang, and e-stop and abort tell the truth (findings 3 and 11): fake
devices that heartbeat but send no samples, ignore stop, stream past their deadline or never
acknowledge an e-stop; the emulator process for the positive cases; a real server for the
whole path; and the speed limit that every start carries."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest

from tests.vsl_lab.conftest import ServerProcess, wait_item
from tests.vsl_lab.rig_peers import SECRET, DeviceConn, Emulator, FakeDevice, RawClient, until
from vsl_lab.rig.base import RunOutcome, RunSink, SpeedLimit
from vsl_lab.rig.bridge import BridgedRig
from vsl_lab.specs import MotionSpec

API = "/api/v1"
LIMIT = SpeedLimit(1.04, 0.05)


class Collect(RunSink):
    def __init__(self) -> None:
        self.rows = 0

    def begin(self, channels: tuple[str, ...], sample_rate_hz: float,
              expected_samples: int) -> None:
        self.channels = channels

    def write(self, samples: np.ndarray) -> None:
        self.rows += samples.shape[0]

    def progress(self, fraction: float, live: dict[str, float]) -> None:
        pass


def run_in_thread(rig: BridgedRig, should_abort=lambda: False, limit=LIMIT,
                  sink: RunSink | None = None) -> tuple[threading.Thread, list[RunOutcome]]:
    out: list[RunOutcome] = []
    thread = threading.Thread(target=lambda: out.append(rig.run(
        MotionSpec(kind="motion"), sink or Collect(), should_abort, limit)), daemon=True)
    thread.start()
    return thread, out


def finish(thread: threading.Thread, out: list[RunOutcome], timeout_s: float = 30.0) -> RunOutcome:
    thread.join(timeout_s)
    assert out, f"the run was still 'running' after {timeout_s} s"
    return out[0]


def _stream(conn: DeviceConn, seconds: float, run_id: str | None = None) -> None:
    """Heartbeats (and one samples row per 20 ms for ``run_id``) until the link closes."""
    end, seq = time.monotonic() + seconds, 0
    try:
        while time.monotonic() < end:
            conn.send({"type": "heartbeat", "t": time.time()})
            if run_id is not None:
                conn.send({"type": "samples", "run_id": run_id, "seq": seq, "start_index": seq,
                           "n": 1, "data": b"\0\0\0\0", "t": time.time()})
                seq += 1
            time.sleep(0.02)
    except OSError:
        pass


def _started(conn: DeviceConn, expected_samples: int = 100_000) -> str | None:
    """Answer the next start with ``started`` (None when the link closes first, e.g. on a
    reconnect at the end of a test). The wait is long: a loaded machine may take seconds from
    the link to the first start (a run that started after a short wait here would never be
    answered, and fail for another reason than the one under test)."""
    start = conn.wait_for("start", 60, heartbeat=True)
    if start is None:
        return None
    conn.send({"type": "started", "run_id": start["run_id"], "channels": ["q1_rad"],
               "sample_rate_hz": 1000.0, "expected_samples": expected_samples})
    return str(start["run_id"])


def _no_samples(conn: DeviceConn) -> None:
    """Starts, then only heartbeats, holding the link open until the lab drops it (a fixed
    streaming time could end first on a loaded machine and look like a lost link)."""
    _started(conn)
    _stream(conn, 120)


def _ignores_stop(conn: DeviceConn) -> None:
    _stream(conn, 10, _started(conn))


def _endless(conn: DeviceConn) -> None:
    _stream(conn, 10, _started(conn, expected_samples=200))  # says 0.2 s, streams on


@pytest.mark.parametrize(("behaviour", "abort", "reason"), [
    (_no_samples, False, "no progress: no samples from the rig for 0.5 s"),
    (_ignores_stop, True, "the rig did not confirm the stop"),
    (_endless, False, "overran its deadline"),
])
def test_a_run_the_rig_does_not_finish_fails_and_the_link_is_remade(behaviour, abort, reason):
    fake = FakeDevice(behaviour)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET, progress_timeout_s=0.5,
                     stop_timeout_s=0.5, deadline_margin_s=0.5)
    try:
        assert until(lambda: rig.status().connected)
        t0 = time.monotonic()
        thread, out = run_in_thread(rig, (lambda: time.monotonic() - t0 > 0.3) if abort
                                    else (lambda: False))
        outcome = finish(thread, out)
        assert outcome.status == "failed" and reason in outcome.error, outcome
        assert "link to the rig was dropped" in outcome.error
        if abort:  # the stop was sent, and ignored
            assert any(m["type"] == "stop" for m in fake.conns[0].received)
        assert until(lambda: fake.authenticated >= 2 and rig.status().connected)  # re-made
    finally:
        rig.close()
        fake.close()


def test_the_deadline_scales_with_the_rigs_real_time_speed():
    """At ×0.05 a 0.2 s run may take 4 s: it is not cut at 0.2 s × 1.5 + margin."""
    def slow(conn: DeviceConn) -> None:
        run_id = _started(conn, expected_samples=200)
        if run_id is None:
            return
        _stream(conn, 1.5, run_id)
        conn.send({"type": "finished", "run_id": run_id, "status": "completed",
                   "metrics": {}, "error": None, "n_frames": 0, "n_samples": 0})
        _stream(conn, 5)

    fake = FakeDevice(slow, welcome={"realtime_speed": 0.05})
    rig = BridgedRig("127.0.0.1", fake.port, SECRET, deadline_margin_s=0.5)
    try:
        assert until(lambda: rig.status().connected)
        assert rig.realtime_speed == 0.05
        outcome = finish(*run_in_thread(rig))
        assert outcome.status == "completed", outcome
    finally:
        rig.close()
        fake.close()


def _server_with(tmp_path, fake: FakeDevice, **env: str) -> ServerProcess:
    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.env.update({"VSL_LAB_RIG": f"bridge://127.0.0.1:{fake.port}", **env})
    srv.start()
    return srv


def test_through_the_server_a_stuck_rig_fails_the_run_and_an_ignored_abort_too(tmp_path):
    starts: list[str] = []

    def first_stuck_then_deaf(conn: DeviceConn) -> None:
        """The first run gets no samples, any later one ignores its stop: chosen by the runs
        started, not by the links (a link re-made before the first start keeps the order)."""
        run_id = _started(conn)
        if run_id is None:
            return
        starts.append(run_id)
        _stream(conn, 120 if len(starts) == 1 else 10, None if len(starts) == 1 else run_id)

    fake = FakeDevice(first_stuck_then_deaf)
    srv = _server_with(tmp_path, fake, VSL_LAB_RIG_PROGRESS_TIMEOUT_S="1",
                       VSL_LAB_RIG_STOP_TIMEOUT_S="1")
    try:
        with srv.client() as c:
            assert until(lambda: c.get(f"{API}/rig").json()["connected"], 20)
            first = c.post(f"{API}/queue/items", json={"kind": "motion"}).json()
            ended = wait_item(c, first["id"], timeout_s=30)
            assert ended["state"] == "failed" and "no progress" in ended["error"], ended
            second = c.post(f"{API}/queue/items", json={"kind": "motion"}).json()
            wait_item(c, second["id"], states=("running",), timeout_s=30)
            assert c.post(f"{API}/queue/abort").status_code < 300
            ended = wait_item(c, second["id"], timeout_s=30)
            assert ended["state"] == "failed", ended
            assert "did not confirm the stop" in ended["error"]
            assert until(lambda: c.get(f"{API}/rig").json()["connected"], 20)
            assert fake.authenticated >= 3  # the link was re-made after each
    finally:
        srv.stop()
        fake.close()


# -- e-stop ------------------------------------------------------------------------------------
def test_an_estop_is_confirmed_only_after_the_emulator_stopped_the_run(tmp_path):
    emu = Emulator(tmp_path / "e.log", None, "--speed", "1")
    emu.start()
    rig = BridgedRig("127.0.0.1", emu.port, SECRET)
    try:
        assert until(lambda: rig.status().connected, 20)
        sink = Collect()
        thread, out = run_in_thread(rig, sink=sink)
        assert until(lambda: sink.rows > 0)
        result = rig.estop(timeout_s=2.0)
        assert result.confirmed, result
        assert "confirmed" in result.detail
        outcome = finish(thread, out, 10)
        assert outcome.status == "aborted" and "e-stop" in outcome.error
        assert until(lambda: rig.status().estopped)
        refused = rig.run(MotionSpec(kind="motion"), Collect(), lambda: False, LIMIT)
        assert refused.status == "failed" and "e-stopped" in refused.error
    finally:
        rig.close()
        emu.stop()


def _acks_with(make_id):
    def behaviour(conn: DeviceConn) -> None:
        estop = conn.wait_for("estop", 5, heartbeat=True)
        if estop is None:
            return
        conn.send({"type": "estopped", "id": make_id(estop.get("id")), "torque_off": True})
        _stream(conn, 5)

    return behaviour


@pytest.mark.parametrize("behaviour", [
    lambda conn: _stream(conn, 5), _acks_with(lambda i: i + 1), _acks_with(lambda i: f"{i}"),
    _acks_with(lambda i: True), _acks_with(lambda i: [i])],
    ids=["never acknowledges", "another id", "the id as text", "true", "a list"])
def test_an_estop_the_rig_does_not_acknowledge_is_reported_unconfirmed(behaviour):
    fake = FakeDevice(behaviour)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET)
    try:
        assert until(lambda: rig.status().connected)
        result = rig.estop(timeout_s=0.3)
        assert not result.confirmed and "did not confirm" in result.detail, result
        assert "hardware stop" in result.detail
        assert any(m["type"] == "estop" and m.get("id") is not None
                   for m in fake.conns[0].received)
        assert until(lambda: fake.authenticated >= 2)  # the link was dropped (watchdog)
    finally:
        rig.close()
        fake.close()


def test_an_estop_without_a_connection_is_unconfirmed(tmp_path):
    rig = BridgedRig("127.0.0.1", Emulator(tmp_path / "unused.log").port, SECRET)
    try:
        result = rig.estop()
        assert not result.confirmed and "not connected" in result.detail
    finally:
        rig.close()


# -- the speed limit in every start --------------------------------------------------------------
def test_the_start_frame_carries_the_lab_speed_limit_and_none_sends_nothing():
    starts: list[dict[str, Any]] = []

    def record(conn: DeviceConn) -> None:
        start = conn.wait_for("start", 5, heartbeat=True)
        if start is not None:
            starts.append(start)
            conn.send({"type": "rejected", "run_id": start["run_id"], "reason": "recorded"})
        _stream(conn, 3)

    fake = FakeDevice(record)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET)
    try:
        assert until(lambda: rig.status().connected)
        none = rig.run(MotionSpec(kind="motion"), Collect(), lambda: False, None)
        assert none.status == "failed" and "no speed limit" in none.error
        outcome = rig.run(MotionSpec(kind="motion"), Collect(), lambda: False,
                          SpeedLimit(0.9, 0.1))
        assert outcome.status == "failed" and "recorded" in outcome.error
        assert len(starts) == 1  # only the second run was sent
        assert starts[0]["speed_limit"] == {"hub_rad_s": 0.9, "margin": 0.1}
    finally:
        rig.close()
        fake.close()


BAD_LIMITS = {"missing": None, "not a map": 1.0, "zero": {"hub_rad_s": 0, "margin": 0.05},
              "negative": {"hub_rad_s": -1.0, "margin": 0.05},
              "nan": {"hub_rad_s": float("nan"), "margin": 0.05},
              "text": {"hub_rad_s": "1.0", "margin": 0.05},
              "bool": {"hub_rad_s": True, "margin": 0.05}, "no margin": {"hub_rad_s": 1.0},
              "negative margin": {"hub_rad_s": 1.0, "margin": -0.1},
              "huge margin": {"hub_rad_s": 1.0, "margin": 2.0},
              "infinite margin": {"hub_rad_s": 1.0, "margin": float("inf")}}


def test_the_emulator_rejects_a_start_without_a_valid_speed_limit_and_supervises_it(tmp_path):
    emu = Emulator(tmp_path / "e.log")
    emu.start()
    client = RawClient(emu.port)
    try:
        assert client.authenticate()["type"] == "welcome"
        client.start_heartbeats()
        for name, limit in BAD_LIMITS.items():
            start = {"type": "start", "run_id": name, "spec": {"kind": "motion"}}
            client.send(start if limit is None else {**start, "speed_limit": limit})
            answer = client.read_until("rejected")
            assert answer["type"] == "rejected" and answer["run_id"] == name, answer
            assert "speed_limit" in answer["reason"], answer
        # a limit well below the spec's VC = 1 rad/s: the rig's supervisor stops the run
        client.send({"type": "start", "run_id": "slow", "spec": {"kind": "motion"},
                     "speed_limit": {"hub_rad_s": 0.3, "margin": 0.05}})
        assert client.read_until("started")["run_id"] == "slow"
        finished = client.read_until("finished", 60)
        assert finished["status"] == "failed" and "0.3000" in finished["error"], finished
    finally:
        client.close()
        emu.stop()


def test_the_emulator_caps_a_clients_speed_limit_with_its_own(tmp_path):
    """Found by an attacker holding the secret: a start with speed_limit {hub: 100, margin:
    0.5} ran at 1.95 rad/s, 1.9× eq. (62). The device supervises a motion at no more than its
    own eq. (62) limit (``--hic-max``, at its K_min) with at most a 10 % margin."""
    emu = Emulator(tmp_path / "e.log")
    emu.start()
    client = RawClient(emu.port)
    try:
        assert client.authenticate()["type"] == "welcome"
        client.start_heartbeats()
        client.send({"type": "start", "run_id": "greedy",
                     "spec": {"kind": "motion", "controller": "PD", "v_max_rad_s": 2.0,
                              "a_max_rad_s2": 50, "j_max_rad_s3": 500,
                              "target_angle_rad": 3.0, "settle_s": 0.2},
                     "speed_limit": {"hub_rad_s": 100.0, "margin": 0.5}})
        assert client.read_until("started")["run_id"] == "greedy"
        finished = client.read_until("finished", 60)
        assert finished["status"] == "failed", finished
        assert "speed supervisor" in finished["error"] and "1.0435" in finished["error"]
    finally:
        client.close()
        emu.stop()


class _DiskFails(Collect):
    """A sink whose device fails on the third write (what run_sink raises: an OSError)."""

    def write(self, samples: np.ndarray) -> None:
        super().write(samples)
        if self.rows >= 3:
            raise OSError(5, "Input/output error")


@pytest.mark.safety
def test_a_run_the_lab_cannot_store_is_stopped_on_the_rig():
    """Issue 19 (finding 5, bridged side): an I/O error storing the samples fails the run
    and sends the rig a stop; before, the error escaped and the arm ran on unwatched."""
    fake = FakeDevice(_ignores_stop)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET, stop_timeout_s=0.5)
    try:
        assert until(lambda: rig.status().connected)
        outcome = finish(*run_in_thread(rig, sink=_DiskFails()))
        assert outcome.status == "failed" and "could not store" in outcome.error, outcome
        assert until(lambda: any(m["type"] == "stop" for m in fake.conns[0].received))
    finally:
        rig.close()
        fake.close()
