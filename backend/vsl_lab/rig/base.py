"""The rig interface: run one experiment, streaming its samples, and stop it safely on request."""

from __future__ import annotations

import abc
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vsl_lab.specs import ImpactSpec, MotionSpec


@dataclass(frozen=True)
class RigLimits:
    """What the rig accepts, enforced before anything is queued (and again on the rig)."""

    k_min_n_per_m: float = 140.0
    k_max_n_per_m: float = 3900.0
    max_impact_speed_m_s: float = 1.0
    max_contact_force_n: float = 500.0
    """Largest contact force an impact test may be predicted to reach [N]. Assumption: the
    range of the dummy head's load cell; the paper's rigid strike at 1 m/s reaches ≈ 254 N."""


@dataclass
class RigStatus:
    mode: str
    connected: bool
    busy: bool
    estopped: bool
    k_link_n_per_m: float | None = None
    pressure_pa: float | None = None
    detail: str = ""


@dataclass(frozen=True)
class SpeedLimit:
    """What the rig-side speed supervisor enforces during a run (sent before every start).

    The rig stops the arm (a jerk-limited stop, then torque off if it does not slow down) when
    the measured hub speed |q̇1|, or the tip's angular speed |q̇1 + δ̇_t / L| about the hub,
    exceeds ``hub_rad_s · (1 + margin)``. A rig refuses a start without one.
    """

    hub_rad_s: float
    """The HIC-derived velocity limit VC of eq. (62) [rad/s]."""
    margin: float = 0.05
    """Fraction above ``hub_rad_s`` that trips the supervisor [-]."""

    @property
    def trip_rad_s(self) -> float:
        """The speed at which the supervisor trips [rad/s]."""
        return self.hub_rad_s * (1.0 + self.margin)


@dataclass(frozen=True)
class EstopResult:
    """Whether the rig acknowledged an e-stop within the time allowed, and what it said."""

    confirmed: bool
    detail: str = ""


@dataclass
class RunOutcome:
    """How a run ended: ``completed``, ``aborted`` or ``failed``, with metrics and a reason."""

    status: str
    metrics: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    gaps: list[Any] = field(default_factory=list)


class RunSink(abc.ABC):
    """Receives a run's samples as they are measured."""

    @abc.abstractmethod
    def begin(self, channels: tuple[str, ...], sample_rate_hz: float,
              expected_samples: int) -> None: ...

    @abc.abstractmethod
    def write(self, samples: np.ndarray) -> None:
        """Append rows of samples, shape (n, len(channels))."""

    @abc.abstractmethod
    def progress(self, fraction: float, live: dict[str, float]) -> None: ...


class Rig(abc.ABC):
    """One rig, one experiment at a time."""

    limits: RigLimits

    @abc.abstractmethod
    def status(self) -> RigStatus: ...

    @abc.abstractmethod
    def run(self, spec: MotionSpec | ImpactSpec, sink: RunSink,
            should_abort: Callable[[], bool], speed_limit: SpeedLimit | None) -> RunOutcome:
        """Run ``spec``; when ``should_abort()`` turns true, stop safely and return aborted.

        ``speed_limit`` is supervised on the rig while the arm moves; without one the rig
        refuses to start (``failed``).
        """

    @abc.abstractmethod
    def estop(self, timeout_s: float = 0.5) -> EstopResult:
        """Stop now (torque off) and refuse new runs until :meth:`reset`; ``confirmed`` only
        when the rig acknowledged the stop within ``timeout_s``."""

    @abc.abstractmethod
    def reset(self) -> None: ...

    def ready(self) -> bool:
        """Whether a new run may start (connected, not e-stopped)."""
        s = self.status()
        return s.connected and not s.estopped

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (connections, threads)."""
