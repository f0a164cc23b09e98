"""Benchmark of run storage: bytes on disk per motion and per impact run, and series reads,
SQLite blobs (the schema before migration 0003) vs the Parquet store, side by side.

Targets (issue 12): a stored motion run ≤ 0.2 MB (0.43 MB before), series reads no slower.
Both stores get the same runs, chunked as the worker chunks them (0.25 s per chunk); the old
store is a real database at revision 0002 holding ``run_chunks`` rows (zlib-1 float32), read
with the old query; the new one the sealed Parquet file of each run, read by
``SeriesStore.read``. Prints medians.

``--explore`` adds what other encodings would give a motion run (the ≤ 0.2 MB question): the
bytes of each channel, every zstd level, and the file without the channels that are (nearly)
functions of others — with the share of samples that recomputing them from the stored
float32 columns gives bit for bit, which an exact round trip needs to be 100 %.

Run:  python benchmarks/bench_store.py [--runs N] [--repeats N] [--explore]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import sqlalchemy as sa
from alembic import command

from vsl import simulate_impact, simulate_motion
from vsl.impact import IMPACT_CHANNELS, ImpactExperiment
from vsl.sim import CHANNELS, MotionExperiment
from vsl_lab.db.engine import make_engine
from vsl_lab.db.migrate import alembic_config
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.run_sink import decode_chunk, encode_chunk

CHUNK_S = 0.25
KINDS = {"motion": (CHANNELS, 2000.0), "impact": (IMPACT_CHANNELS, 20000.0)}


def _runs(n: int) -> dict[str, list[np.ndarray]]:
    return {"motion": [simulate_motion(MotionExperiment(controller="PDESODF", seed=s)).data
                       .astype(np.float32) for s in range(n)],
            "impact": [simulate_impact(ImpactExperiment(seed=s, impact_speed_m_s=0.2 + 0.01 * s))
                       .data.astype(np.float32) for s in range(n)]}


def _disk(path: Path) -> tuple[int, int]:
    """(apparent bytes, bytes of allocated blocks) of a file or a tree."""
    files = [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
    return (sum(p.stat().st_size for p in files),
            sum(p.stat().st_blocks * 512 for p in files))


def sqlite_store(tmp: Path, kind: str, runs: list[np.ndarray]) -> tuple[sa.Engine, int]:
    """A database at revision 0002 with the runs as run_chunks rows; bytes per run."""
    url = f"sqlite:///{tmp / f'old-{kind}.sqlite3'}"
    command.upgrade(alembic_config(url), "0002_worker_leases")
    engine = make_engine(url)
    empty = _db_bytes(engine, tmp / f"old-{kind}.sqlite3")
    names, fs = KINDS[kind]
    rows = round(CHUNK_S * fs)
    with engine.begin() as conn:
        for run_id, data in enumerate(runs, 1):
            conn.execute(sa.text(
                "INSERT INTO runs (id, status, kind, spec, rig_mode, software_version, "
                "created_at, channels, sample_rate_hz, n_samples, gaps, tags, metrics_extra) "
                "VALUES (:id, 'completed', :kind, '{}', 'sim', 'bench', '2026-12-13', "
                ":channels, :fs, :n, '[]', '[]', '{}')"),
                {"id": run_id, "kind": kind, "channels": str(list(names)).replace("'", '"'),
                 "fs": fs, "n": data.shape[0]})
            for seq, start in enumerate(range(0, data.shape[0], rows)):
                block = data[start:start + rows]
                conn.execute(sa.text("INSERT INTO run_chunks VALUES (:r, :s, :i, :n, :d)"),
                             {"r": run_id, "s": seq, "i": start, "n": block.shape[0],
                              "d": encode_chunk(block)})
    full = _db_bytes(engine, tmp / f"old-{kind}.sqlite3")
    return engine, (full - empty) // len(runs)


def _db_bytes(engine: sa.Engine, path: Path) -> int:
    with engine.connect() as conn:
        conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    return path.stat().st_size


def old_read(engine: sa.Engine, run_id: int, n_channels: int, i0: int, i1: int,
             decimate: int, cols: list[int]) -> np.ndarray:
    """The series read of services/runs.py before the Parquet store."""
    blocks = []
    with engine.connect() as conn:
        chunks = conn.execute(sa.text(
            "SELECT start_index, n, data FROM run_chunks WHERE run_id = :r AND start_index < "
            ":i1 AND start_index + n > :i0 ORDER BY seq"), {"r": run_id, "i0": i0, "i1": i1})
        for start, n, raw in chunks:
            lo, hi = max(i0, start), min(i1, start + n)
            first = i0 + -(-(lo - i0) // decimate) * decimate
            if first >= hi:
                continue
            data = decode_chunk(raw, n, n_channels)
            blocks.append(data[first - start:hi - start:decimate, cols])
    return np.concatenate(blocks) if blocks else np.zeros((0, len(cols)), np.float32)


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(walls)


def _file_bytes(data: np.ndarray, channels: tuple[str, ...] | list[str], level: int) -> int:
    import io

    import pyarrow.parquet as pq

    from vsl_lab.services import artifacts

    buf = io.BytesIO()
    pq.write_table(artifacts._table(channels, data, 0), buf,
                   row_group_size=artifacts.ROW_GROUP_ROWS,
                   **artifacts._options(channels, level))
    return len(buf.getvalue())


def explore(runs: list[np.ndarray]) -> None:
    """What else a motion run's file could weigh (see the module's docstring)."""
    from vsl.model import tip_deflection
    from vsl.params import RigParams
    from vsl.stiffness import link_stiffness_from_pressure
    from vsl_lab.services.artifacts import ZSTD_LEVEL_SEALED

    mean = statistics.mean
    col = {name: [r[:, i] for r in runs] for i, name in enumerate(CHANNELS)}
    print(f"\nmotion run, {len(runs)} runs: bytes per channel in the sealed file "
          f"(zstd {ZSTD_LEVEL_SEALED}, byte-stream-split)")
    for name in CHANNELS:
        one = mean(_file_bytes(c[:, None], [name], ZSTD_LEVEL_SEALED) for c in col[name])
        print(f"  {name:30s} {one / 1e3:6.1f} kB")
    print("whole file by zstd level (mean write time of one file):")
    for level in (3, 6, 9, 12, 15, 19, 22):
        t0 = time.perf_counter()
        size = mean(_file_bytes(r, CHANNELS, level) for r in runs)
        ms = 1e3 * (time.perf_counter() - t0) / len(runs)
        print(f"  level {level:2d}: {size / 1e6:.3f} MB  {ms:6.1f} ms")
    params = RigParams()
    def stiffness(r: np.ndarray) -> np.ndarray:
        p = r[:, CHANNELS.index("pressure_pa")].astype(np.float64)
        return np.asarray(link_stiffness_from_pressure(p)).astype(np.float32)

    def tip(r: np.ndarray) -> np.ndarray:
        q2 = r[:, CHANNELS.index("q2_rad")].astype(np.float64)
        return np.asarray(tip_deflection(params, q2)).astype(np.float32)

    # recomputed from the stored float32 columns, compared bit for bit
    exact = {"k_link_n_per_m": stiffness, "tip_deflection_m": tip}
    for name, fn in exact.items():
        same = mean(float(np.mean(fn(r).view(np.uint32)
                                  == r[:, CHANNELS.index(name)].view(np.uint32))) for r in runs)
        print(f"  {name} recomputed from the stored columns: {100 * same:.1f} % of samples "
              "bit for bit")
    print("  (q1_ref_rad, q1_dot_ref_rad_s follow from the spec's plan, unless a stop "
          "replaced it)")
    drops = [["q1_ref_rad", "q1_dot_ref_rad_s"],
             ["q1_ref_rad", "q1_dot_ref_rad_s", "k_link_n_per_m"],
             ["q1_ref_rad", "q1_dot_ref_rad_s", "k_link_n_per_m", "tip_deflection_m"]]
    for drop in drops:
        keep = [c for c in CHANNELS if c not in drop]
        idx = [CHANNELS.index(c) for c in keep]
        sizes = [mean(_file_bytes(r[:, idx], keep, lv) for r in runs)
                 for lv in (ZSTD_LEVEL_SEALED, 19)]
        print(f"  without {', '.join(drop)}: {sizes[0] / 1e6:.3f} MB "
              f"(zstd 19: {sizes[1] / 1e6:.3f} MB)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="runs of each kind")
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--explore", action="store_true",
                    help="also what other encodings would give a motion run")
    args = ap.parse_args()
    runs = _runs(args.runs)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        store = SeriesStore(str(tmp / "lab.series"))
        print(f"{'bytes on disk per run':36s} {'SQLite blobs':>14s} {'Parquet':>14s} "
              f"{'ratio':>7s}")
        engines = {}
        for kind, data in runs.items():
            names, _ = KINDS[kind]
            engines[kind], old_bytes = sqlite_store(tmp, kind, data)
            for run_id, samples in enumerate(data, 1):
                store.write_run(kind, run_id, names, samples)
            apparent, blocks = _disk(tmp / "lab.series" / f"kind={kind}")
            raw = sum(x.nbytes for x in data) // len(data)
            new_bytes = apparent // len(data)
            print(f"  {kind:9s} ({data[0].shape[0]:6d} × {len(names):2d} float32, "
                  f"{raw / 1e6:.2f} MB raw) {old_bytes / 1e6:9.3f} MB {new_bytes / 1e6:10.3f} MB "
                  f"{old_bytes / new_bytes:6.2f}×   (allocated blocks: "
                  f"{blocks / len(data) / 1e6:.3f} MB)")
        print(f"\n{'series read (median)':36s} {'SQLite blobs':>14s} {'Parquet':>14s}")
        for kind, data in runs.items():
            names = KINDS[kind][0]
            n = data[0].shape[0]
            cases = {"every channel, whole run": (0, n, 1, list(range(len(names)))),
                     "one channel, whole run": (0, n, 1, [0]),
                     "one channel, 10 % range": (n // 2, n // 2 + n // 10, 1, [0]),
                     "every channel, decimate 10": (0, n, 10, list(range(len(names))))}
            for label, (i0, i1, dec, cols) in cases.items():
                chosen = [names[c] for c in cols]
                want = old_read(engines[kind], 1, len(names), i0, i1, dec, cols)
                got = store.read(kind, 1, n, i0, i1, dec, chosen)
                np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
                old_args = (engines[kind], 1, len(names), i0, i1, dec, cols)
                new_args = (kind, 1, n, i0, i1, dec, chosen)
                t_old = _median_ms(lambda a=old_args: old_read(*a), args.repeats)
                t_new = _median_ms(lambda a=new_args: store.read(*a), args.repeats)
                print(f"  {kind:7s} {label:28s} {t_old:10.2f} ms {t_new:11.2f} ms")
        for e in engines.values():
            e.dispose()
    if args.explore:
        explore(runs["motion"])
    print(f"\n(cores: {os.cpu_count()})")


if __name__ == "__main__":
    main()
