"""Benchmark of run storage: bytes on disk per motion and per impact run, and series reads,
SQLite blobs (the schema before migration 0003) vs the Parquet store, side by side.

Targets (issue 12): a stored motion run ≤ 0.2 MB (0.43 MB before), series reads no slower.
Both stores get the same runs, chunked as the worker chunks them (0.25 s per chunk); the old
store is a real database at revision 0002 holding ``run_chunks`` rows (zlib-1 float32), read
with the old query; the new one the sealed Parquet file of each run, read by
``SeriesStore.read``. Prints medians.

``--explore`` adds the ≤ 0.2 MB question for a motion run (``store_explore``): every
lossless lever inside Parquet that pandas and DuckDB read as they are (index column,
nullability, encodings, dictionary, statistics, page and row-group size, footer, codec and
level, the best per column), the floor that the best lossless float32 coders give outside
Parquet (predictors on the order-preserving integers, pcodec, fpzip), with and without the
strain-gauge noise, and the channels that are (nearly) functions of others — with the share
of samples that recomputing them gives bit for bit, which dropping them would need at 100 %.

``--s3`` adds the same reads from a store on moto's S3 server (HTTP on 127.0.0.1; an
emulation of S3, so the figures show the store's requests, not AWS's latency).

Run:  python benchmarks/bench_store.py [--runs N] [--repeats N] [--explore] [--s3]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks.store_explore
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
    from dataclasses import replace

    from benchmarks import store_explore
    from vsl.imperfections import Imperfections
    from vsl.model import tip_deflection
    from vsl.params import RigParams
    from vsl.stiffness import link_stiffness_from_pressure
    from vsl_lab.services.artifacts import ZSTD_LEVEL_SEALED

    mean = statistics.mean
    store_explore.levers(runs)
    exp = MotionExperiment(controller="PDESODF", seed=0)
    clean = simulate_motion(replace(exp, imperfections=Imperfections(
        strain_gauge_noise_m=0.0))).data.astype(np.float32)
    store_explore.floor(runs[0], clean)
    params = RigParams()

    def stiffness(r: np.ndarray) -> np.ndarray:
        p = r[:, CHANNELS.index("pressure_pa")].astype(np.float64)
        return np.asarray(link_stiffness_from_pressure(p)).astype(np.float32)

    def tip(r: np.ndarray) -> np.ndarray:
        q2 = r[:, CHANNELS.index("q2_rad")].astype(np.float64)
        return np.asarray(tip_deflection(params, q2)).astype(np.float32)

    print("\nchannels that are (nearly) functions of others, recomputed from the stored "
          "float32 columns:")
    exact = {"k_link_n_per_m": stiffness, "tip_deflection_m": tip}
    for name, fn in exact.items():
        col = CHANNELS.index(name)
        same = mean(float(np.mean(fn(r).view(np.uint32) == r[:, col].view(np.uint32)))
                    for r in runs)
        rest = store_explore.ordered(runs[0][:, col]) - store_explore.ordered(fn(runs[0]))
        coded = store_explore._entropy_coded(store_explore.byte_planes(rest))
        print(f"  {name}: {100 * same:.1f} % of samples bit for bit; coded as its residual "
              f"against the recomputed value (a model-aware coder, not Parquet): "
              f"{coded / 1e3:.1f} kB")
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
              f"(zstd 19: {sizes[1] / 1e6:.3f} MB; not done: the store keeps every channel)")


@contextlib.contextmanager
def _s3_store(wanted: bool) -> Iterator[SeriesStore | None]:
    """A store on moto's S3 server (an emulation of S3 over HTTP on 127.0.0.1, not AWS)."""
    if not wanted:
        yield None
        return
    import logging
    import socket

    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.WARNING)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    os.environ.update(AWS_ENDPOINT_URL_S3=f"http://127.0.0.1:{port}",
                      AWS_ACCESS_KEY_ID="bench", AWS_SECRET_ACCESS_KEY="bench",
                      AWS_DEFAULT_REGION="us-east-1")
    try:
        store = SeriesStore("s3://bench/lab")
        store.fs.mkdir("bench")
        yield store
    finally:
        server.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="runs of each kind")
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--explore", action="store_true",
                    help="also what other encodings would give a motion run")
    ap.add_argument("--s3", action="store_true",
                    help="also the reads from an S3 store (moto's S3 server on 127.0.0.1)")
    args = ap.parse_args()
    runs = _runs(args.runs)
    with tempfile.TemporaryDirectory() as d, _s3_store(args.s3) as s3:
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
        print(f"\n{'series read (median)':36s} {'SQLite blobs':>14s} {'Parquet':>14s}"
              + (f" {'Parquet on S3':>14s}" if s3 else ""))
        for kind, data in runs.items():
            names = KINDS[kind][0]
            n = data[0].shape[0]
            if s3 is not None:
                s3.write_run(kind, 1, names, data[0])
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
                line = f"  {kind:7s} {label:28s} {t_old:10.2f} ms {t_new:11.2f} ms"
                if s3 is not None:
                    np.testing.assert_array_equal(s3.read(*new_args).view(np.uint32),
                                                  want.view(np.uint32))
                    t_s3 = _median_ms(lambda a=new_args: s3.read(*a), args.repeats)
                    line += f" {t_s3:11.2f} ms"
                print(line)
        for e in engines.values():
            e.dispose()
    if args.explore:
        explore(runs["motion"])
    print(f"\n(cores: {os.cpu_count()})")


if __name__ == "__main__":
    main()
