"""Where a run's samples go as they arrive: the run sink the worker hands to the rig."""

from __future__ import annotations

import logging
import zlib
from collections.abc import Callable

import numpy as np
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import Run
from vsl_lab.rig.base import RunSink
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.events import EventBus

log = logging.getLogger(__name__)
SEAL_FROM_MEMORY_VALUES = 8_000_000
"""A run of up to this many values (samples × channels, 32 MB) is kept in memory as it is
stored, so that sealing writes it without reading its chunks back."""
SampleObserver = Callable[[int, list[str], np.ndarray, float, int], None]
"""(run id, channels, samples, sample rate [Hz], index of the first row) — e.g. the 3D view."""


class StorageFailed(OSError):
    """Storing a run's samples failed (an I/O error, a full disk): the message says what the
    run keeps and where to look."""


def encode_chunk(samples: np.ndarray) -> bytes:
    """A block as the ``run_chunks`` table held it before migration 0003: zlib-1 float32."""
    return zlib.compress(np.ascontiguousarray(samples, dtype="<f4").tobytes(), 1)


def decode_chunk(data: bytes, n: int, n_channels: int) -> np.ndarray:
    """The inverse of :func:`encode_chunk`, shape (n, n_channels)."""
    return np.frombuffer(zlib.decompress(data), dtype="<f4").reshape(n, n_channels)


class DbRunSink(RunSink):
    """Stores samples in chunks of about ``chunk_seconds`` in the artifact store, one file
    each, and then the run's sample count in the database (so the database never counts a
    sample that is not stored); shows every block to the observer as it comes, and reports
    progress. :meth:`flush`, when the run has ended, stores the rest and seals the chunks
    into one file. A spec with ``store_series: false`` keeps no samples (metrics only).

    The count is written only while the run is ``running``: once another process recovered
    it (``interrupted``: this worker's lease had expired, e.g. it hung), the sink is
    :attr:`disowned` — the chunk it just wrote is removed, and it stores, counts and seals
    nothing more, so the recovered run keeps exactly the samples it had."""

    def __init__(self, factory: sessionmaker[Session], bus: EventBus, item_id: int,
                 run_id: int, observer: SampleObserver | None = None,
                 chunk_seconds: float = 0.25, *, store: SeriesStore,
                 on_progress: Callable[[], object] | None = None) -> None:
        self.factory, self.bus, self.item_id, self.run_id = factory, bus, item_id, run_id
        self.observer = observer
        self.chunk_seconds = chunk_seconds
        self.store = store
        self._pending: list[np.ndarray] = []
        self._pending_rows = 0
        self.received = 0
        self.n = 0
        self.n_channels = 0
        self.channels: list[str] = []
        self.sample_rate_hz = 1.0
        self.kind = ""
        self.keep = True
        self._stored: list[np.ndarray] | None = []
        self._on_progress = on_progress
        """Called at the first progress report (the worker's compiling notice ends there)."""
        self.disowned = False
        """True once the run was found no longer running (recovered by another process)."""

    def begin(self, channels: tuple[str, ...], sample_rate_hz: float,
              expected_samples: int) -> None:
        self.n_channels = len(channels)
        self.channels, self.sample_rate_hz = list(channels), float(sample_rate_hz)
        with self.factory.begin() as session:
            run = session.get(Run, self.run_id)
            assert run is not None
            run.channels, run.sample_rate_hz = list(channels), float(sample_rate_hz)
            self.kind = run.kind
            self.keep = bool((run.spec or {}).get("store_series", True))
        if self.keep:
            self.store.begin_run(self.kind, self.run_id)

    def write(self, samples: np.ndarray) -> None:
        if samples.ndim != 2 or samples.shape[1] != self.n_channels:
            raise ValueError(f"samples must have shape (n, {self.n_channels})")
        self.received += samples.shape[0]
        if self.observer is not None:
            try:
                self.observer(self.run_id, self.channels, samples, self.sample_rate_hz,
                              self.received - samples.shape[0])
            except Exception:  # a display must never break a run
                log.exception("the sample observer failed")
        if not self.keep:
            return
        self._pending.append(samples)
        self._pending_rows += samples.shape[0]
        if self._pending_rows >= self.chunk_seconds * self.sample_rate_hz:
            self._store_pending()

    def _store_pending(self) -> None:
        """Store what is pending as one chunk, then count it in the database."""
        if not self._pending:
            return
        block = np.concatenate(self._pending)
        self._pending, self._pending_rows = [], 0
        try:  # durable once it returns (fsynced), and only then counted
            self.store.write_part(self.kind, self.run_id, self.n, self.channels, block)
        except OSError as exc:
            raise StorageFailed(
                f"storing samples failed at row {self.n}: {exc}; the run keeps the {self.n} "
                f"samples stored before; check the device of the series store "
                f"{self.store.url} (I/O errors, free space)") from exc
        if not self._count(self.n + block.shape[0]):
            self.store.delete_part(self.kind, self.run_id, self.n)
            return
        if self._stored is not None:
            self._stored.append(block)
            if self.n * self.n_channels > SEAL_FROM_MEMORY_VALUES:
                self._stored = None  # too long: the seal reads the chunks back

    def _count(self, n: int) -> bool:
        """Record ``n`` stored samples, if the run is still running (else disown it)."""
        with self.factory.begin() as session:
            result = session.execute(update(Run).where(
                Run.id == self.run_id, Run.status == "running").values(n_samples=n))
        if not int(getattr(result, "rowcount", 0) or 0):
            self._disown()
            return False
        self.n = n
        return True

    def _disown(self) -> None:
        if not self.disowned:
            log.error("run %s is no longer running here (recovered by another process); its "
                      "samples from row %d on are not stored", self.run_id, self.n)
        self.disowned, self.keep = True, False
        self._pending, self._pending_rows, self._stored = [], 0, None

    def _still_running(self) -> bool:
        with self.factory() as session:
            return session.scalar(select(Run.status).where(Run.id == self.run_id)) == "running"

    def flush(self) -> None:
        """The run has ended: store what is pending and seal the run into one file (written
        from memory when the run fits, the pending rows with it; else from its chunks). If
        sealing fails, the chunks stay, and read the same; the samples a seal stores are
        counted only once it returned (the sealed file durable). A disowned run (recovered by
        another process) keeps its chunks as they are. Raises :class:`StorageFailed` when the
        last chunk cannot be stored."""
        if self.disowned or (self.keep and (self._pending or self.n)
                             and not self._still_running()):
            self._disown()
            return
        if self._stored is not None and (self._pending or self.n):
            rows = self.n + self._pending_rows
            try:
                self.store.seal(self.kind, self.run_id, self.channels, rows,
                                np.concatenate(self._stored + self._pending))
            except Exception:
                log.exception("run %s: sealing its series failed; storing chunks", self.run_id)
            else:
                stored = self._stored + self._pending
                self._pending, self._pending_rows, self._stored = [], 0, []
                n_before = self.n
                if not self._count(rows):  # recovered while it sealed: keep what it had
                    if n_before:
                        self.store.seal(self.kind, self.run_id, self.channels, n_before,
                                        np.concatenate(stored)[:n_before])
                    else:  # it had nothing: no file either
                        self.store.delete_run(self.kind, self.run_id)
                return
        self._store_pending()
        if self.n == 0:
            return
        try:
            self.store.seal(self.kind, self.run_id, self.channels, self.n)
        except Exception:
            log.exception("run %s: sealing its series failed; its chunks are kept", self.run_id)

    def progress(self, fraction: float, live: dict[str, float]) -> None:
        if self._on_progress is not None:
            self._on_progress()
            self._on_progress = None
        self.bus.progress(self.item_id, {"run_id": self.run_id,
                                         "percent": round(100 * fraction, 1), "live": live,
                                         "stage": "running"})
