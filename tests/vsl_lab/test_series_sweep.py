"""The sweep for orphaned series files, on a real database and a real store directory: what it
removes, what it keeps, and that runs recorded while it sweeps lose nothing."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import delete
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import Run, utcnow
from vsl_lab.services import series_sweep
from vsl_lab.services.artifacts import SeriesStore

CHANNELS = ("a", "b")
HOUR = 3600.0


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[sessionmaker[Session], SeriesStore]]:
    url = f"sqlite:///{tmp_path / 'lab.sqlite3'}"
    upgrade(url)
    engine = make_engine(url)
    yield make_sessionmaker(engine), SeriesStore(str(tmp_path / "series"))
    engine.dispose()


def _run(factory: sessionmaker[Session], run_id: int, kind: str = "motion",
         status: str = "completed", n: int = 0) -> None:
    with factory.begin() as session:
        session.add(Run(id=run_id, status=status, kind=kind, spec={}, rig_mode="sim",
                        software_version="test", channels=list(CHANNELS), sample_rate_hz=10.0,
                        n_samples=n, started_at=utcnow()))


def _samples(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((n, len(CHANNELS))).astype(np.float32)


def _age(store: SeriesStore, kind: str, run_id: int, seconds: float) -> None:
    """Make every file of a run ``seconds`` old (its modification time on the disk)."""
    for path in Path(store.run_dir(kind, run_id)).iterdir():
        t = time.time() - seconds
        os.utime(path, (t, t))


def _names(store: SeriesStore, kind: str, run_id: int) -> set[str]:
    directory = Path(store.run_dir(kind, run_id))
    return {p.name for p in directory.iterdir()} if directory.exists() else set()


def test_orphans_are_removed_and_everything_readable_stays(lab):
    factory, store = lab
    data = _samples(40, 1)
    # 1: a deleted run (old files) → removed; 2: the same but written a minute ago → kept
    for run_id in (1, 2):
        _run(factory, run_id, n=40)
        store.write_run("motion", run_id, CHANNELS, data)
    with factory.begin() as session:
        session.execute(delete(Run).where(Run.id.in_([1, 2])))
    _age(store, "motion", 1, 2 * HOUR)
    _age(store, "motion", 2, 60)
    # 3: a completed run sealed, with chunks a crash left beside the seal → chunks removed
    _run(factory, 3, n=40)
    store.write_part("motion", 3, 0, CHANNELS, data[:20])
    store.write_part("motion", 3, 20, CHANNELS, data[20:])
    store.seal("motion", 3, CHANNELS, 40, data)
    store.write_part("motion", 3, 0, CHANNELS, data[:20])  # as if the removal was cut off
    # 4: a run the database ended with no samples counted (killed before its record) → removed
    _run(factory, 4, status="interrupted", n=0)
    store.write_run("motion", 4, CHANNELS, data)
    # 5: a running run, chunks only → kept whole, though old (its writer may be at work)
    _run(factory, 5, status="running", n=20)
    store.write_part("motion", 5, 0, CHANNELS, data[:20])
    tmp = Path(store.run_dir("motion", 5)) / ".part-000000000020.parquet.0123.tmp"
    tmp.write_bytes(b"cut off")
    # 6: a directory of another kind than its run's → removed; 7: interrupted with chunks → kept
    _run(factory, 6, kind="impact", n=40)
    store.write_run("motion", 6, CHANNELS, data)
    _run(factory, 7, status="interrupted", n=20)
    store.write_part("motion", 7, 0, CHANNELS, data[:20])
    # 8: an interrupted run with a write cut off before its rename → the temporary file goes
    _run(factory, 8, status="interrupted", n=20)
    store.write_part("motion", 8, 0, CHANNELS, data[:20])
    (Path(store.run_dir("motion", 8)) / ".run.parquet.4567.tmp").write_bytes(b"cut off")
    for run_id in (3, 4, 5, 6, 7, 8):
        _age(store, "motion", run_id, 2 * HOUR)

    report = series_sweep.sweep(store, factory)

    assert sorted(report.runs) == [("motion", 1), ("motion", 3), ("motion", 4), ("motion", 6),
                                   ("motion", 8)]
    assert _names(store, "motion", 1) == set() and not Path(store.run_dir("motion", 1)).exists()
    assert _names(store, "motion", 2) == {"run.parquet"}
    assert _names(store, "motion", 3) == {"run.parquet"}
    assert _names(store, "motion", 4) == _names(store, "motion", 6) == set()
    assert _names(store, "motion", 5) == {"part-000000000000.parquet", tmp.name}
    assert _names(store, "motion", 7) == _names(store, "motion", 8) == {
        "part-000000000000.parquet"}
    np.testing.assert_array_equal(store.read_all("motion", 3, 40, CHANNELS), data)
    np.testing.assert_array_equal(store.read_all("motion", 5, 20, CHANNELS), data[:20])
    assert report.files == 5 and report.bytes > 0
    assert series_sweep.sweep(store, factory).files == 0  # nothing left to do


def _record(factory: sessionmaker[Session], store: SeriesStore, run_id: int) -> np.ndarray:
    """A run as the worker records it: its row, then chunks counted one by one, the seal."""
    data = _samples(60, run_id)
    _run(factory, run_id, status="running", n=0)
    store.begin_run("motion", run_id)
    for start in range(0, 60, 10):
        store.write_part("motion", run_id, start, CHANNELS, data[start:start + 10])
        with factory.begin() as session:
            session.get(Run, run_id).n_samples = start + 10  # type: ignore[union-attr]
        time.sleep(0.01)
    store.seal("motion", run_id, CHANNELS, 60, data)
    with factory.begin() as session:
        session.get(Run, run_id).status = "completed"  # type: ignore[union-attr]
    return data


@pytest.mark.parametrize("min_age_s, reuse", [(HOUR, True), (0.0, False)])
def test_runs_recorded_during_sweeps_lose_nothing(lab, min_age_s, reuse):
    """Sweeps back to back while runs are recorded; with the default age a deleted run's id is
    reused meanwhile (as SQLite does), and even with no age at all new runs lose nothing."""
    factory, store = lab
    if reuse:
        _run(factory, 1, n=30)
        store.write_run("motion", 1, CHANNELS, _samples(30, 99))
        with factory.begin() as session:  # run 1 deleted: its files are orphans now ...
            session.execute(delete(Run).where(Run.id == 1))
        _age(store, "motion", 1, 2 * HOUR)
    stop = threading.Event()
    errors: list[BaseException] = []
    sweeps = [0]

    def sweeper() -> None:
        while not stop.is_set():
            try:
                series_sweep.sweep(store, factory, min_age_s=min_age_s)
                sweeps[0] += 1
            except BaseException as exc:
                errors.append(exc)
                return

    threads = [threading.Thread(target=sweeper) for _ in range(2)]
    for t in threads:
        t.start()
    try:  # ... and a new run 1 takes its id
        expected = {run_id: _record(factory, store, run_id) for run_id in (1, 2, 3, 4)}
    finally:
        stop.set()
        for t in threads:
            t.join(30)
    assert not errors and sweeps[0] > 4
    for run_id, data in expected.items():
        np.testing.assert_array_equal(store.read_all("motion", run_id, 60, CHANNELS), data)
        assert _names(store, "motion", run_id) == {"run.parquet"}
