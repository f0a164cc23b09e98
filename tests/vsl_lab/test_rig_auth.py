"""The rig link is authenticated (finding 2): hostile raw-socket clients against the emulator
process, a device without the secret against the bridge, and the secret's configuration."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.vsl_lab.conftest import ROOT, ServerProcess, wait_item
from tests.vsl_lab.rig_peers import (
    SECRET,
    DeviceConn,
    Emulator,
    FakeDevice,
    RawClient,
    closed_by_peer,
    device_proof,
    frame,
    until,
)
from vsl_lab.rig.bridge import BridgedRig

pytestmark = pytest.mark.safety

API = "/api/v1"
START = {"type": "start", "run_id": "hostile", "spec": {"kind": "motion"},
         "speed_limit": {"hub_rad_s": 2.0, "margin": 0.05}}


@pytest.fixture
def emulator(tmp_path):
    emu = Emulator(tmp_path / "emulator.log")
    emu.start()
    yield emu
    emu.stop()


def _no_run_started(client: RawClient) -> bool:
    """True when the connection ends without a ``started`` (the arm did not move)."""
    client.sock.settimeout(5)
    try:
        while True:
            message = client.read()
            if message["type"] == "started":
                return False
    except (ConnectionError, OSError):
        return True


def _as_text(hello: dict) -> dict:
    return {**hello, "proof": hello["proof"].hex()}  # the right proof, but not as bin


HOSTILE_HELLOS = {
    "no proof": lambda c, n: {**c.hello(SECRET, n), "proof": None},
    "wrong secret": lambda c, n: c.hello(b"not-the-secret-0123456789", n),
    "proof as text": lambda c, n: _as_text(c.hello(SECRET, n)),
    "short nonce": lambda c, n: {**c.hello(SECRET, n), "nonce": b"123"},
    "proof for another nonce": lambda c, n: c.hello(SECRET, os.urandom(32)),
    "device's proof reflected": lambda c, n: {**c.hello(SECRET, n),
                                              "proof": device_proof(SECRET, n, b"\0" * 32),
                                              "nonce": b"\0" * 32},
    "start instead of hello": lambda c, n: START,
    "v1 hello": lambda c, n: {"type": "hello", "protocol": 1, "client": "old"},
}


@pytest.mark.parametrize("variant", sorted(HOSTILE_HELLOS))
def test_an_unauthenticated_client_is_refused_and_cannot_start_a_run(emulator, variant):
    hostile = RawClient(emulator.port)
    challenge = hostile.read()
    assert challenge["type"] == "challenge" and len(challenge["nonce"]) == 32
    # the hello and a start right behind it, in one write
    hostile.sock.sendall(frame(HOSTILE_HELLOS[variant](hostile, challenge["nonce"])) +
                         frame(START))
    answer = hostile.read()
    assert answer["type"] == "error"
    assert answer["code"] == ("version" if variant == "v1 hello" else "auth"), answer
    assert _no_run_started(hostile)  # and the device closed the connection
    hostile.close()
    legit = RawClient(emulator.port)
    welcome = legit.authenticate()
    assert welcome["type"] == "welcome" and welcome["status"]["busy"] is False
    legit.close()


def test_a_recorded_handshake_cannot_be_replayed(emulator):
    first = RawClient(emulator.port)
    challenge = first.read()
    hello = first.hello(SECRET, challenge["nonce"])
    first.send(hello)
    assert first.read()["type"] == "welcome"  # the legit session, recorded
    first.close()
    replay = RawClient(emulator.port)
    assert replay.read()["type"] == "challenge"  # a fresh nonce
    replay.sock.sendall(frame(hello) + frame(START))
    answer = replay.read()
    assert answer == {**answer, "type": "error", "code": "auth"}
    assert _no_run_started(replay)
    replay.close()


def test_silent_and_trickling_connections_neither_take_nor_block_control(emulator):
    """A hostile process connects first, many times, and says nothing (or one byte per
    second): the lab still gets the rig, and every unauthenticated connection is closed."""
    silent = [RawClient(emulator.port) for _ in range(40)]
    trickle = RawClient(emulator.port)
    assert trickle.read()["type"] == "challenge"
    trickle.sock.sendall(frame(trickle.hello())[:1])
    legit = RawClient(emulator.port)
    welcome = legit.authenticate()
    assert welcome["type"] == "welcome", welcome
    legit.start_heartbeats()
    closed = False
    for _ in range(12):  # a byte every 0.5 s for 6 s: the 2 s bound is on the whole handshake
        try:
            trickle.sock.sendall(b"\x00")
        except OSError:
            closed = True
            break
        if closed_by_peer(trickle.sock, 0.5):
            closed = True
            break
    assert closed, "a trickling handshake was kept open"
    assert all(closed_by_peer(c.sock, 5.0) for c in silent)
    legit.send({"type": "status_request"})
    assert legit.read_until("status")["type"] == "status"  # the lab kept control throughout
    for c in [*silent, trickle, legit]:
        c.close()


def test_a_second_authenticated_client_is_refused_and_the_first_keeps_control(emulator):
    first = RawClient(emulator.port)
    assert first.authenticate()["type"] == "welcome"
    first.start_heartbeats()
    second = RawClient(emulator.port)
    answer = second.authenticate()
    assert answer["type"] == "error" and answer["code"] == "busy"
    unauthenticated = RawClient(emulator.port)
    assert unauthenticated.authenticate(b"wrong-secret-0123456789")["code"] == "auth"
    first.send({"type": "status_request"})
    assert first.read_until("status")["type"] == "status"
    for c in (first, second, unauthenticated):
        c.close()


def test_the_bridge_does_not_use_a_device_that_cannot_prove_the_secret():
    started: list[bool] = []

    def then(conn: DeviceConn) -> None:
        started.append(conn.wait_for("heartbeat", 1.0) is not None)

    fake = FakeDevice(then, prove=False)
    rig = BridgedRig("127.0.0.1", fake.port, SECRET)
    try:
        assert until(lambda: "did not prove" in rig.status().detail)
        assert until(lambda: fake.authenticated >= 2)  # it retries, and never connects
        assert not rig.status().connected
        assert started and not any(started)  # not even a heartbeat went to the impostor
    finally:
        rig.close()
        fake.close()


def test_the_bridge_with_a_wrong_secret_is_refused(emulator):
    rig = BridgedRig("127.0.0.1", emulator.port, b"a-wrong-secret-0123456789")
    try:
        assert until(lambda: "(auth)" in rig.status().detail)
        assert not rig.status().connected
    finally:
        rig.close()
    assert "authentication failed" in emulator.log.read_text()


def _emulator_exit(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "vsl_lab.cli", "rig-emulator", "--port", "0",
                           *args], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=60)


def test_the_emulator_refuses_to_start_without_a_usable_secret(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("VSL_LAB_RIG_SECRET")}
    short = tmp_path / "short"
    short.write_text("tooshort\n")
    cases = [((), "no rig secret configured"),
             (("--secret-file", str(tmp_path / "missing")), "cannot read"),
             (("--secret-file", str(short)), "at least 16"),
             (("--secret", "0123456789abcdef0123"), "unrecognized arguments")]
    for args, message in cases:
        done = _emulator_exit(env, *args)
        assert done.returncode == 2 and message in done.stderr, (args, done.stderr)
    both = _emulator_exit({**env, "VSL_LAB_RIG_SECRET": "x" * 20,
                           "VSL_LAB_RIG_SECRET_FILE": str(short)})
    assert both.returncode == 2 and "not both" in both.stderr


def test_secret_files_on_both_sides_and_a_server_without_one_refuses_to_start(tmp_path):
    secret_file = tmp_path / "rig_secret"
    secret_file.write_bytes(SECRET + b"\n")  # a trailing newline is not part of it
    env = {k: v for k, v in os.environ.items() if not k.startswith("VSL_LAB_RIG_SECRET")}
    emu = Emulator(tmp_path / "e.log", None, "--secret-file", str(secret_file), env=env)
    emu.start()
    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.env = {k: v for k, v in srv.env.items() if not k.startswith("VSL_LAB_RIG_SECRET")}
    srv.env["VSL_LAB_RIG"] = f"bridge://127.0.0.1:{emu.port}"
    try:
        with pytest.raises(RuntimeError, match="VSL_LAB_RIG_SECRET"):
            srv.start()  # bridged, but no secret: it says what to set and does not serve
        srv.env["VSL_LAB_RIG_SECRET_FILE"] = str(secret_file)
        srv.start()
        with srv.client() as c:
            assert until(lambda: c.get(f"{API}/rig").json()["connected"], 20)
            item = c.post(f"{API}/queue/items", json={"kind": "impact"}).json()
            assert wait_item(c, item["id"])["state"] == "completed"
    finally:
        srv.stop()
        emu.stop()


def test_the_implementation_computes_the_documented_proofs():
    from vsl_lab.rig import auth

    doc = (ROOT / "docs" / "rig-protocol.md").read_text()
    example = doc.split("Worked example:")[1].split("```")[1]
    proofs = {line.split("=")[0].strip(): bytes.fromhex(line.split("=")[1])
              for line in example.strip().splitlines()}
    secret = b"an example secret, 32 bytes long"
    device_nonce, client_nonce = bytes(range(32)), bytes(range(32, 64))
    assert proofs["hello.proof"] == auth.client_proof(secret, device_nonce, client_nonce)
    assert proofs["welcome.proof"] == auth.device_proof(secret, device_nonce, client_nonce)
    assert proofs["welcome.proof"] == device_proof(secret, device_nonce, client_nonce)


@pytest.mark.parametrize(("says", "detail"), [("nothing", "no challenge"),
                                              ("only a challenge", "no welcome")])
def test_a_device_that_hangs_in_the_handshake_is_given_up_and_retried(says, detail):
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    accepted: list[socket.socket] = []

    def serve() -> None:
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            accepted.append(conn)
            if says == "only a challenge":
                conn.sendall(frame({"type": "challenge", "protocol": 2, "nonce": os.urandom(32)}))

    threading.Thread(target=serve, daemon=True).start()
    rig = BridgedRig("127.0.0.1", server.getsockname()[1], SECRET)
    try:
        assert until(lambda: detail in rig.status().detail, 15), rig.status().detail
        assert until(lambda: len(accepted) >= 2, 15)  # bounded, then it tries again
        assert not rig.status().connected
    finally:
        rig.close()
        server.close()
        for conn in accepted:
            conn.close()
