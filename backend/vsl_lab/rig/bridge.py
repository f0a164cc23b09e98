"""The bridged rig: the server's side of the rig protocol, with reconnects and fault handling.

A background thread keeps one authenticated connection to the rig (``bridge://host:port``,
the shared secret of ``vsl_lab.rig.auth``): handshake, then frames in, heartbeats out every
20 ms. A rig silent for ``silence_s`` is treated as gone; the connection is closed and
re-opened with exponential backoff. A run whose connection is lost, that overruns its
deadline, that makes no progress, or whose stop the rig does not confirm ends ``failed`` with
the reason and keeps the samples received; in the last three cases the link is dropped (a
device's watchdog then stops the arm) and re-established. The queue starts nothing until the
rig reports itself connected, idle and not e-stopped again.
"""

from __future__ import annotations

import itertools
import logging
import math
import queue
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import vsl_lab
from vsl_lab.rig.auth import HANDSHAKE_TIMEOUT_S, client_handshake, load_secret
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
    FrameReader,
    FrameWriter,
    ProtocolError,
    prepare_socket,
)
from vsl_lab.rig.run_stream import RunStream
from vsl_lab.settings import Settings, parse_bridge_url
from vsl_lab.specs import ImpactSpec, MotionSpec

log = logging.getLogger("vsl_lab.bridge")
_LOST = {"type": "_connection_lost"}


def bridged_rig_from_settings(settings: Settings) -> BridgedRig:
    """The rig of ``VSL_LAB_RIG=bridge://…`` with the shared secret and timeouts configured.

    Raises ``ValueError`` (with what to set) when no usable secret is configured.
    """
    host, port = parse_bridge_url(settings.rig)
    value = settings.rig_secret.get_secret_value() if settings.rig_secret else None
    secret = load_secret(value, settings.rig_secret_file)
    return BridgedRig(host, port, secret, progress_timeout_s=settings.rig_progress_timeout_s,
                      stop_timeout_s=settings.rig_stop_timeout_s)


class BridgedRig(Rig):
    """A rig reached over TCP; see docs/rig-protocol.md."""

    def __init__(self, host: str, port: int, secret: bytes, *, silence_s: float = 1.0,
                 start_timeout_s: float = 10.0, max_backoff_s: float = 2.0,
                 progress_timeout_s: float = 5.0, stop_timeout_s: float = 10.0,
                 deadline_factor: float = 1.5, deadline_margin_s: float = 10.0) -> None:
        self.host, self.port = host, port
        self._secret = secret
        self.silence_s, self.start_timeout_s, self.max_backoff_s = (silence_s, start_timeout_s,
                                                                    max_backoff_s)
        self.progress_timeout_s, self.stop_timeout_s = progress_timeout_s, stop_timeout_s
        self.deadline_factor, self.deadline_margin_s = deadline_factor, deadline_margin_s
        self.limits = RigLimits()
        self.realtime_speed = 1.0
        """Device seconds per wall second, as the rig reports it in ``welcome``."""
        self._writer: FrameWriter | None = None
        self._sock: socket.socket | None = None
        self._reader: FrameReader | None = None
        self._connected = threading.Event()
        self._closing = threading.Event()
        self._run_frames: queue.Queue[dict[str, Any]] = queue.Queue()
        self._active_run: str | None = None
        self._rig_status: dict[str, Any] = {}
        self._detail = "not connected yet"
        self._faults: list[dict[str, Any]] = []
        self._live: dict[str, float] = {}
        self._estop_local = False
        self._estop_ids = itertools.count(1)
        self._estop_waiters: dict[int, threading.Event] = {}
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
        """Send ``estop {id}`` and wait for the rig's ``estopped {id}`` (torque off, run ended).

        Unconfirmed in time, the link is dropped as well: a device's watchdog then stops it.
        """
        self._estop_local = True
        t0 = time.monotonic()
        estop_id = next(self._estop_ids)
        acked = self._estop_waiters[estop_id] = threading.Event()
        try:
            if not self._send({"type": "estop", "id": estop_id}):
                return EstopResult(False, f"the rig did not confirm the e-stop: it is not "
                                          f"connected ({self._detail}); use the hardware stop")
            if acked.wait(timeout_s):
                return EstopResult(True, f"the rig confirmed the e-stop (torque off) in "
                                         f"{1000 * (time.monotonic() - t0):.0f} ms")
            self._drop_connection("the rig did not confirm an e-stop")
            return EstopResult(False, f"the rig did not confirm the e-stop within "
                                      f"{1000 * timeout_s:.0f} ms; use the hardware stop")
        finally:
            self._estop_waiters.pop(estop_id, None)

    def reset(self) -> None:
        self._estop_local = False
        self._send({"type": "reset"})

    def close(self) -> None:
        self._closing.set()
        self._drop_connection("closing")
        self._thread.join(5)

    def run(self, spec: MotionSpec | ImpactSpec, sink: RunSink,
            should_abort: Callable[[], bool], speed_limit: SpeedLimit | None) -> RunOutcome:
        if speed_limit is None:
            return RunOutcome("failed", {}, "no speed limit was given; nothing was sent to the "
                                            "rig (it does not start without one)")
        if not self._connected.is_set():
            return RunOutcome("failed", {}, f"the rig is not connected ({self._detail})")
        run_id = f"{time.time_ns()}"
        while not self._run_frames.empty():
            self._run_frames.get_nowait()
        self._active_run = run_id
        try:
            if not self._send({"type": "start", "run_id": run_id,
                               "spec": spec.model_dump(mode="json"),
                               "speed_limit": {"hub_rad_s": speed_limit.hub_rad_s,
                                               "margin": speed_limit.margin}}):
                return RunOutcome("failed", {}, "could not send the experiment to the rig")
            stream = RunStream(run_id, sink, self._set_live, realtime_speed=self.realtime_speed,
                               progress_timeout_s=self.progress_timeout_s,
                               stop_timeout_s=self.stop_timeout_s,
                               deadline_factor=self.deadline_factor,
                               deadline_margin_s=self.deadline_margin_s)
            return self._follow(stream, should_abort)
        finally:
            self._active_run = None

    def _follow(self, stream: RunStream, should_abort: Callable[[], bool]) -> RunOutcome:
        """Feed the run's frames to ``stream`` until it ends, enforcing the time bounds."""
        start_by = time.monotonic() + self.start_timeout_s
        while True:
            now = time.monotonic()
            if should_abort() and stream.started and stream.stop_sent_at is None and \
                    self._send({"type": "stop", "run_id": stream.run_id}):
                stream.stop_sent_at = now
            if not stream.started and now > start_by:
                return RunOutcome("failed", {}, "the rig did not start the run in "
                                  f"{self.start_timeout_s:g} s")
            overdue = stream.overdue(now)
            if overdue is not None:
                return self._give_up(stream, overdue)
            try:
                msg = self._run_frames.get(timeout=0.05)
            except queue.Empty:
                continue
            if msg["type"] == "_connection_lost":
                return RunOutcome("failed", {}, f"connection to the rig lost mid-run: "
                                  f"{msg.get('reason')}; the samples received are kept",
                                  stream.gaps)
            try:
                outcome = stream.feed(msg)
            except (ProtocolError, KeyError, TypeError, ValueError) as exc:
                return self._give_up(stream, f"a malformed {msg['type']!r} frame from the "
                                             f"rig ({exc})")
            except OSError as exc:  # the lab cannot store the samples: stop the arm too
                return self._give_up(stream, f"the lab could not store the run's samples "
                                             f"({exc}); the rig was told to stop")
            if outcome is not None:
                return outcome

    def _give_up(self, stream: RunStream, reason: str) -> RunOutcome:
        log.error("run %s: %s; dropping the link to the rig", stream.run_id, reason)
        self._send({"type": "stop", "run_id": stream.run_id})
        self._active_run = None  # this run has ended: no "connection lost" for it
        self._drop_connection(f"run {stream.run_id}: {reason}")
        return RunOutcome("failed", {}, f"{reason}; the link to the rig was dropped and is "
                                        f"re-established; the samples received are kept",
                          stream.gaps)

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
            except Exception as exc:  # whatever the rig sends, this thread lives on
                if not self._closing.is_set():
                    if not isinstance(exc, OSError | ProtocolError):
                        exc = ProtocolError(f"malformed frame from the rig: "
                                            f"{type(exc).__name__}: {exc}")
                    self._detail = f"disconnected: {exc}"
                    log.info("rig %s:%d: %s (retrying in %.1f s)", self.host, self.port, exc,
                             backoff)
            finally:
                if self._reader is not None:
                    self._reader.close()
                    self._reader = None
            self._drop_connection(self._detail.removeprefix("disconnected: "))
            self._closing.wait(backoff)
            backoff = min(self.max_backoff_s, backoff * 2)

    def _connect(self) -> None:
        sock = socket.create_connection((self.host, self.port), timeout=HANDSHAKE_TIMEOUT_S)
        prepare_socket(sock)
        reader, writer = FrameReader(sock), FrameWriter(sock)
        self._reader = reader
        try:
            welcome = client_handshake(reader, writer, self._secret,
                                       f"vsl-lab/{vsl_lab.__version__}")
        except BaseException:
            sock.close()
            raise
        lim = welcome.get("limits") or {}
        self.limits = RigLimits(float(lim.get("k_min_n_per_m", 140.0)),
                                float(lim.get("k_max_n_per_m", 3900.0)),
                                float(lim.get("max_impact_speed_m_s", 1.0)))
        speed = welcome.get("realtime_speed", 1.0)
        self.realtime_speed = float(speed) if isinstance(speed, int | float) and \
            math.isfinite(speed) and speed > 0 else 1.0
        for fault in welcome.get("faults") or []:
            log.warning("the rig reports a fault from before: %s", fault.get("message"))
            self._faults.append(fault)
        self._rig_status = dict(welcome.get("status") or {})
        self._sock, self._writer = sock, writer
        self._detail = f"connected to {welcome.get('rig_id')}"
        if self._faults:
            self._detail += f"; last fault: {self._faults[-1].get('message')}"
        self._connected.set()
        log.warning("connected to rig %s at %s:%d", welcome.get("rig_id"), self.host, self.port)

    def _read_loop(self) -> None:
        sock, reader = self._sock, self._reader
        assert sock is not None and reader is not None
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
            msg = reader.read(max(0.0, last_tx + HEARTBEAT_INTERVAL_S - time.monotonic()))
            if msg is None:
                continue
            last_rx = time.monotonic()
            kind = msg["type"]
            if kind == "heartbeat":
                continue
            if kind == "status":
                self._rig_status = {k: v for k, v in msg.items() if k != "type"}
            elif kind == "estopped":
                ack_id = msg.get("id")
                acked = self._estop_waiters.get(ack_id) if isinstance(ack_id, int) and \
                    not isinstance(ack_id, bool) else None
                if acked is not None:
                    acked.set()
            elif kind == "error":
                log.warning("rig error (%s): %s", msg.get("code"), msg.get("message"))
                self._detail = f"rig error: {msg.get('message')}"
            elif kind == "fault":
                self._faults.append(msg)
            else:
                if kind == "finished":
                    self._send({"type": "status_request"})
                self._run_frames.put(msg)

    def _set_live(self, live: dict[str, float]) -> None:
        self._live = live
