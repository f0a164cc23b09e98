"""What the emulated device checks and streams: its own limits, the lab's speed limit, and the
sample stream of a run (used by ``vsl_lab.rig.emulator``)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, TypeGuard

import numpy as np

from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits, RunSink, SpeedLimit
from vsl_lab.rig.limit_checks import limit_errors
from vsl_lab.rig.protocol import pack_samples
from vsl_lab.specs import ImpactSpec, MotionSpec, to_core

MAX_MARGIN = 0.5
"""Largest speed-limit margin the device accepts [-]."""


class StreamSink(RunSink):
    """Sends a run's samples and progress as frames; counts what it produced."""

    def __init__(self, send: Callable[[dict[str, Any]], None], run_id: str,
                 drop_every: int = 0) -> None:
        self.send, self.run_id, self.drop_every = send, run_id, drop_every
        self.seq = 0
        """Samples frames produced so far (also those lost by fault injection)."""
        self.n = 0
        """Sample rows produced so far."""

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
                   "t": time.time()})

    def progress(self, fraction: float, live: dict[str, float]) -> None:
        self.send({"type": "progress", "run_id": self.run_id, "fraction": fraction,
                   "live": live})


def finite(value: Any) -> TypeGuard[int | float]:
    """A finite int or float (not a bool)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and \
        math.isfinite(value)


def check_limits(spec: MotionSpec | ImpactSpec, lim: RigLimits,
                 v_max_rad_s: float) -> str | None:
    """Why this rig refuses ``spec`` by its own limits, or ``None`` (the server's checks of
    :func:`limit_errors`, on every field of every kind, then this rig's speed limit)."""
    errors = limit_errors(spec, lim)
    if errors:
        return f"{errors[0]['path']}: {errors[0]['message']}"
    if isinstance(spec, MotionSpec) and spec.v_max_rad_s > v_max_rad_s:
        return (f"v_max_rad_s = {spec.v_max_rad_s:g} exceeds this rig's limit "
                f"{v_max_rad_s:g} rad/s")
    try:
        to_core(spec)
    except Invalid as exc:
        return exc.message
    return None


def parse_speed_limit(raw: Any, v_max_rad_s: float) -> SpeedLimit | str:
    """The supervised limit from a ``start`` frame's ``speed_limit`` (the lab's, or this
    rig's own ``v_max_rad_s`` if that is lower), or why it is refused."""
    if not isinstance(raw, dict):
        return ("no speed_limit: this rig starts no run without the lab's speed limit "
                "{hub_rad_s, margin}")
    hub, margin = raw.get("hub_rad_s"), raw.get("margin")
    if not finite(hub) or hub <= 0:
        return f"speed_limit.hub_rad_s must be a finite number > 0, got {hub!r}"
    if not finite(margin) or not 0 <= margin <= MAX_MARGIN:
        return f"speed_limit.margin must be a number in [0, {MAX_MARGIN:g}], got {margin!r}"
    return SpeedLimit(min(float(hub), v_max_rad_s), float(margin))


def estop_id(value: Any) -> str | int | None:
    """The ``id`` of an ``estop`` frame, echoed in ``estopped`` (bounded)."""
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    return value[:64] if isinstance(value, str) else None
