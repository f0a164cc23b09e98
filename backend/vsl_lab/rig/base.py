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


@dataclass
class RigStatus:
    mode: str
    connected: bool
    busy: bool
    estopped: bool
    k_link_n_per_m: float | None = None
    pressure_pa: float | None = None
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
            should_abort: Callable[[], bool]) -> RunOutcome:
        """Run ``spec``; when ``should_abort()`` turns true, stop safely and return aborted."""

    @abc.abstractmethod
    def estop(self) -> None:
        """Stop now (torque off) and refuse new runs until :meth:`reset`."""

    @abc.abstractmethod
    def reset(self) -> None: ...

    def ready(self) -> bool:
        """Whether a new run may start (connected, not e-stopped)."""
        s = self.status()
        return s.connected and not s.estopped

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (connections, threads)."""
