"""A replay's clock: a stored run's samples, the shown sample, the speed and play/pause.

Time is counted in samples: the shown time is always ``sample_index / sample_rate_hz``, on the
same clock as the run's series (``GET /api/v1/runs/{id}/series``: an impact record starts
before the first contact, at a negative time). Playing advances by wall-clock time × speed,
carrying the fraction of a sample over, so slow motion (speed 0.001: a 4 ms contact lasts 4 s)
shows every sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SPEED_MIN = 0.001
SPEED_MAX = 2.0


@dataclass
class Replay:
    """One browser's replay of one run (the arrays are shared, the clock is its own)."""

    run: dict[str, Any]
    t: np.ndarray
    """Sample times [s], ``(first_index + i) / sample_rate_hz``."""
    data: dict[str, np.ndarray]
    sample_rate_hz: float
    index: int = 0
    """The shown sample, 0 … n − 1 within the record."""
    speed: float = 1.0
    """Replay time per wall-clock time [-], SPEED_MIN … SPEED_MAX."""
    playing: bool = False
    _carry: float = field(default=0.0, repr=False)

    def __post_init__(self) -> None:
        if len(self.t) == 0:
            raise ValueError("this run has no samples to replay")
        self.first_index = round(float(self.t[0]) * self.sample_rate_hz)

    @property
    def run_id(self) -> int:
        return int(self.run["id"])

    @property
    def n(self) -> int:
        return len(self.t)

    @property
    def sample_index(self) -> int:
        """The shown sample on the run's clock (0 at t = 0) [-]."""
        return self.first_index + self.index

    @property
    def t_s(self) -> float:
        """The shown time [s]: sample_index / sample_rate_hz."""
        return self.sample_index / self.sample_rate_hz

    @property
    def t_first_s(self) -> float:
        return self.first_index / self.sample_rate_hz

    @property
    def t_last_s(self) -> float:
        return (self.first_index + self.n - 1) / self.sample_rate_hz

    @property
    def duration_s(self) -> float:
        """The record's length [s]: n / sample_rate_hz."""
        return self.n / self.sample_rate_hz

    def seek(self, t_s: float) -> None:
        """Show the sample nearest ``t_s`` (clamped to the record)."""
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s}")
        self.index = int(np.clip(round(t_s * self.sample_rate_hz) - self.first_index,
                                 0, self.n - 1))
        self._carry = 0.0

    def step(self, samples: int) -> None:
        """Move by ``samples`` (±1: the next or previous sample) and pause."""
        self.playing = False
        self.index = int(np.clip(self.index + samples, 0, self.n - 1))
        self._carry = 0.0

    def set_speed(self, speed: float) -> None:
        if not SPEED_MIN <= speed <= SPEED_MAX:
            raise ValueError(f"speed must be in [{SPEED_MIN}, {SPEED_MAX}], got {speed}")
        self.speed = float(speed)

    def play(self, playing: bool) -> None:
        if playing and self.index >= self.n - 1:
            self.index = 0  # play at the end starts again
        self.playing, self._carry = playing, 0.0

    def advance(self, wall_s: float) -> bool:
        """Advance by ``wall_s`` of wall-clock time if playing; True if the sample changed."""
        if not self.playing:
            return False
        self._carry += wall_s * self.speed * self.sample_rate_hz
        k = math.floor(self._carry)
        self._carry -= k
        before = self.index
        self.index = min(self.n - 1, self.index + k)
        if self.index >= self.n - 1:
            self.playing = False
        return self.index != before

    def row(self) -> dict[str, float]:
        """Every channel's value at the shown sample."""
        return {c: float(v[self.index]) for c, v in self.data.items()}

    def state(self) -> dict[str, Any]:
        return {"run_id": self.run_id, "t_s": self.t_s, "speed": self.speed,
                "playing": self.playing, "duration_s": self.duration_s,
                "sample_index": self.sample_index, "sample_rate_hz": self.sample_rate_hz}
