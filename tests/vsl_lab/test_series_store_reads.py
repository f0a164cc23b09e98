"""A read that races a seal: the chunks it listed are gone when it opens them, and it reads
the sealed file instead (real files; the seal is made to fall between listing and reading)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vsl_lab.services.artifacts import RunFiles, SeriesStore

NAMES = ["a", "b", "c"]


class SealsRightAfterListing(SeriesStore):
    """A store whose first listing of a run is followed at once by that run's seal, as a
    worker in another thread or process may do."""

    def __init__(self, url: str, n: int) -> None:
        super().__init__(url)
        self.n, self.sealed_once, self.listings = n, False, 0

    def files(self, kind: str, run_id: int) -> RunFiles:
        found = super().files(kind, run_id)
        self.listings += 1
        if not self.sealed_once:
            self.sealed_once = True
            self.seal(kind, run_id, NAMES, self.n)
        return found


@pytest.mark.parametrize("url", ["dir", "memory://race"])
def test_a_read_whose_chunks_a_seal_removed_reads_the_sealed_file(tmp_path: Path,
                                                                  url: str) -> None:
    data = np.random.default_rng(3).normal(size=(1000, 3)).astype(np.float32)
    store = SealsRightAfterListing(str(tmp_path / "s") if url == "dir" else url, len(data))
    store.begin_run("motion", 7)
    for start in range(0, 1000, 250):
        store.write_part("motion", 7, start, NAMES, data[start:start + 250])
    got = store.read("motion", 7, 1000, 100, 900, 3, ["c", "a"])
    np.testing.assert_array_equal(got.view(np.uint32), data[100:900:3][:, [2, 0]].view(np.uint32))
    assert store.listings == 3  # the read, the seal, the read again after the chunks vanished
    assert store.files("motion", 7) == RunFiles(f"{store.run_dir('motion', 7)}/run.parquet", [])
