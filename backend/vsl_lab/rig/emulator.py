"""The rig emulator: the device side of the bridge, as the real rig would behave.

It runs each experiment with the ``vsl`` controller and plant at 2 kHz, paced in real time (× a
speed factor for tests), streams the samples, enforces its own limits, and stops the arm safely
(a jerk-limited stop, then torque off) when the controlling client's heartbeats stop for longer
than the watchdog timeout or its connection drops. The fault is reported to the next client.
One client has control at a time; a second one is refused.
"""

from __future__ import annotations

import argparse
import logging
import socket
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import TypeAdapter, ValidationError

from vsl.params import RigParams
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits, RunOutcome, RunSink, SpeedLimit
from vsl_lab.rig.protocol import (
    HEARTBEAT_INTERVAL_S,
    PROTOCOL_VERSION,
    FrameWriter,
    ProtocolError,
    pack_samples,
    read_frame,
)
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.specs import ExperimentSpec, ImpactSpec, MotionSpec, to_core

log = logging.getLogger("vsl_lab.rig_emulator")
SPEC = TypeAdapter(ExperimentSpec)
HANDSHAKE_TIMEOUT_S = 2.0


class _StreamSink(RunSink):
    """Sends a run's samples and progress as frames; a broken connection stops the sending."""

    def __init__(self, send: Callable[[dict[str, Any]], None], run_id: str,
                 drop_every: int = 0) -> None:
        self.send, self.run_id, self.drop_every = send, run_id, drop_every
        self.seq = 0
        self.n = 0

    def begin(self, channels: tuple[str, ...], sample_rate_hz: float,
              expected_samples: int) -> None:
        self.send({"type": "started", "run_id": self.run_id, "channels": list(channels),
                   "sample_rate_hz": sample_rate_hz, "expected_samples": expected_samples})

    def write(self, samples: np.ndarray) -> None:
        seq, start = self.seq, self.n
        self.seq += 1
        self.n += samples.shape[0]
        if self.drop_every and seq % self.drop_every == self.drop_every - 1:
            return  # fault injection: this frame is lost
        self.send({"type": "samples", "run_id": self.run_id, "seq": seq, "start_index": start,
                   "n": int(samples.shape[0]), "data": pack_samples(samples),
                   "t_s": time.time()})

    def progress(self, fraction: float, live: dict[str, float]) -> None:
        self.send({"type": "progress", "run_id": self.run_id, "fraction": fraction,
                   "live": live})


class RigEmulator:
    """A TCP server speaking the rig protocol on ``host:port``."""

    def __init__(self, host: str = "127.0.0.1", port: int = 7700, speed: float = 1.0,
                 watchdog_s: float = 0.2, limits: RigLimits | None = None,
                 v_max_rad_s: float = 2.0, drop_every: int = 0) -> None:
        self.host, self.port, self.speed, self.watchdog_s = host, port, speed, watchdog_s
        self.limits = limits or RigLimits()
        self.v_max_rad_s = v_max_rad_s
        self.drop_every = drop_every
        self.rig_id = f"vsl-emulator-{uuid.uuid4().hex[:8]}"
        self.sim = SimulatedRig(RigParams(), chunk_seconds=0.05, realtime_speed=speed)
        self._control_lock = threading.Lock()
        self._client: socket.socket | None = None
        self._faults: list[dict[str, Any]] = []
        self._run_thread: threading.Thread | None = None
        self._abort = threading.Event()
        self._abort_reason = ""
        self._last_rx = time.monotonic()
        self._speed_limit = SpeedLimit(v_max_rad_s)
        """Until the protocol carries the lab's limit, the rig's own v_max is supervised."""
        self._server: socket.socket | None = None
        self._stopping = threading.Event()

    # -- serving -----------------------------------------------------------------------
    def serve_forever(self) -> None:
        self._server = socket.create_server((self.host, self.port), reuse_port=False)
        self.port = self._server.getsockname()[1]
        log.warning("rig emulator %s listening on %s:%d (speed ×%g, watchdog %d ms)",
                    self.rig_id, self.host, self.port, self.speed, self.watchdog_s * 1000)
        while not self._stopping.is_set():
            try:
                conn, addr = self._server.accept()
            except OSError:
                break
            threading.Thread(target=self._serve_client, args=(conn, addr), daemon=True).start()

    def shutdown(self) -> None:
        self._stopping.set()
        if self._server is not None:
            self._server.close()

    def _serve_client(self, conn: socket.socket, addr: Any) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        writer = FrameWriter(conn)
        if not self._control_lock.acquire(blocking=False):
            log.warning("refused %s: another client has control", addr)
            self._try_send(writer, {"type": "error", "code": "busy",
                                    "message": "another client has control of this rig"})
            conn.close()
            return
        try:
            self._session(conn, writer, addr)
        finally:
            self._client = None
            self._control_lock.release()
            conn.close()

    def _session(self, conn: socket.socket, writer: FrameWriter, addr: Any) -> None:
        conn.settimeout(HANDSHAKE_TIMEOUT_S)
        try:
            hello = read_frame(conn)
        except (ProtocolError, ConnectionError, OSError) as exc:
            log.warning("handshake with %s failed: %s", addr, exc)
            self._try_send(writer, {"type": "error", "code": "protocol", "message": str(exc)})
            return
        if hello.get("type") != "hello" or hello.get("protocol") != PROTOCOL_VERSION:
            log.warning("refused %s: protocol %r, this rig speaks %d", addr,
                        hello.get("protocol"), PROTOCOL_VERSION)
            self._try_send(writer, {"type": "error", "code": "version", "message":
                                    f"this rig speaks protocol {PROTOCOL_VERSION}, "
                                    f"got {hello.get('protocol')!r}"})
            return
        faults, self._faults = self._faults, []
        writer.send({"type": "welcome", "protocol": PROTOCOL_VERSION, "rig_id": self.rig_id,
                     "limits": {"k_min_n_per_m": self.limits.k_min_n_per_m,
                                "k_max_n_per_m": self.limits.k_max_n_per_m,
                                "v_max_rad_s": self.v_max_rad_s,
                                "max_impact_speed_m_s": self.limits.max_impact_speed_m_s},
                     "control_rate_hz": 2000.0, "heartbeat_s": HEARTBEAT_INTERVAL_S,
                     "watchdog_s": self.watchdog_s, "faults": faults, "status": self._status()})
        self._client = conn
        self._last_rx = time.monotonic()
        conn.settimeout(HEARTBEAT_INTERVAL_S)
        last_tx = 0.0
        try:
            while not self._stopping.is_set():
                now = time.monotonic()
                if now - last_tx >= HEARTBEAT_INTERVAL_S:
                    writer.send({"type": "heartbeat", "t": time.time()})
                    last_tx = now
                if self._running() and now - self._last_rx > self.watchdog_s:
                    self._watchdog(f"watchdog: no heartbeat for "
                                   f"{1000 * (now - self._last_rx):.0f} ms")
                try:
                    message = read_frame(conn)
                except TimeoutError:
                    continue
                self._last_rx = time.monotonic()
                self._handle(message, writer)
        except (ProtocolError, ConnectionError, OSError) as exc:
            log.warning("connection to %s ended: %s", addr, exc)
            if isinstance(exc, ProtocolError):
                self._try_send(writer, {"type": "error", "code": "protocol", "message": str(exc)})
            if self._running():
                self._watchdog(f"watchdog: connection lost ({exc})")

    # -- commands ----------------------------------------------------------------------
    def _handle(self, message: dict[str, Any], writer: FrameWriter) -> None:
        kind = message["type"]
        if kind == "heartbeat":
            return
        if kind == "status_request":
            writer.send({"type": "status", **self._status()})
        elif kind == "start":
            self._start(message, writer)
        elif kind == "stop":
            self._abort_reason = "aborted: stop requested"
            self._abort.set()
        elif kind == "estop":
            self.sim.estop()
            log.warning("e-stop")
            writer.send({"type": "status", **self._status()})
        elif kind == "reset":
            self.sim.reset()
            writer.send({"type": "status", **self._status()})
        elif kind == "configure":
            self._configure(message, writer)
        else:
            writer.send({"type": "error", "code": "unexpected",
                         "message": f"a client does not send {kind!r}"})

    def _check(self, spec: MotionSpec | ImpactSpec) -> str | None:
        lim = self.limits
        for name in ("k_min_n_per_m", "k_max_n_per_m", "k_constant_n_per_m"):
            value = getattr(spec, name, None)
            if value is not None and not lim.k_min_n_per_m <= value <= lim.k_max_n_per_m:
                return (f"{name} = {value:g} N/m is outside this rig's range "
                        f"[{lim.k_min_n_per_m:g}, {lim.k_max_n_per_m:g}]")
        if isinstance(spec, MotionSpec) and spec.v_max_rad_s > self.v_max_rad_s:
            return (f"v_max_rad_s = {spec.v_max_rad_s:g} exceeds this rig's limit "
                    f"{self.v_max_rad_s:g} rad/s")
        if isinstance(spec, ImpactSpec) and spec.impact_speed_m_s > lim.max_impact_speed_m_s:
            return f"impact_speed_m_s = {spec.impact_speed_m_s:g} exceeds this rig's limit"
        try:
            to_core(spec)
        except Invalid as exc:
            return exc.message
        return None

    def _start(self, message: dict[str, Any], writer: FrameWriter) -> None:
        run_id = str(message.get("run_id", ""))
        try:
            spec = SPEC.validate_python(message.get("spec"))
        except ValidationError as exc:
            writer.send({"type": "rejected", "run_id": run_id,
                         "reason": f"invalid spec: {exc.errors()[0]['msg']}"})
            return
        reason = self._check(spec)
        if reason is None and self._running():
            reason = "the rig is busy with another run"
        if reason is None and self.sim.status().estopped:
            reason = "the rig is e-stopped; reset it first"
        if reason is not None:
            log.warning("rejected run %s: %s", run_id, reason)
            writer.send({"type": "rejected", "run_id": run_id, "reason": reason})
            return
        self._abort.clear()
        self._abort_reason = ""
        spec = spec.model_copy(update={"realtime": True})
        self._run_thread = threading.Thread(target=self._run, args=(spec, run_id, writer),
                                            daemon=True)
        self._run_thread.start()

    def _run(self, spec: MotionSpec | ImpactSpec, run_id: str, writer: FrameWriter) -> None:
        def send(message: dict[str, Any]) -> None:
            self._try_send(writer, message)

        try:
            outcome = self.sim.run(spec, _StreamSink(send, run_id, self.drop_every),
                                   self._abort.is_set, self._speed_limit)
        except Exception as exc:  # report, never die
            log.exception("run %s failed", run_id)
            outcome = RunOutcome("failed", {}, f"{type(exc).__name__}: {exc}")
        if outcome.status == "aborted" and self._abort_reason:
            outcome.error = self._abort_reason
        if self._abort_reason.startswith("watchdog"):
            self._faults.append({"code": "watchdog", "message": self._abort_reason,
                                 "run_id": run_id, "t": time.time()})
            log.warning("run %s stopped safely: %s (jerk-limited stop, then torque off)",
                        run_id, self._abort_reason)
        send({"type": "finished", "run_id": run_id, "status": outcome.status,
              "metrics": outcome.metrics, "error": outcome.error})

    def _configure(self, message: dict[str, Any], writer: FrameWriter) -> None:
        k = message.get("k_link_n_per_m")
        lim = self.limits
        if not isinstance(k, int | float) or not lim.k_min_n_per_m <= k <= lim.k_max_n_per_m:
            writer.send({"type": "error", "code": "limits", "message":
                         f"k_link_n_per_m must be within [{lim.k_min_n_per_m:g}, "
                         f"{lim.k_max_n_per_m:g}] N/m, got {k!r}"})
            return
        if self._running():
            writer.send({"type": "error", "code": "busy", "message": "a run is active"})
            return
        self.sim.set_rest_stiffness(float(k))
        writer.send({"type": "configured", "k_link_n_per_m": float(k)})

    # -- helpers -----------------------------------------------------------------------
    def _running(self) -> bool:
        return self._run_thread is not None and self._run_thread.is_alive()

    def _watchdog(self, reason: str) -> None:
        if not self._abort.is_set():
            log.warning("%s: stopping the arm", reason)
            self._abort_reason = reason
            self._abort.set()

    def _status(self) -> dict[str, Any]:
        s = self.sim.status()
        return {"busy": self._running(), "estopped": s.estopped, "safe": not self._running(),
                "k_link_n_per_m": s.k_link_n_per_m, "pressure_pa": s.pressure_pa,
                "faults": len(self._faults)}

    @staticmethod
    def _try_send(writer: FrameWriter, message: dict[str, Any]) -> None:
        try:
            writer.send(message)
        except (OSError, ProtocolError):
            pass


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="vsl-lab rig-emulator",
                                description="The device side of the rig bridge, emulated.")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=7700)
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--watchdog-ms", type=float, default=200.0,
                   help="stop the arm when the client is silent this long")
    p.add_argument("--v-max-rad-s", type=float, default=2.0, help="this rig's own speed limit")
    p.add_argument("--drop-every", type=int, default=0,
                   help="fault injection: lose every N-th samples frame")
    args = p.parse_args(argv)
    if args.speed <= 0 or args.watchdog_ms <= 0:
        p.error("--speed and --watchdog-ms must be > 0")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    RigEmulator(args.host, args.port, args.speed, args.watchdog_ms / 1000,
                v_max_rad_s=args.v_max_rad_s, drop_every=args.drop_every).serve_forever()
    return 0
