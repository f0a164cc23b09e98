"""The rig emulator: the device side of the bridge, as the real rig would behave.

It runs each experiment with the ``vsl`` controller and plant at 2 kHz, paced in real time (× a
speed factor for tests), streams the samples, enforces its own limits and the lab's speed
limit, and stops the arm safely (a jerk-limited stop, then torque off) when the controlling
client's heartbeats stop for longer than the watchdog timeout or its connection drops. The
fault is reported to the next client. Only a client that proves it knows the shared secret
(``vsl_lab.rig.auth``) gets control; one client has control at a time.
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import threading
import time
import uuid
from dataclasses import replace
from typing import Any

from pydantic import TypeAdapter, ValidationError

from vsl import InvalidParameter
from vsl.params import RigParams
from vsl.safety import SafetyModel
from vsl.sensors import SensorNoise
from vsl.twin import RigModel
from vsl_lab.rig.auth import (
    HANDSHAKE_TIMEOUT_S,
    SECRET_ENV,
    SECRET_FILE_ENV,
    Refused,
    check_hello,
    device_proof,
    load_secret,
    send_challenge,
)
from vsl_lab.rig.base import RigLimits, RunOutcome, SpeedLimit
from vsl_lab.rig.device import StreamSink, check_limits, estop_id, finite, parse_speed_limit
from vsl_lab.rig.protocol import (
    HEARTBEAT_INTERVAL_S,
    PROTOCOL_VERSION,
    FrameReader,
    FrameWriter,
    ProtocolError,
    prepare_socket,
)
from vsl_lab.rig.simulated import SimulatedRig
from vsl_lab.specs import ExperimentSpec, ImpactSpec, MotionSpec

log = logging.getLogger("vsl_lab.rig_emulator")
DEVICE_MAX_MARGIN = 0.1
"""The largest speed margin this device supervises with, whatever a client asks for [-]."""
IMPACT_SPEED_ALLOWANCE = 0.05
"""As the lab's: an impact approach may exceed its planned cruise speed by this fraction."""
SPEC = TypeAdapter(ExperimentSpec)
MAX_PENDING_HANDSHAKES = 16
"""Connections still in the handshake; beyond this the oldest one is closed [-]."""
CLIENT_SILENCE_S = 1.0
"""An authenticated client silent this long loses control (its connection is closed) [s]."""
ESTOP_STOP_WAIT_S = 1.0
"""How long the device waits for the run to end after torque off before it reports a fault."""


class RigEmulator:
    """A TCP server speaking the rig protocol on ``host:port``, authenticating with ``secret``."""

    def __init__(self, host: str = "127.0.0.1", port: int = 7700, *, secret: bytes,
                 speed: float = 1.0, watchdog_s: float = 0.2, limits: RigLimits | None = None,
                 v_max_rad_s: float = 2.0, drop_every: int = 0,
                 client_silence_s: float = CLIENT_SILENCE_S, hic_max: float = 0.01,
                 max_margin: float = DEVICE_MAX_MARGIN, truth: RigModel | None = None) -> None:
        if not secret:
            raise ValueError("the rig emulator needs a shared secret")
        self.host, self.port, self.speed, self.watchdog_s = host, port, speed, watchdog_s
        self._secret = secret
        self.limits = limits or RigLimits()
        self.v_max_rad_s = v_max_rad_s
        self.hic_max, self.max_margin = hic_max, max_margin
        """The device's own HIC_max and margin: whatever limit a client sends, a motion is
        supervised at no more than eq. (62) for this HIC_max at this rig's K_min (an impact test
        at its planned speed, ≤ this rig's own impact speed limit), with at most this margin."""
        self.drop_every = drop_every
        self.client_silence_s = max(client_silence_s, watchdog_s)
        self.rig_id = f"vsl-emulator-{uuid.uuid4().hex[:8]}"
        self.sim = SimulatedRig(RigParams(), chunk_seconds=0.05, realtime_speed=speed,
                                model=truth)
        """``truth``: the rig this device really is (hidden from the lab: it only sees what
        the sensors record); its controller is built on the nominal ``RigParams()``."""
        self._control_lock = threading.Lock()
        self._pending: dict[int, socket.socket] = {}
        self._pending_lock = threading.Lock()
        self._faults: list[dict[str, Any]] = []
        self._run_thread: threading.Thread | None = None
        self._abort = threading.Event()
        self._abort_reason = ""
        self._last_rx = time.monotonic()
        self._server: socket.socket | None = None
        self._stopping = threading.Event()

    # -- serving -----------------------------------------------------------------------
    def serve_forever(self) -> None:
        self._server = socket.create_server((self.host, self.port), reuse_port=False)
        self.port = self._server.getsockname()[1]
        log.warning("rig emulator %s listening on %s:%d (speed ×%g, watchdog %d ms, "
                    "shared-secret authentication)", self.rig_id, self.host, self.port,
                    self.speed, self.watchdog_s * 1000)
        while not self._stopping.is_set():
            try:
                conn, addr = self._server.accept()
            except OSError:
                break
            self._add_pending(conn)
            threading.Thread(target=self._serve_client, args=(conn, addr), daemon=True).start()

    def shutdown(self) -> None:
        self._stopping.set()
        if self._server is not None:
            self._server.close()

    def _add_pending(self, conn: socket.socket) -> None:
        """Bound the connections in the handshake: a flood of silent ones evicts its oldest."""
        with self._pending_lock:
            while len(self._pending) >= MAX_PENDING_HANDSHAKES:
                _shutdown(self._pending.pop(next(iter(self._pending))))
            self._pending[id(conn)] = conn

    def _serve_client(self, conn: socket.socket, addr: Any) -> None:
        prepare_socket(conn)
        writer, reader = FrameWriter(conn), FrameReader(conn)
        try:
            client_nonce, device_nonce = self._authenticate(reader, writer, addr)
        except (Refused, ProtocolError, ConnectionError, OSError) as exc:
            code = exc.code if isinstance(exc, Refused) else "protocol"
            quiet = isinstance(exc, ConnectionError) and reader.pending_bytes == 0
            (log.info if quiet else log.warning)("refused %s (%s): %s", addr, code, exc)
            self._try_send(writer, {"type": "error", "code": code, "message": str(exc)})
            self._end(conn, reader)
            return
        finally:
            with self._pending_lock:
                self._pending.pop(id(conn), None)
        if not self._control_lock.acquire(blocking=False):
            log.warning("refused %s: another client has control", addr)
            self._try_send(writer, {"type": "error", "code": "busy",
                                    "message": "another client has control of this rig"})
            self._end(conn, reader)
            return
        try:
            self._session(reader, writer, addr, device_nonce, client_nonce)
        finally:
            self._control_lock.release()
            self._end(conn, reader)

    def _authenticate(self, reader: FrameReader, writer: FrameWriter,
                      addr: Any) -> tuple[bytes, bytes]:
        deadline = time.monotonic() + HANDSHAKE_TIMEOUT_S
        device_nonce = send_challenge(writer)
        hello, client_nonce = check_hello(reader, self._secret, device_nonce, deadline)
        log.info("authenticated %s (%s)", addr, str(hello.get("client"))[:64])
        return client_nonce, device_nonce

    def _session(self, reader: FrameReader, writer: FrameWriter, addr: Any,
                 device_nonce: bytes, client_nonce: bytes) -> None:
        faults, self._faults = self._faults, []
        writer.send({"type": "welcome", "protocol": PROTOCOL_VERSION, "rig_id": self.rig_id,
                     "proof": device_proof(self._secret, device_nonce, client_nonce),
                     "limits": {"k_min_n_per_m": self.limits.k_min_n_per_m,
                                "k_max_n_per_m": self.limits.k_max_n_per_m,
                                "v_max_rad_s": self.v_max_rad_s,
                                "max_impact_speed_m_s": self.limits.max_impact_speed_m_s},
                     "control_rate_hz": 2000.0, "heartbeat_s": HEARTBEAT_INTERVAL_S,
                     "watchdog_s": self.watchdog_s, "realtime_speed": self.speed,
                     "faults": faults, "status": self._status()})
        self._last_rx = time.monotonic()
        last_tx = 0.0
        try:
            while not self._stopping.is_set():
                now = time.monotonic()
                if now - last_tx >= HEARTBEAT_INTERVAL_S:
                    writer.send({"type": "heartbeat", "t": time.time()})
                    last_tx = now
                silent = now - self._last_rx
                if self._running() and silent > self.watchdog_s:
                    self._watchdog(f"watchdog: no heartbeat for {1000 * silent:.0f} ms")
                if silent > self.client_silence_s:
                    raise ConnectionError(f"the client was silent for {silent:.2f} s")
                message = reader.read(max(0.0, last_tx + HEARTBEAT_INTERVAL_S -
                                          time.monotonic()))
                if message is None:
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
            log.warning("e-stop")
            result = self.sim.estop()
            threading.Thread(target=self._acknowledge_estop, daemon=True,
                             args=(estop_id(message.get("id")), result.confirmed,
                                   result.detail, writer)).start()
        elif kind == "reset":
            self.sim.reset()
            writer.send({"type": "status", **self._status()})
        elif kind == "configure":
            self._configure(message, writer)
        else:
            writer.send({"type": "error", "code": "unexpected",
                         "message": f"a client does not send {kind!r}"})

    def _acknowledge_estop(self, ack_id: str | int | None, confirmed: bool, detail: str,
                           writer: FrameWriter) -> None:
        """``estopped`` only once the torque is off and the run has ended."""
        run = self._run_thread
        if run is not None:
            run.join(ESTOP_STOP_WAIT_S)
        if not confirmed or self._running():
            message = f"e-stop not confirmed: {detail or 'the run did not end'}"
            log.error(message)
            self._try_send(writer, {"type": "fault", "code": "estop", "message": message,
                                    "t": time.time()})
            return
        self._try_send(writer, {"type": "estopped", "id": ack_id, "torque_off": True,
                                "detail": detail})
        self._try_send(writer, {"type": "status", **self._status()})

    def _own_cap_rad_s(self, spec: MotionSpec | ImpactSpec) -> float:
        """The fastest this device lets ``spec`` move, whatever the client says [rad/s]."""
        if isinstance(spec, ImpactSpec):
            radius = self.sim.params.total_length_m
            return min(spec.impact_speed_m_s, self.limits.max_impact_speed_m_s) / radius * (
                1 + IMPACT_SPEED_ALLOWANCE)
        own = SafetyModel().velocity_limit_rad_s(self.hic_max, self.limits.k_min_n_per_m)
        return min(self.v_max_rad_s, own)

    def _start(self, message: dict[str, Any], writer: FrameWriter) -> None:
        run_id = str(message.get("run_id", ""))[:64]
        try:
            spec = SPEC.validate_python(message.get("spec"))
        except ValidationError as exc:
            writer.send({"type": "rejected", "run_id": run_id,
                         "reason": f"invalid spec: {exc.errors()[0]['msg']}"})
            return
        limit = parse_speed_limit(message.get("speed_limit"), self._own_cap_rad_s(spec))
        if isinstance(limit, SpeedLimit):
            limit = SpeedLimit(limit.hub_rad_s, min(limit.margin, self.max_margin))
        reason = limit if isinstance(limit, str) else check_limits(spec, self.limits,
                                                                    self.v_max_rad_s)
        if reason is None and self._running():
            reason = "the rig is busy with another run"
        if reason is None and self.sim.status().estopped:
            reason = "the rig is e-stopped; reset it first"
        if reason is not None or isinstance(limit, str):
            log.warning("rejected run %s: %s", run_id, reason)
            writer.send({"type": "rejected", "run_id": run_id, "reason": reason})
            return
        self._abort.clear()
        self._abort_reason = ""
        spec = spec.model_copy(update={"realtime": True})
        self._run_thread = threading.Thread(target=self._run, daemon=True,
                                            args=(spec, run_id, limit, writer))
        self._run_thread.start()

    def _run(self, spec: MotionSpec | ImpactSpec, run_id: str, limit: SpeedLimit,
             writer: FrameWriter) -> None:
        def send(message: dict[str, Any]) -> None:
            self._try_send(writer, message)

        sink = StreamSink(send, run_id, self.drop_every)
        try:
            outcome = self.sim.run(spec, sink, self._abort.is_set, limit)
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
              "metrics": outcome.metrics, "error": outcome.error, "n_frames": sink.seq,
              "n_samples": sink.n})

    def _configure(self, message: dict[str, Any], writer: FrameWriter) -> None:
        k = message.get("k_link_n_per_m")
        lim = self.limits
        if not finite(k) or not lim.k_min_n_per_m <= k <= lim.k_max_n_per_m:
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

    @staticmethod
    def _end(conn: socket.socket, reader: FrameReader) -> None:
        reader.close()
        _shutdown(conn)
        conn.close()


def _shutdown(conn: socket.socket) -> None:
    try:
        conn.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vsl-lab rig-emulator", description="The device side of the rig bridge, emulated.",
        allow_abbrev=False,
        epilog=f"The shared secret comes from --secret-file, ${SECRET_FILE_ENV} or ${SECRET_ENV} "
               "(never from the command line); the emulator does not start without one.")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=7700)
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--watchdog-ms", type=float, default=200.0,
                   help="stop the arm when the client is silent this long")
    p.add_argument("--v-max-rad-s", type=float, default=2.0, help="this rig's own speed limit")
    p.add_argument("--hic-max", type=float, default=0.01,
                   help="this rig's own HIC_max: motions are supervised at no more than eq. (62) "
                        "for it, whatever limit the client sends")
    p.add_argument("--drop-every", type=int, default=0,
                   help="fault injection: lose every N-th samples frame")
    p.add_argument("--secret-file", metavar="PATH", default=None,
                   help=f"file holding the shared secret (default: ${SECRET_FILE_ENV})")
    p.add_argument("--truth", metavar="FILE", default=None,
                   help="play a rig whose true parameters differ from the nominal model: a JSON "
                        'file {"params": {RigParams fields}, "imperfections": {plant '
                        'imperfections}, "sensors": {SensorNoise fields}}; the lab never sees '
                        "it, only what the sensors record (see experiments/03_calibration.py)")
    return p


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if args.speed <= 0 or args.watchdog_ms <= 0 or not args.hic_max > 0:
        p.error("--speed, --watchdog-ms and --hic-max must be > 0")
    file = args.secret_file or os.environ.get(SECRET_FILE_ENV)
    try:
        secret = load_secret(None if args.secret_file else os.environ.get(SECRET_ENV), file,
                             file_name="--secret-file" if args.secret_file else SECRET_FILE_ENV)
    except ValueError as exc:
        p.error(f"refusing to start without a usable shared secret: {exc}")
    truth = None
    if args.truth:
        try:
            truth = RigModel.load(args.truth)
        except InvalidParameter as exc:
            p.error(f"--truth: {exc}")
        if truth.sensors is None:  # a real rig records what its sensors measure
            truth = replace(truth, sensors=SensorNoise())
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    if truth is not None:
        log.info("playing a rig with hidden parameters from %s", args.truth)
    RigEmulator(args.host, args.port, secret=secret, speed=args.speed,
                watchdog_s=args.watchdog_ms / 1000, v_max_rad_s=args.v_max_rad_s,
                hic_max=args.hic_max, drop_every=args.drop_every,
                truth=truth).serve_forever()
    return 0
