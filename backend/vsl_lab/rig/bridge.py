"""The bridged rig: the server's side of the rig protocol, with reconnects and fault handling.

A background thread keeps one connection to the rig (``bridge://host:port``): handshake, then
frames in, heartbeats out every 20 ms. A rig silent for ``silence_s`` is treated as gone; the
connection is closed and re-opened with exponential backoff. A run whose connection is lost
ends ``failed`` with the reason and keeps the samples received; the queue starts nothing until
the rig reports itself connected, idle and not e-stopped again.
"""

from __future__ import annotations

import logging
import queue
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import vsl_lab
from vsl_lab.rig.base import (
    EstopResult,
    Rig,
    RigLimits,
    RigStatus,
    RunOutcome,
    RunSink,
    SpeedLimit,
)
from vsl_lab.rig.protocol import (
    HEARTBEAT_INTERVAL_S,
    PROTOCOL_VERSION,
    FrameWriter,
    ProtocolError,
    read_frame,
    unpack_samples,
)
from vsl_lab.specs import ImpactSpec, MotionSpec

log = logging.getLogger("vsl_lab.bridge")
_LOST = {"type": "_connection_lost"}


def parse_bridge_url(url: str) -> tuple[str, int]:
    if not url.startswith("bridge://"):
        raise ValueError(f"a bridge URL looks like bridge://host:port, got {url!r}")
    host, _, port = url[len("bridge://"):].rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"a bridge URL looks like bridge://host:port, got {url!r}")
    return host, int(port)


class BridgedRig(Rig):
    """A rig reached over TCP; see docs/rig-protocol.md."""

    def __init__(self, host: str, port: int, silence_s: float = 1.0,
                 start_timeout_s: float = 10.0, max_backoff_s: float = 2.0) -> None:
        self.host, self.port = host, port
        self.silence_s, self.start_timeout_s, self.max_backoff_s = (silence_s, start_timeout_s,
                                                                    max_backoff_s)
        self.limits = RigLimits()
        self._writer: FrameWriter | None = None
        self._sock: socket.socket | None = None
        self._connected = threading.Event()
        self._closing = threading.Event()
        self._run_frames: queue.Queue[dict[str, Any]] = queue.Queue()
        self._active_run: str | None = None
        self._rig_status: dict[str, Any] = {}
        self._detail = "not connected yet"
        self._faults: list[dict[str, Any]] = []
        self._live: dict[str, float] = {}
        self._estop_local = False
        self._thread = threading.Thread(target=self._connection_loop, name="vsl-lab-bridge",
                                        daemon=True)
        self._thread.start()

    # -- Rig interface -----------------------------------------------------------------
    def status(self) -> RigStatus:
        s = self._rig_status
        return RigStatus(mode=f"bridge://{self.host}:{self.port}",
                         connected=self._connected.is_set(),
                         busy=bool(s.get("busy")) or self._active_run is not None,
                         estopped=bool(s.get("estopped")) or self._estop_local,
                         k_link_n_per_m=self._live.get("k_link_n_per_m", s.get("k_link_n_per_m")),
                         pressure_pa=s.get("pressure_pa"), detail=self._detail)

    def ready(self) -> bool:
        s = self.status()
        return s.connected and not s.estopped and not bool(self._rig_status.get("busy"))

    @property
    def faults(self) -> list[dict[str, Any]]:
        """Faults the rig reported (e.g. a watchdog stop while the server was away)."""
        return list(self._faults)

    def estop(self, timeout_s: float = 0.5) -> EstopResult:
        self._estop_local = True
        sent = self._send({"type": "estop"})
        return EstopResult(False, "sent to the rig, not yet acknowledged" if sent
                           else "the rig is not connected")

    def reset(self) -> None:
        self._estop_local = False
        self._send({"type": "reset"})

    def close(self) -> None:
        self._closing.set()
        self._drop_connection("closing")
        self._thread.join(5)

    def run(self, spec: MotionSpec | ImpactSpec, sink: RunSink,
            should_abort: Callable[[], bool], speed_limit: SpeedLimit | None) -> RunOutcome:
        if not self._connected.is_set():
            return RunOutcome("failed", {}, f"the rig is not connected ({self._detail})")
        run_id = f"{time.time_ns()}"
        while not self._run_frames.empty():
            self._run_frames.get_nowait()
        self._active_run = run_id
        try:
            return self._run(spec, sink, should_abort, run_id)
        finally:
            self._active_run = None

    def _run(self, spec: MotionSpec | ImpactSpec, sink: RunSink,
             should_abort: Callable[[], bool], run_id: str) -> RunOutcome:
        if not self._send({"type": "start", "run_id": run_id,
                           "spec": spec.model_dump(mode="json")}):
            return RunOutcome("failed", {}, "could not send the experiment to the rig")
        channels = 0
        expected_seq = 0
        gaps: list[dict[str, Any]] = []
        stop_sent = False
        deadline = time.monotonic() + self.start_timeout_s
        started = False
        while True:
            if should_abort() and not stop_sent and started:
                stop_sent = self._send({"type": "stop", "run_id": run_id})
            try:
                msg = self._run_frames.get(timeout=0.05)
            except queue.Empty:
                if not started and time.monotonic() > deadline:
                    return RunOutcome("failed", {}, "the rig did not start the run in "
                                      f"{self.start_timeout_s:g} s")
                continue
            kind = msg["type"]
            if kind == "_connection_lost":
                return RunOutcome("failed", {}, f"connection to the rig lost mid-run: "
                                  f"{msg.get('reason')}; the samples received are kept", gaps)
            if msg.get("run_id") != run_id:
                continue
            if kind == "rejected":
                return RunOutcome("failed", {}, f"the rig refused the run: {msg.get('reason')}")
            if kind == "started":
                started = True
                channels = len(msg["channels"])
                sink.begin(tuple(msg["channels"]), float(msg["sample_rate_hz"]),
                           int(msg["expected_samples"]))
            elif kind == "samples":
                seq = int(msg["seq"])
                if seq != expected_seq:
                    gaps.append({"after_seq": expected_seq - 1, "missing_frames":
                                 seq - expected_seq, "at_sample": int(msg["start_index"])})
                    log.warning("run %s: samples frames %d..%d missing", run_id, expected_seq,
                                seq - 1)
                expected_seq = seq + 1
                sink.write(unpack_samples(msg["data"], int(msg["n"]), channels))
            elif kind == "progress":
                self._live = {k: float(v) for k, v in (msg.get("live") or {}).items()
                              if isinstance(v, int | float)}
                sink.progress(float(msg["fraction"]), self._live)
            elif kind == "finished":
                error = msg.get("error")
                if gaps:
                    note = f"{sum(g['missing_frames'] for g in gaps)} samples frame(s) lost"
                    error = f"{error}; {note}" if error else note
                return RunOutcome(str(msg["status"]), dict(msg.get("metrics") or {}), error,
                                  gaps)

    # -- connection --------------------------------------------------------------------
    def _send(self, message: dict[str, Any]) -> bool:
        writer = self._writer
        if writer is None:
            return False
        try:
            writer.send(message)
            return True
        except (OSError, ProtocolError) as exc:
            self._drop_connection(f"send failed: {exc}")
            return False

    def _drop_connection(self, reason: str) -> None:
        sock, self._sock, self._writer = self._sock, None, None
        was = self._connected.is_set()
        self._connected.clear()
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        if was:
            self._detail = f"disconnected: {reason}"
            log.warning("rig %s:%d disconnected: %s", self.host, self.port, reason)
            if self._active_run is not None:
                self._run_frames.put({**_LOST, "reason": reason})

    def _connection_loop(self) -> None:
        backoff = 0.1
        while not self._closing.is_set():
            try:
                self._connect()
                backoff = 0.1
                self._read_loop()
            except (OSError, ProtocolError, ConnectionError) as exc:
                if not self._closing.is_set():
                    self._detail = f"disconnected: {exc}"
                    log.info("rig %s:%d: %s (retrying in %.1f s)", self.host, self.port, exc,
                             backoff)
            self._drop_connection(self._detail.removeprefix("disconnected: "))
            self._closing.wait(backoff)
            backoff = min(self.max_backoff_s, backoff * 2)

    def _connect(self) -> None:
        sock = socket.create_connection((self.host, self.port), timeout=2.0)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        writer = FrameWriter(sock)
        writer.send({"type": "hello", "protocol": PROTOCOL_VERSION,
                     "client": f"vsl-lab/{vsl_lab.__version__}"})
        welcome = read_frame(sock)
        if welcome["type"] == "error":
            sock.close()
            raise ProtocolError(f"the rig refused the connection ({welcome.get('code')}): "
                                f"{welcome.get('message')}")
        if welcome["type"] != "welcome" or welcome.get("protocol") != PROTOCOL_VERSION:
            sock.close()
            raise ProtocolError(f"protocol version mismatch: the rig speaks "
                                f"{welcome.get('protocol')!r}, this server {PROTOCOL_VERSION}")
        lim = welcome.get("limits") or {}
        self.limits = RigLimits(float(lim.get("k_min_n_per_m", 140.0)),
                                float(lim.get("k_max_n_per_m", 3900.0)),
                                float(lim.get("max_impact_speed_m_s", 1.0)))
        for fault in welcome.get("faults") or []:
            log.warning("the rig reports a fault from before: %s", fault.get("message"))
            self._faults.append(fault)
        self._rig_status = dict(welcome.get("status") or {})
        sock.settimeout(HEARTBEAT_INTERVAL_S)
        self._sock, self._writer = sock, writer
        self._detail = f"connected to {welcome.get('rig_id')}"
        if self._faults:
            self._detail += f"; last fault: {self._faults[-1].get('message')}"
        self._connected.set()
        log.warning("connected to rig %s at %s:%d", welcome.get("rig_id"), self.host, self.port)

    def _read_loop(self) -> None:
        sock = self._sock
        assert sock is not None
        last_rx = last_tx = last_poll = time.monotonic()
        while not self._closing.is_set() and self._sock is sock:
            now = time.monotonic()
            if now - last_tx >= HEARTBEAT_INTERVAL_S:
                if not self._send({"type": "heartbeat", "t": time.time()}):
                    return
                last_tx = now
            if self._rig_status.get("busy") and self._active_run is None and \
                    now - last_poll > 0.2:  # still stopping a run of a previous connection
                self._send({"type": "status_request"})
                last_poll = now
            if now - last_rx > self.silence_s:
                raise ConnectionError(f"the rig was silent for {now - last_rx:.2f} s")
            try:
                msg = read_frame(sock)
            except TimeoutError:
                continue
            last_rx = time.monotonic()
            kind = msg["type"]
            if kind == "heartbeat":
                continue
            if kind == "status":
                self._rig_status = {k: v for k, v in msg.items() if k != "type"}
            elif kind == "error":
                log.warning("rig error (%s): %s", msg.get("code"), msg.get("message"))
                self._detail = f"rig error: {msg.get('message')}"
            elif kind == "fault":
                self._faults.append(msg)
            else:
                if kind == "finished":
                    self._send({"type": "status_request"})
                self._run_frames.put(msg)
