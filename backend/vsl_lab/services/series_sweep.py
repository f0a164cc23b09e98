"""Orphaned series files: found and removed, safely while runs are being recorded.

Files are orphaned when their run is gone (deleted, or a database restored from an older
backup), when they were written for a run whose record never counted them (a server killed
between a cluster task's write and its record, or a transaction that rolled back after the
write), when a seal stopped between writing ``run.parquet`` and removing the chunks, or when a
write was cut off before its rename (``.…tmp``). :func:`sweep` removes them:

- a run directory with no run of that id and kind in the database: every file;
- a run that has ended with ``n_samples = 0``: every file (nothing of it is ever read);
- a run that has ended and has its sealed file: the chunks left beside it;
- a run that has ended: temporary files of cut-off writes.

A running run is never touched (when its worker dies, recovery ends it), and no file younger
than ``min_age_s`` is: a writer that reuses a run id (SQLite reuses the highest id after a
delete), a cluster task still writing for a run the database already ended, or a run created
just after the database was read only make files newer than that. Files are removed one by
one from a listing (never a directory tree), so a file created during the sweep is never among
them; what another process removed first is skipped. An object store (``s3://``) is listed
once, whole, before the database is read (a directory tree run by run, after it): the age
guard is what makes either order safe, since only listed files older than ``min_age_s`` go.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.models import Run
from vsl_lab.services.artifacts import PART_RE, SEALED, SeriesStore

log = logging.getLogger(__name__)
MIN_AGE_S = 3600.0
"""Files younger than this are never removed [s] (longer than any write or seal takes)."""
BATCH = 500
"""Run ids looked up in the database per query."""


@dataclass
class SweepReport:
    """What a sweep removed."""

    files: int = 0
    bytes: int = 0
    runs: list[tuple[str, int]] = field(default_factory=list)
    """(kind, run id) of every directory something was removed from."""

    def __str__(self) -> str:
        return (f"removed {self.files} orphaned series file(s), {self.bytes} bytes, "
                f"from {len(self.runs)} run(s)")


def _mtime(info: dict[str, Any]) -> float | None:
    """A listed file's modification time [s since the epoch], if the file system tells."""
    for key in ("mtime", "LastModified", "last_modified", "updated", "created"):
        value = info.get(key)
        if isinstance(value, datetime):
            return value.timestamp()
        if isinstance(value, int | float):
            return float(value)
    return None


def _chunks(items: list[int], n: int) -> Iterable[list[int]]:
    for i in range(0, len(items), n):
        yield items[i:i + n]


def sweep(store: SeriesStore, factory: sessionmaker[Session],
          min_age_s: float = MIN_AGE_S, now: float | None = None) -> SweepReport:
    """Remove the orphaned series files of ``store`` (see the module's docstring)."""
    now = time.time() if now is None else now
    report = SweepReport()
    # an object store is listed once, whole (a LIST per run would be 10⁵ requests a sweep);
    # a directory tree run by run, each listed after the database was read
    tree = store.tree() if store.object_store else None
    dirs: dict[int, list[str]] = {}
    for kind, run_id in (tree if tree is not None else store.runs()):
        dirs.setdefault(run_id, []).append(kind)
    for ids in _chunks(sorted(dirs), BATCH):
        with factory() as session:
            rows = {r.id: (r.kind, r.status, r.n_samples) for r in session.execute(
                select(Run.id, Run.kind, Run.status, Run.n_samples).where(Run.id.in_(ids)))}
        for run_id in ids:
            for kind in dirs[run_id]:
                row = rows.get(run_id)
                if row is not None and row[0] == kind and row[1] == "running":
                    continue  # its writer may be at work (and recovery ends a dead one's)
                whole = row is None or row[0] != kind or row[2] == 0
                _remove(store, kind, run_id, now, min_age_s, report, whole=whole,
                        listing=None if tree is None else tree[kind, run_id])
    if report.files:
        log.warning("series sweep: %s", report)
    return report


SWEEP_FIRST_S, SWEEP_EVERY_S = 60.0, 6 * 3600.0
"""When a worker first looks for orphaned series files after its start, and then how often
(several workers sweeping at once is harmless) [s]."""


def sweep_every(store: SeriesStore, factory: sessionmaker[Session],
                wait: Callable[[float], bool]) -> None:
    """:func:`sweep` now and then (a worker's sweep thread) until ``wait(s)``, which pauses,
    returns True: the worker stops."""
    wait_s = SWEEP_FIRST_S
    while not wait(wait_s):
        wait_s = SWEEP_EVERY_S
        try:
            sweep(store, factory)
        except Exception:  # the store or the database is away: try again next time
            log.exception("the sweep for orphaned series files failed")


def _remove(store: SeriesStore, kind: str, run_id: int, now: float, min_age_s: float,
            report: SweepReport, whole: bool = False,
            listing: list[dict[str, Any]] | None = None) -> None:
    directory = store.run_dir(kind, run_id)
    if listing is None:
        try:
            listing = store.listing(directory, detail=True)
        except FileNotFoundError:
            return
    names = {str(f["name"]).rstrip("/").rsplit("/", 1)[-1]: f for f in listing
             if f.get("type") == "file"}
    sealed = SEALED in names
    doomed = []
    for name, info in names.items():
        temporary = name.startswith(".") and name.endswith(".tmp")
        if not (whole or temporary or (sealed and PART_RE.match(name))):
            continue
        mtime = _mtime(info)
        if mtime is None or now - mtime < min_age_s:
            continue
        doomed.append(info)
    removed = 0
    for info in doomed:
        try:
            store.fs.rm_file(info["name"])
        except FileNotFoundError:  # removed meanwhile (a seal, another sweep)
            continue
        removed += 1
        report.files += 1
        report.bytes += int(info.get("size") or 0)
    if removed:
        report.runs.append((kind, run_id))
        if store.local:
            try:  # only if empty (a writer that makes it again meanwhile retries: artifacts)
                store.fs.rmdir(directory)
            except OSError:
                pass
