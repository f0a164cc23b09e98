"""Where a run's samples go as they arrive: the run sink the worker hands to the rig."""

from __future__ import annotations

import logging
import zlib
from collections.abc import Callable

import numpy as np
from sqlalchemy import update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import Run, RunChunk
from vsl_lab.rig.base import RunSink
from vsl_lab.services.events import EventBus

log = logging.getLogger(__name__)
SampleObserver = Callable[[int, list[str], np.ndarray, float, int], None]
"""(run id, channels, samples, sample rate [Hz], index of the first row) — e.g. the 3D view."""


def encode_chunk(samples: np.ndarray) -> bytes:
    return zlib.compress(np.ascontiguousarray(samples, dtype="<f4").tobytes(), 1)


def decode_chunk(data: bytes, n: int, n_channels: int) -> np.ndarray:
    return np.frombuffer(zlib.decompress(data), dtype="<f4").reshape(n, n_channels)


class DbRunSink(RunSink):
    """Stores samples in chunks of about ``chunk_seconds``, each in its own transaction, shows
    every block to the observer as it comes, and reports progress."""

    def __init__(self, factory: sessionmaker[Session], bus: EventBus, item_id: int,
                 run_id: int, observer: SampleObserver | None = None,
                 chunk_seconds: float = 0.25) -> None:
        self.factory, self.bus, self.item_id, self.run_id = factory, bus, item_id, run_id
        self.observer = observer
        self.chunk_seconds = chunk_seconds
        self._pending: list[np.ndarray] = []
        self._pending_rows = 0
        self.received = 0
        self.seq = 0
        self.n = 0
        self.n_channels = 0
        self.channels: list[str] = []
        self.sample_rate_hz = 1.0

    def begin(self, channels: tuple[str, ...], sample_rate_hz: float,
              expected_samples: int) -> None:
        self.n_channels = len(channels)
        self.channels, self.sample_rate_hz = list(channels), float(sample_rate_hz)
        with self.factory.begin() as session:
            run = session.get(Run, self.run_id)
            assert run is not None
            run.channels, run.sample_rate_hz = list(channels), float(sample_rate_hz)

    def write(self, samples: np.ndarray) -> None:
        if samples.ndim != 2 or samples.shape[1] != self.n_channels:
            raise ValueError(f"samples must have shape (n, {self.n_channels})")
        self._pending.append(samples)
        self._pending_rows += samples.shape[0]
        self.received += samples.shape[0]
        if self.observer is not None:
            try:
                self.observer(self.run_id, self.channels, samples, self.sample_rate_hz,
                              self.received - samples.shape[0])
            except Exception:  # a display must never break a run
                log.exception("the sample observer failed")
        if self._pending_rows >= self.chunk_seconds * self.sample_rate_hz:
            self.flush()

    def flush(self) -> None:
        """Store what is pending as one chunk."""
        if not self._pending:
            return
        block = np.concatenate(self._pending)
        self._pending, self._pending_rows = [], 0
        with self.factory.begin() as session:
            session.add(RunChunk(run_id=self.run_id, seq=self.seq, start_index=self.n,
                                 n=block.shape[0], data=encode_chunk(block)))
            self.n += block.shape[0]
            session.execute(update(Run).where(Run.id == self.run_id)
                            .values(n_samples=self.n))
        self.seq += 1

    def progress(self, fraction: float, live: dict[str, float]) -> None:
        self.bus.progress(self.item_id, {"run_id": self.run_id,
                                         "percent": round(100 * fraction, 1), "live": live})
