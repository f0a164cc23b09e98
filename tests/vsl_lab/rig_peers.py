"""Peers of the rig link for tests: the emulator as a real process, a raw-socket client (legit
or hostile), and a fake device for the bridge. Real TCP on 127.0.0.1 throughout.

The raw client and the fake device frame and authenticate with their own code (struct, msgpack,
hmac), written from docs/rig-protocol.md, not with the implementation under test.
"""

from __future__ import annotations

import hashlib
import hmac
import itertools
import os
import queue
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack

from tests.vsl_lab.conftest import RIG_SECRET, ROOT, free_port

SECRET = RIG_SECRET.encode()
VERSION = 2
CLIENT_LABEL = b"vsl-rig/2 client\x00"
DEVICE_LABEL = b"vsl-rig/2 device\x00"


def frame(message: dict[str, Any]) -> bytes:
    payload = msgpack.packb(message, use_bin_type=True)
    return struct.pack(">I", len(payload)) + payload


def client_proof(secret: bytes, device_nonce: bytes, client_nonce: bytes) -> bytes:
    return hmac.new(secret, CLIENT_LABEL + device_nonce + client_nonce, hashlib.sha256).digest()


def device_proof(secret: bytes, device_nonce: bytes, client_nonce: bytes) -> bytes:
    return hmac.new(secret, DEVICE_LABEL + client_nonce + device_nonce, hashlib.sha256).digest()


def recv_exact(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise ConnectionError("closed")
        data += chunk
    return data


def recv_frame(sock: socket.socket) -> dict[str, Any]:
    """One whole frame (blocking up to the socket's timeout; a test peer reads whole frames)."""
    (n,) = struct.unpack(">I", recv_exact(sock, 4))
    return msgpack.unpackb(recv_exact(sock, n), raw=False)


def closed_by_peer(sock: socket.socket, timeout_s: float = 5.0) -> bool:
    """Whether the peer closes the connection within ``timeout_s`` (frames before are read)."""
    sock.settimeout(timeout_s)
    try:
        while sock.recv(65536):
            pass
        return True
    except ConnectionResetError:
        return True
    except TimeoutError:
        return False


class RawClient:
    """A client of the device written from the protocol document: legit or hostile."""

    def __init__(self, port: int, timeout_s: float = 5.0) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._lock = threading.Lock()
        self._closed = threading.Event()

    def send(self, message: dict[str, Any]) -> None:
        self.send_raw(frame(message))

    def send_raw(self, data: bytes) -> None:
        with self._lock:
            self.sock.sendall(data)

    def start_heartbeats(self) -> None:
        """Heartbeats every 20 ms from a thread (whole frames) until :meth:`close`."""
        def beat() -> None:
            while not self._closed.wait(0.02):
                try:
                    self.send({"type": "heartbeat", "t": time.time()})
                except OSError:
                    return

        threading.Thread(target=beat, daemon=True).start()

    def read(self) -> dict[str, Any]:
        return recv_frame(self.sock)

    def read_until(self, kind: str, timeout_s: float = 10.0) -> dict[str, Any]:
        """The next frame of ``kind``, skipping heartbeats and others."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            message = self.read()
            if message["type"] == kind or message["type"] == "error":
                return message
        raise AssertionError(f"no {kind!r} in {timeout_s} s")

    def hello(self, secret: bytes = SECRET, device_nonce: bytes | None = None,
              client_nonce: bytes | None = None) -> dict[str, Any]:
        """A hello answering ``device_nonce`` (default: the challenge's) with ``secret``."""
        client_nonce = client_nonce or os.urandom(32)
        return {"type": "hello", "protocol": VERSION, "client": "test", "nonce": client_nonce,
                "proof": client_proof(secret, device_nonce or b"", client_nonce)}

    def authenticate(self, secret: bytes = SECRET) -> dict[str, Any]:
        """Full handshake; returns the device's answer (``welcome`` whose proof is checked)."""
        challenge = self.read()
        assert challenge["type"] == "challenge" and challenge["protocol"] == VERSION
        hello = self.hello(secret, challenge["nonce"])
        self.send(hello)
        answer = self.read()
        if answer["type"] == "welcome":
            assert answer["proof"] == device_proof(secret, challenge["nonce"], hello["nonce"])
        return answer

    def close(self) -> None:
        self._closed.set()
        with self._lock:
            self.sock.close()


class Emulator:
    """``vsl-lab rig-emulator`` as a real process, with the test secret in its environment.

    Its watchdog waits 2 s for the lab's heartbeats, not the 200 ms a rig on a quiet machine
    can afford: a loaded test machine stalls a server process for longer now and then, and a
    test about something else would see its run stopped by the watchdog (a red-team test of
    calibrations did, at 208 ms). A lost connection trips it at once whatever the timeout;
    a test about the silence itself passes its own ``--watchdog-ms`` (the last one counts)."""

    def __init__(self, log: Path, port: int | None = None, *extra: str,
                 env: dict[str, str] | None = None) -> None:
        self.port = port or free_port()
        self.log = log
        self.extra = extra
        self.env = {**os.environ, "VSL_LAB_RIG_SECRET": RIG_SECRET} if env is None else env
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "vsl_lab.cli", "rig-emulator", "--port", str(self.port),
             "--speed", "20", "--watchdog-ms", "2000", *self.extra],
            stdout=self.log.open("ab"), stderr=subprocess.STDOUT, cwd=ROOT, env=self.env)
        for _ in range(400):
            if self.proc.poll() is not None:
                raise RuntimeError(self.log.read_text())
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1) as probe:
                    probe.settimeout(5)
                    assert recv_frame(probe)["type"] == "challenge"  # serving
                time.sleep(0.05)  # let the probe's handshake end
                return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError(self.log.read_text())

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.kill()


class DeviceConn:
    """One connection of the fake device, after its handshake."""

    def __init__(self, sock: socket.socket) -> None:
        # the handshake's 10 s timeout ends with it: a lab silent for longer (a loaded machine
        # between its link and its first start) must not look like a closed link to the reader
        sock.settimeout(None)
        self.sock = sock
        self.frames: queue.Queue[dict[str, Any]] = queue.Queue()
        self.received: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        try:
            while True:
                message = recv_frame(self.sock)
                self.received.append(message)
                self.frames.put(message)
        except (OSError, ValueError):
            self.frames.put({"type": "_closed"})

    def send(self, message: dict[str, Any]) -> None:
        self.send_raw(frame(message))

    def send_raw(self, data: bytes) -> None:
        with self._lock:
            self.sock.sendall(data)

    def send_split(self, data: bytes, cuts: list[int], delay_s: float) -> None:
        """``data`` in pieces cut at ``cuts``, with ``delay_s`` between pieces."""
        with self._lock:
            edges = [0, *cuts, len(data)]
            for a, b in itertools.pairwise(edges):
                self.sock.sendall(data[a:b])
                if b < len(data):
                    time.sleep(delay_s)

    def wait_for(self, kind: str, timeout_s: float = 10.0, *,
                 heartbeat: bool = False) -> dict[str, Any] | None:
        """The next ``kind`` frame (None on timeout or a closed link). ``heartbeat``: keep the
        link alive meanwhile, as a real rig does (the lab drops a rig silent for 1 s, and a
        loaded machine can take longer than that from the link to the lab's first start)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if heartbeat:
                try:
                    self.send({"type": "heartbeat", "t": time.time()})
                except OSError:
                    return None
            try:
                message = self.frames.get(timeout=0.02 if heartbeat else 0.05)
            except queue.Empty:
                continue
            if message["type"] in (kind, "_closed"):
                return message if message["type"] == kind else None
        return None

    def heartbeat_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.send({"type": "heartbeat", "t": time.time()})
            time.sleep(0.02)


WELCOME: dict[str, Any] = {"type": "welcome", "protocol": VERSION, "rig_id": "fake",
                           "limits": {}, "faults": [], "status": {"busy": False}}


class FakeDevice:
    """A device that authenticates (or pretends to) and then does ``then(conn)``.

    ``prove=False``: the welcome carries a wrong proof (a device without the secret).
    ``split_handshake``: the challenge and the welcome go out one byte at a time.
    """

    def __init__(self, then: Callable[[DeviceConn], None], *, prove: bool = True,
                 secret: bytes = SECRET, welcome: dict[str, Any] | None = None,
                 split_handshake: bool = False) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.then, self.prove, self.secret = then, prove, secret
        self.welcome = {**WELCOME, **(welcome or {})}
        self.split_handshake = split_handshake
        self.connections = 0
        self.authenticated = 0
        self.conns: list[DeviceConn] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                sock, _ = self.server.accept()
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._session, args=(sock,), daemon=True).start()

    def _send(self, sock: socket.socket, message: dict[str, Any]) -> None:
        data = frame(message)
        if not self.split_handshake:
            sock.sendall(data)
            return
        for i in range(len(data)):
            sock.sendall(data[i:i + 1])
            time.sleep(0.001)

    def _session(self, sock: socket.socket) -> None:
        sock.settimeout(10)
        try:
            device_nonce = os.urandom(32)
            self._send(sock, {"type": "challenge", "protocol": VERSION, "nonce": device_nonce})
            hello = recv_frame(sock)
            cn = hello["nonce"]
            if hello.get("proof") != client_proof(self.secret, device_nonce, cn):
                sock.sendall(frame({"type": "error", "code": "auth", "message": "bad proof"}))
                return
            proof = device_proof(self.secret if self.prove else b"not the secret 0123456789",
                                 device_nonce, cn)
            self._send(sock, {**self.welcome, "proof": proof})
            self.authenticated += 1
            conn = DeviceConn(sock)
            self.conns.append(conn)
            self.then(conn)
        except OSError:
            pass
        finally:
            time.sleep(0.1)
            sock.close()

    def close(self) -> None:
        self.server.close()


def until(predicate: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def bridged_server(tmp_path: Path, port: int, timeout_s: float = 20.0) -> Any:
    """A ``vsl-lab serve`` on a new SQLite file, bridged to the rig at ``port``, once it shows
    the rig connected (stop it after)."""
    from tests.vsl_lab.conftest import ServerProcess

    srv = ServerProcess(tmp_path / "lab.sqlite3", tmp_path / "server.log")
    srv.env["VSL_LAB_RIG"] = f"bridge://127.0.0.1:{port}"
    srv.start()
    with srv.client() as c:
        deadline = time.monotonic() + timeout_s
        while not c.get("/api/v1/rig").json()["connected"]:
            assert time.monotonic() < deadline, "the server did not connect to the rig"
            time.sleep(0.1)
    return srv
