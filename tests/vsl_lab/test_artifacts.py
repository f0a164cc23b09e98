"""The artifact store: exact float32 round trips, range and decimation reads against numpy
slicing, crash states (chunks past the committed count, a seal cut short), any fsspec URL."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from vsl_lab.services.artifacts import SeriesStore, backup, default_url

CHANNELS = ["a_rad", "b_m", "c_n"]


def _samples(n: int, seed: int) -> np.ndarray:
    """float32 rows with the awkward values too: NaN, -0, subnormals, ±inf, the extremes."""
    rng = np.random.default_rng(seed)
    data = rng.standard_normal((n, len(CHANNELS))).astype(np.float32)
    special = np.array([np.nan, -0.0, 1e-45, -1e-40, np.inf, -np.inf, np.finfo(np.float32).max,
                        np.finfo(np.float32).tiny], dtype=np.float32)
    flat = data.reshape(-1)
    flat[rng.integers(0, flat.size, special.size * 3)] = np.tile(special, 3)
    return data


def _write_parts(store: SeriesStore, data: np.ndarray, run_id: int, seed: int) -> None:
    rng = random.Random(seed)
    start = 0
    while start < data.shape[0]:
        n = rng.randint(1, 700)
        store.write_part("motion", run_id, start, CHANNELS, data[start:start + n])
        start += n


def _same_bits(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == np.float32 and a.shape == b.shape
    np.testing.assert_array_equal(a.view(np.uint32), b.astype(np.float32).view(np.uint32))


@pytest.mark.parametrize("url", ["dir", "file", "memory"])
def test_round_trip_is_exact_on_any_fsspec_url(tmp_path, url):
    location = {"dir": str(tmp_path / "s"), "file": f"file://{tmp_path / 's'}",
                "memory": f"memory://vsl-test-{tmp_path.name}"}[url]
    store = SeriesStore(location, row_group_rows=1000)
    data = _samples(4321, 1)
    _write_parts(store, data, 7, 1)
    _same_bits(store.read_all("motion", 7, len(data), CHANNELS), data)  # chunks
    store.seal("motion", 7, CHANNELS, len(data))
    found = store.files("motion", 7)
    assert found.sealed is not None and found.parts == []
    _same_bits(store.read_all("motion", 7, len(data), CHANNELS), data)  # sealed
    store.write_run("impact", 8, CHANNELS, data)
    _same_bits(store.read_all("impact", 8, len(data), CHANNELS), data)
    assert sorted(store.runs()) == [("impact", 8), ("motion", 7)]


@pytest.mark.parametrize("sealed", [False, True])
def test_range_and_decimation_reads_equal_numpy_slicing(tmp_path, sealed):
    store = SeriesStore(str(tmp_path / "s"), row_group_rows=512)
    data = _samples(5000, 2)
    _write_parts(store, data, 1, 2)
    if sealed:
        store.seal("motion", 1, CHANNELS, len(data))
        assert pq.ParquetFile(store.files("motion", 1).sealed).metadata.num_row_groups == 10
    rng = random.Random(3)
    for _ in range(200):
        n = rng.choice([len(data), rng.randint(0, len(data))])  # the committed count
        i0 = rng.randint(0, n)
        i1 = rng.randint(i0, len(data) + 10)
        dec = rng.choice([1, 2, 3, 7, 100, 4999, 10**6])
        cols = rng.sample(CHANNELS, rng.randint(1, len(CHANNELS)))
        got = store.read("motion", 1, n, i0, i1, dec, cols)
        want = data[i0:min(i1, n):dec][:, [CHANNELS.index(c) for c in cols]]
        _same_bits(got, want)


def test_chunks_past_the_committed_count_are_never_read(tmp_path):
    """A crash between storing a chunk and counting it in the database: the chunk is on disk
    but the database's n_samples does not include it, and neither do reads or the seal."""
    store = SeriesStore(str(tmp_path / "s"))
    data = _samples(1500, 4)
    for start in (0, 500, 1000):
        store.write_part("motion", 3, start, CHANNELS, data[start:start + 500])
    _same_bits(store.read_all("motion", 3, 1000, CHANNELS), data[:1000])
    store.seal("motion", 3, CHANNELS, 1000)
    assert pq.ParquetFile(store.files("motion", 3).sealed).metadata.num_rows == 1000


def test_a_seal_cut_short_reads_the_sealed_file_and_the_next_seal_tidies(tmp_path):
    store = SeriesStore(str(tmp_path / "s"))
    data = _samples(900, 5)
    store.write_part("motion", 4, 0, CHANNELS, data[:450])
    store.write_part("motion", 4, 450, CHANNELS, data[450:])
    parts = [p for _, p in store.files("motion", 4).parts]
    saved = {p: Path(p).read_bytes() for p in parts}
    store.seal("motion", 4, CHANNELS, 900)
    for p, raw in saved.items():  # as if killed after the sealed file, before the removal
        Path(p).write_bytes(raw)
    assert len(store.files("motion", 4).parts) == 2
    _same_bits(store.read_all("motion", 4, 900, CHANNELS), data)
    store.seal("motion", 4, CHANNELS, 900)
    assert store.files("motion", 4).parts == []


def test_half_written_files_are_invisible(tmp_path):
    """A chunk appears under its name only once complete (written beside, then renamed)."""
    store = SeriesStore(str(tmp_path / "s"))
    data = _samples(100, 6)
    store.write_part("motion", 5, 0, CHANNELS, data)
    directory = Path(store.run_dir("motion", 5))
    (directory / ".part-000000000100.parquet.0123.tmp").write_bytes(b"PAR1 torn")
    _same_bits(store.read_all("motion", 5, 100, CHANNELS), data)
    assert [s for s, _ in store.files("motion", 5).parts] == [0]


def test_a_new_run_clears_what_an_old_database_left_under_its_id(tmp_path):
    store = SeriesStore(str(tmp_path / "s"))
    store.write_run("motion", 6, CHANNELS, _samples(300, 7))
    store.begin_run("motion", 6)
    fresh = _samples(200, 8)
    store.write_part("motion", 6, 0, CHANNELS, fresh)
    _same_bits(store.read_all("motion", 6, 200, CHANNELS), fresh)


def test_default_location_is_beside_the_sqlite_file(tmp_path):
    assert default_url(f"sqlite:///{tmp_path / 'lab.sqlite3'}") == str(tmp_path / "lab.series")
    assert default_url("postgresql+psycopg://u@h/db") == str(Path("data") / "series")


def test_backup_copies_every_run_and_drops_chunks_a_seal_replaced(tmp_path):
    store = SeriesStore(str(tmp_path / "s"))
    a, b = _samples(700, 9), _samples(300, 10)
    store.write_run("motion", 1, CHANNELS, a)
    _write_parts(store, b, 2, 11)  # a run still being recorded
    Path(store.run_dir("motion", 1), "part-000000000000.parquet").write_bytes(
        Path(store.files("motion", 1).sealed or "").read_bytes())  # a seal cut short
    files, size = backup(store, str(tmp_path / "copy.series"))
    copy = SeriesStore(str(tmp_path / "copy.series"))
    _same_bits(copy.read_all("motion", 1, 700, CHANNELS), a)
    _same_bits(copy.read_all("motion", 2, 300, CHANNELS), b)
    assert copy.files("motion", 1).parts == []
    assert files == len(list((tmp_path / "copy.series").rglob("*.parquet")))
    assert size == sum(p.stat().st_size for p in (tmp_path / "copy.series").rglob("*.parquet"))
    with pytest.raises(FileExistsError):
        backup(store, str(tmp_path / "copy.series"))
