"""The artifact store: each run's samples as Parquet files under a directory or fsspec URL.

Layout (Hive-style, so that pandas, pyarrow and DuckDB read it as one data set)::

    <root>/kind=motion/run_id=17/part-000000000000.parquet   one file per stored chunk
    <root>/kind=motion/run_id=17/run.parquet                 the run, sealed when it ended

Every file holds ``sample_index`` (int64, the row's index in the run) and one float32 column
per channel, compressed with zstd after byte-stream-split (floats) or delta (the index)
encoding; float32 samples round-trip bit for bit. While a run is recorded each flushed chunk
is its own file, written whole, fsynced and then renamed into place (its directory fsynced
after), so a crash — or a device that fails to write back — loses at most the chunk not yet
flushed; when the run ends the chunks are sealed into one file (row groups of
``ROW_GROUP_ROWS``), and removed only once that file is on the device (fsynced, renamed, its
directory fsynced: ``services.atomic_files``). Readers use ``run.parquet`` when it exists, else
the chunks, and never read past the run's ``n_samples`` in the database, the count of samples
whose storage was committed.

On an object store (``s3://``; tested against moto's S3 server) a file is one PUT, visible
whole or not at all, and every listing is fetched anew, since another process (an API beside
the worker that writes) would otherwise see its client's cached, stale listing. fsync has no
meaning there: a sealed object's size is read back after its PUT, and the chunks are removed
only if it is the size written.
"""

from __future__ import annotations

import bisect
import logging
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from fsspec import AbstractFileSystem
from fsspec.core import url_to_fs
from fsspec.implementations.local import LocalFileSystem

from vsl_lab.services.atomic_files import (
    AtomicLocalFile,
    AtomicObject,
    fsync_directory,
    makedirs_durable,
)
from vsl_lab.settings import default_url

log = logging.getLogger(__name__)

INDEX = "sample_index"
"""The column holding each row's index in its run (t = t0_s + sample_index / sample_rate_hz)."""
SEALED = "run.parquet"
PART_RE = re.compile(r"^part-(\d{12})\.parquet$")
ROW_GROUP_ROWS = 65_536
"""Rows per row group of a sealed file (by default): the unit a range read decodes."""
ZSTD_LEVEL_PART, ZSTD_LEVEL_SEALED = 3, 6
"""zstd levels: fast for the chunks written while a run goes, tighter for the sealed file (12
makes a motion run 1.5 % smaller, 19 3.4 %, at 2–15× the write time; no lossless Parquet
lever reaches 0.2 MB: ``benchmarks/bench_store.py --explore``)."""
OBJECT_STORES = {"s3", "s3a", "gs", "gcs", "abfs", "abfss", "az", "adl"}
"""fsspec protocols of object stores (flat keys, no directories to make)."""
WHOLE_GET_BYTES = 8 << 20
"""On an object store, files up to this size are read in one request [bytes] (a sealed
motion run is ≈ 0.3 MB; a chunk a few kB)."""
READ_ATTEMPTS = 3
"""Listings a read tries (a seal removing the chunks just listed makes it list again)."""


@dataclass(frozen=True)
class RunFiles:
    """The stored files of one run: the sealed file, or the chunks by first sample index."""

    sealed: str | None
    parts: list[tuple[int, str]]
    sizes: dict[str, int] = field(default_factory=dict, compare=False)
    """Bytes of each file, where the listing told them (object stores)."""


class SeriesStore:
    """Run series as Parquet under ``url`` (a local directory or any fsspec URL: ``file://``,
    ``s3://bucket/prefix``, ``memory://``)."""

    def __init__(self, url: str, row_group_rows: int = ROW_GROUP_ROWS) -> None:
        self.url = url
        self.row_group_rows = row_group_rows
        fs, root = url_to_fs(url)
        self.fs: AbstractFileSystem = fs
        self.root = str(root).rstrip("/")
        self.local = isinstance(fs, LocalFileSystem)
        protocols = {fs.protocol} if isinstance(fs.protocol, str) else set(fs.protocol)
        self.object_store = bool(protocols & OBJECT_STORES)
        """No directories: a write is a PUT, never a "makedirs" (on s3fs that costs a
        request per file, and creates a missing bucket: a typo in the URL would make one)."""

    def __repr__(self) -> str:
        return f"SeriesStore({self.url!r})"

    # -- layout ------------------------------------------------------------------------
    def run_dir(self, kind: str, run_id: int) -> str:
        if not re.fullmatch(r"[a-z]{1,16}", kind):
            raise ValueError(f"kind must be lower-case letters, got {kind!r}")
        return f"{self.root}/kind={kind}/run_id={int(run_id)}"

    def listing(self, directory: str, detail: bool = False) -> list[Any]:
        """What is in ``directory`` now (see :meth:`_fresh`)."""
        self._fresh(directory)
        return list(self.fs.ls(directory, detail=detail))

    def _fresh(self, directory: str | None = None) -> None:
        """Drop the cached listings of ``directory`` (else of every directory). An object
        store's client caches listings (s3fs does, per process), which another process's
        writes, seals and sweeps make stale."""
        if not self.local:
            self.fs.invalidate_cache(directory)

    def files(self, kind: str, run_id: int) -> RunFiles:
        directory = self.run_dir(kind, run_id)
        try:
            listed = self.listing(directory, detail=not self.local)
        except FileNotFoundError:
            return RunFiles(None, [])
        sizes = {} if self.local else {str(f["name"]).rstrip("/").rsplit("/", 1)[-1]:
                                       int(f.get("size") or 0) for f in listed}
        names = list(sizes) if sizes else [str(p).rstrip("/").rsplit("/", 1)[-1]
                                           for p in listed]
        sealed = f"{directory}/{SEALED}" if SEALED in names else None
        parts = sorted((int(m.group(1)), f"{directory}/{name}") for name in names
                       if (m := PART_RE.match(name)))
        return RunFiles(sealed, parts, {f"{directory}/{n}": b for n, b in sizes.items()})

    def runs(self) -> Iterator[tuple[str, int]]:
        """Every (kind, run id) with a directory in the store."""
        self._fresh()
        for path in self.fs.glob(f"{self.root}/kind=*/run_id=*"):
            kind_part, run_part = str(path).rstrip("/").rsplit("/", 2)[-2:]
            yield kind_part.split("=", 1)[1], int(run_part.split("=", 1)[1])

    def tree(self) -> dict[tuple[str, int], list[dict[str, Any]]]:
        """Every stored file's listing details, by (kind, run id), from one recursive
        listing: on an object store a request per 1 000 keys, not one per run."""
        self._fresh()
        out: dict[tuple[str, int], list[dict[str, Any]]] = {}
        for path, info in self.fs.find(self.root, detail=True).items():
            rel = str(path)[len(self.root) + 1:].split("/")
            if len(rel) != 3:
                continue
            kind, run = re.fullmatch(r"kind=([a-z]{1,16})", rel[0]), \
                re.fullmatch(r"run_id=(\d+)", rel[1])
            if kind and run:
                out.setdefault((kind.group(1), int(run.group(1))), []).append(info)
        return out

    def nbytes(self, kind: str, run_id: int) -> int:
        """Bytes stored for one run."""
        f = self.files(kind, run_id)
        paths = [f.sealed] if f.sealed else [p for _, p in f.parts]
        return sum(int(self.fs.size(p)) for p in paths)

    # -- writing -----------------------------------------------------------------------
    def begin_run(self, kind: str, run_id: int) -> None:
        """Clear whatever a run of this id left (a database reset or restored from an older
        backup reuses ids), so that the new run's files are all there is."""
        self.delete_run(kind, run_id)

    def delete_run(self, kind: str, run_id: int) -> None:
        directory = self.run_dir(kind, run_id)
        self._fresh(directory)
        if self.fs.exists(directory):
            self.fs.rm(directory, recursive=True)

    def write_part(self, kind: str, run_id: int, start_index: int,
                   channels: Sequence[str], samples: np.ndarray) -> None:
        """Store rows ``start_index …`` of a run as one file (complete once it is visible)."""
        table = _table(channels, samples, start_index)
        path = f"{self.run_dir(kind, run_id)}/part-{start_index:012d}.parquet"
        with self._create(path) as f:
            pq.write_table(table, f, **_options(channels, ZSTD_LEVEL_PART))

    def delete_part(self, kind: str, run_id: int, start_index: int) -> None:
        """Remove the chunk that starts at row ``start_index`` (if it is there)."""
        path = f"{self.run_dir(kind, run_id)}/part-{start_index:012d}.parquet"
        self._fresh(self.run_dir(kind, run_id))
        if self.fs.exists(path):
            self.fs.rm(path)

    def write_run(self, kind: str, run_id: int, channels: Sequence[str],
                  samples: np.ndarray) -> None:
        """Store a whole run at once as its sealed file (replacing anything stored before)."""
        self.delete_run(kind, run_id)
        self._write_sealed(kind, run_id, channels, samples)

    def _write_sealed(self, kind: str, run_id: int, channels: Sequence[str],
                      samples: np.ndarray) -> None:
        with self._create(f"{self.run_dir(kind, run_id)}/{SEALED}", sealed=True) as f, \
                pq.ParquetWriter(f, _schema(channels),
                                 **_options(channels, ZSTD_LEVEL_SEALED)) as writer:
            rows = self.row_group_rows
            for start in range(0, max(samples.shape[0], 1), rows):
                writer.write_table(_table(channels, samples[start:start + rows], start),
                                   row_group_size=rows)

    def seal(self, kind: str, run_id: int, channels: Sequence[str], n_samples: int,
             samples: np.ndarray | None = None) -> None:
        """Rewrite a run's chunks, up to ``n_samples``, as one file, then remove the chunks.
        ``samples``: the run's first ``n_samples`` rows, if the caller has them (nothing is
        read back, and rows not yet stored as a chunk may be among them).

        The chunks are removed only once the sealed file is durable (local: fsynced, renamed,
        its directory fsynced; an object store: its size read back); if that fails (an I/O
        error, a full disk) this raises, and the chunks are all still there."""
        found = self.files(kind, run_id)
        if samples is not None and samples.shape[0] == n_samples:
            self._write_sealed(kind, run_id, channels, samples)
            self._remove_parts(found)
            return
        if found.sealed is not None:  # sealed before a crash could remove the chunks
            self._make_durable(found.sealed)
            self._remove_parts(found)
            return
        if not found.parts:
            return
        with self._create(f"{self.run_dir(kind, run_id)}/{SEALED}", sealed=True) as f, \
                pq.ParquetWriter(f, _schema(channels),
                                 **_options(channels, ZSTD_LEVEL_SEALED)) as writer:
            group = self.row_group_rows
            pending: list[pa.Table] = []
            rows = 0
            for start, path in found.parts:
                if start >= n_samples:
                    break
                table = self._read_table(path, None, found.sizes.get(path)).slice(
                    0, n_samples - start)
                pending.append(table)
                rows += table.num_rows
                while rows >= group:
                    whole = pa.concat_tables(pending)
                    writer.write_table(whole.slice(0, group), row_group_size=group)
                    pending = [whole.slice(group)]
                    rows -= group
            if rows:
                writer.write_table(pa.concat_tables(pending), row_group_size=group)
        self._remove_parts(found)

    def _make_durable(self, path: str) -> None:
        """A local file found in place (a seal cut off before it removed the chunks) is
        fsynced again, with its directory, before anything relies on it."""
        if not self.local:
            return
        with open(path, "rb") as f:
            os.fsync(f.fileno())
        fsync_directory(os.path.dirname(path))

    def _remove_parts(self, found: RunFiles) -> None:
        for _, path in found.parts:
            try:
                self.fs.rm(path)
            except FileNotFoundError:  # removed meanwhile (a sweep: services.series_sweep)
                pass

    # -- reading -----------------------------------------------------------------------
    def read(self, kind: str, run_id: int, n_samples: int, i0: int, i1: int, decimate: int,
             channels: Sequence[str]) -> np.ndarray:
        """Rows ``i0, i0 + decimate, … < min(i1, n_samples)`` of ``channels``, shape
        (rows, len(channels)), float32; decodes only the row groups or chunks that overlap.
        A chunk that a seal (or a sweep) removes between the listing and its read is found
        again in the sealed file: the read starts over, up to ``READ_ATTEMPTS`` times."""
        for attempt in range(READ_ATTEMPTS):
            try:
                return self._read(kind, run_id, n_samples, i0, i1, decimate, channels)
            except FileNotFoundError:
                if attempt == READ_ATTEMPTS - 1:
                    raise
        raise AssertionError("unreachable")

    def _read(self, kind: str, run_id: int, n_samples: int, i0: int, i1: int,
              decimate: int, channels: Sequence[str]) -> np.ndarray:
        i1 = min(i1, n_samples)
        out: list[np.ndarray] = []
        if i1 > i0:
            for start, stop, read in self._blocks(kind, run_id, i0, i1):
                lo, hi = max(i0, start), min(i1, stop)
                first = i0 + -(-(lo - i0) // decimate) * decimate  # first kept index ≥ lo
                if first < hi:
                    block = read(list(channels))
                    out.append(block[first - start:hi - start:decimate])
        if not out:
            return np.zeros((0, len(channels)), dtype=np.float32)
        return np.concatenate(out)

    def read_all(self, kind: str, run_id: int, n_samples: int,
                 channels: Sequence[str]) -> np.ndarray:
        return self.read(kind, run_id, n_samples, 0, n_samples, 1, channels)

    def _blocks(self, kind: str, run_id: int, i0: int, i1: int) -> Iterator[Any]:
        """(first index, end index, reader of columns) of each stored block overlapping
        [i0, i1), in order."""
        found = self.files(kind, run_id)
        if found.sealed is not None:
            pf = self._parquet(found.sealed, found.sizes.get(found.sealed))
            start = 0
            for k in range(pf.metadata.num_row_groups):
                n = pf.metadata.row_group(k).num_rows
                if start < i1 and start + n > i0:
                    yield start, start + n, _group_reader(pf, k)
                start += n
            return
        starts = [s for s, _ in found.parts]
        first = max(0, bisect.bisect_right(starts, i0) - 1)
        for start, path in found.parts[first:]:
            if start >= i1:
                break
            pf = self._parquet(path, found.sizes.get(path))
            yield start, start + pf.metadata.num_rows, _group_reader(pf, None)

    def _parquet(self, path: str, size: int | None = None) -> pq.ParquetFile:
        """``path`` opened; on an object store a file known to be at most
        ``WHOLE_GET_BYTES`` comes in one GET (else footer and column chunks are fetched as
        ranges, a request each)."""
        if self.local:
            return pq.ParquetFile(path)
        if size is not None and size <= WHOLE_GET_BYTES:
            return pq.ParquetFile(pa.BufferReader(self.fs.cat_file(path)))
        return pq.ParquetFile(self.fs.open(path, "rb"))

    def _read_table(self, path: str, columns: list[str] | None,
                    size: int | None = None) -> pa.Table:
        return self._parquet(path, size).read(columns=columns)

    def _create(self, path: str, sealed: bool = False) -> Any:
        """A file that appears at ``path`` only once written, closed and durable (local:
        fsynced; elsewhere a sealed file's size is read back: ``sealed``)."""
        if self.local:
            makedirs_durable(path.rsplit("/", 1)[0])
            return AtomicLocalFile(path)
        if not self.object_store:  # one with directories (memory://, sftp://, …)
            self.fs.makedirs(path.rsplit("/", 1)[0], exist_ok=True)
        return AtomicObject(self.fs, path, verify=sealed)


def _group_reader(pf: pq.ParquetFile, group: int | None) -> Any:
    def read(columns: list[str]) -> np.ndarray:
        table = pf.read(columns=columns) if group is None else \
            pf.read_row_group(group, columns=columns)
        if not columns:
            return np.zeros((table.num_rows, 0), dtype=np.float32)
        return np.column_stack([table.column(c).to_numpy() for c in columns]).astype(
            np.float32, copy=False)
    return read


def _schema(channels: Sequence[str]) -> pa.Schema:
    return pa.schema([(INDEX, pa.int64()), *((c, pa.float32()) for c in channels)])


def _table(channels: Sequence[str], samples: np.ndarray, start_index: int) -> pa.Table:
    data = np.asarray(samples, dtype=np.float32)
    if data.ndim != 2 or data.shape[1] != len(channels):
        raise ValueError(f"samples must have shape (n, {len(channels)}), got {data.shape}")
    columns = np.ascontiguousarray(data.T)  # one copy; each column then without one
    index = np.arange(start_index, start_index + data.shape[0], dtype=np.int64)
    return pa.Table.from_arrays([pa.array(index), *(pa.array(col) for col in columns)],
                                schema=_schema(channels))


def _options(channels: Sequence[str], level: int) -> dict[str, Any]:
    return {"compression": "zstd", "compression_level": level, "use_dictionary": False,
            "column_encoding": {INDEX: "DELTA_BINARY_PACKED",
                                **dict.fromkeys(channels, "BYTE_STREAM_SPLIT")},
            "write_statistics": [INDEX]}


def backup(store: SeriesStore, destination: str) -> tuple[int, int]:
    """Copy every stored run to the directory ``destination`` (new); safe while runs are
    being recorded (files are immutable once visible; what a seal removes during the copy is
    found again in the sealed file). Returns (files, bytes)."""
    dest = Path(destination)
    if dest.exists():
        raise FileExistsError(f"{dest} exists; choose a new directory")
    dest.mkdir(parents=True)
    copied: set[str] = set()
    files = size = 0
    for _ in range(10):  # until a listing finds nothing new
        store._fresh()
        found = [str(p) for p in store.fs.glob(f"{store.root}/kind=*/run_id=*/*.parquet")]
        new = [p for p in found if p not in copied]
        if not new:
            break
        copied.update(new)
        for target in _fetch(store, new, dest):
            files += 1
            size += target.stat().st_size
    for sealed in dest.glob(f"kind=*/run_id=*/{SEALED}"):  # sealed during the copy
        for part in sealed.parent.glob("part-*.parquet"):
            files -= 1
            size -= part.stat().st_size
            part.unlink()
    return files, size


BACKUP_BATCH = 64
"""Objects fetched at once by a backup of an object store (concurrently, by s3fs)."""


def _fetch(store: SeriesStore, paths: list[str], dest: Path) -> Iterator[Path]:
    """Copy ``paths`` under ``dest`` (each at its path below the store's root); yields each
    copy made, leaving out what was sealed away meanwhile. An object store's files come
    ``BACKUP_BATCH`` at a time in concurrent requests, not one after another."""
    step = BACKUP_BATCH if store.object_store else 1
    for i in range(0, len(paths), step):
        group = paths[i:i + step]
        blobs = store.fs.cat(group, on_error="return") if store.object_store else {}
        for path in group:
            target = dest / path[len(store.root) + 1:]
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                if not store.object_store:
                    store.fs.get_file(path, str(target))
                else:
                    blob = blobs.get(path, FileNotFoundError(path))
                    if isinstance(blob, BaseException):
                        raise blob
                    target.write_bytes(blob)
            except FileNotFoundError:  # sealed away meanwhile
                continue
            yield target


def backup_path(database_backup: str) -> str:
    """Where ``vsl-lab db backup PATH`` puts the series: ``<PATH without suffix>.series``,
    which is where a server pointed at the copy looks by default."""
    return default_url(f"sqlite:///{database_backup}")


def backup_beside(series_url: str, database_backup: str) -> str:
    """``vsl-lab db backup PATH``'s part for the series: copy them to ``backup_path(PATH)``;
    returns the line to print."""
    dest = backup_path(database_backup)
    files, size = backup(SeriesStore(series_url), dest)
    return f"backed up the run series ({files} files, {size} bytes) to {dest}"


def restore_beside(series_url: str, database_backup: str) -> str:
    """``vsl-lab db restore PATH``'s part: replace the store's contents with the series
    backed up beside ``PATH``; returns the line to print."""
    source = Path(backup_path(database_backup))
    if not source.is_dir():
        return f"no run series beside the backup ({source}); the store is left as it was"
    store = SeriesStore(series_url)
    for kind, run_id in list(store.runs()):
        store.delete_run(kind, run_id)
    files = 0
    for path in sorted(source.glob("kind=*/run_id=*/*.parquet")):
        target = f"{store.root}/{path.relative_to(source).as_posix()}"
        store.fs.makedirs(target.rsplit("/", 1)[0], exist_ok=True)
        store.fs.put_file(str(path), target)
        files += 1
    return f"restored {files} run series files from {source} into {series_url}"
