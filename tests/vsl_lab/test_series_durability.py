"""A run's series survive the device: chunks and the sealed file are fsynced (file, then the
rename, then its directory) before they count or the chunks go; a device that fails on
write-back (fsync → EIO, emulated in-process: no failing block device here) leaves a run
``failed`` with the reason or readable from its chunks, never ``completed`` without its data;
a full disk (a real ``write()`` refused by the kernel: RLIMIT_FSIZE) leaves no temporary files.
"""

from __future__ import annotations

import errno
import io
import os
import re
import sqlite3
import stat
import subprocess
import sys
import textwrap
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tests.vsl_lab.conftest import wait_item
from vsl import simulate_motion
from vsl.sim import CHANNELS, MotionExperiment
from vsl_lab.services.artifacts import SeriesStore

API = "/api/v1"
PARTS = ["a_rad", "b_m"]
SEALED_TMP = re.compile(r"^\.run\.parquet\.[0-9a-f]+\.tmp$")
REAL_FSYNC = os.fsync
pytestmark = pytest.mark.skipif(not Path("/proc/self/fd").is_dir(),
                                reason="names an fd's file through /proc (Linux)")


def _fd_path(fd: int) -> str:
    return os.readlink(f"/proc/self/fd/{fd}")


def _under(path: str, root: str) -> bool:
    return path == root or path.startswith(root + os.sep)


class Recorder:
    """Records, in order, the fsyncs, renames and removals under ``root`` (fsync's file named
    through /proc, as the kernel has it); ``on_replace`` runs at each rename into place."""

    def __init__(self, root: str, monkeypatch: pytest.MonkeyPatch,
                 on_replace: Callable[[str], None] | None = None) -> None:
        self.root, self.on_replace = os.path.realpath(root), on_replace
        self.events: list[tuple[str, str]] = []
        self.lock = threading.Lock()
        real_replace, real_remove, real_unlink = os.replace, os.remove, os.unlink

        def fsync(fd: int) -> None:
            self._note("fsync", _fd_path(fd))
            REAL_FSYNC(fd)

        def replace(src: str, dst: str) -> None:
            real_replace(src, dst)
            self._note("replace", os.path.realpath(dst), os.path.basename(src))
            if self.on_replace is not None and _under(os.path.realpath(dst), self.root):
                self.on_replace(os.path.realpath(dst))

        def remove(path: str) -> None:
            self._note("remove", os.path.realpath(path))
            real_remove(path)

        def unlink(path: str) -> None:
            self._note("remove", os.path.realpath(path))
            real_unlink(path)

        monkeypatch.setattr(os, "fsync", fsync)
        monkeypatch.setattr(os, "replace", replace)
        monkeypatch.setattr(os, "remove", remove)
        monkeypatch.setattr(os, "unlink", unlink)

    def _note(self, op: str, path: str, src: str = "") -> None:
        if _under(path, self.root):
            with self.lock:
                self.events.append((op, path if not src else f"{src} -> {path}"))

    def index(self, op: str, match: Callable[[str], bool], after: int = -1) -> int:
        for k, (o, p) in enumerate(self.events):
            if k > after and o == op and match(p):
                return k
        raise AssertionError(f"no {op} matching after event {after}: {self.events}")


def _assert_seal_order(rec: Recorder, run_dir: str, parts: list[str]) -> None:
    """fsync(the sealed file's temporary) → rename to run.parquet → fsync(its directory) →
    only then each chunk removed."""
    sealed = os.path.join(run_dir, "run.parquet")
    i_file = rec.index("fsync", lambda p: SEALED_TMP.match(os.path.basename(p)) is not None)
    i_rename = rec.index("replace", lambda p: p.endswith(f" -> {sealed}")
                         and SEALED_TMP.match(p.split(" -> ")[0]) is not None, i_file)
    i_dir = rec.index("fsync", lambda p: p == run_dir, i_rename)
    removed = {p: k for k, (o, p) in enumerate(rec.events) if o == "remove"}
    for part in parts:
        assert part in removed, f"{part} was not removed: {rec.events}"
        assert removed[part] > i_dir, f"{part} removed before the seal was durable: " \
                                      f"{rec.events}"


def _samples(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((n, len(PARTS))).astype(np.float32)


def _same_bits(got: np.ndarray, want: np.ndarray) -> None:
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.asarray(got, np.float32).view(np.uint32),
                                  np.asarray(want, np.float32).view(np.uint32))


def _store_with_parts(tmp_path: Path, data: np.ndarray, run_id: int = 1,
                      rows: int = 300) -> tuple[SeriesStore, str, list[str]]:
    store = SeriesStore(str(tmp_path / "series"), row_group_rows=256)
    for start in range(0, data.shape[0], rows):
        store.write_part("motion", run_id, start, PARTS, data[start:start + rows])
    run_dir = os.path.realpath(store.run_dir("motion", run_id))
    return store, run_dir, [os.path.realpath(p) for _, p in store.files("motion", run_id).parts]


# -- the store: what is fsynced, and in which order -------------------------------------------
@pytest.mark.safety
@pytest.mark.parametrize("from_memory", [False, True])
def test_a_seal_fsyncs_the_file_renames_fsyncs_the_directory_and_only_then_removes_chunks(
        tmp_path, monkeypatch, from_memory):
    data = _samples(1000, 1)
    store, run_dir, parts = _store_with_parts(tmp_path, data)
    rec = Recorder(str(tmp_path / "series"), monkeypatch)
    store.seal("motion", 1, PARTS, len(data), data if from_memory else None)
    _assert_seal_order(rec, run_dir, parts)
    found = store.files("motion", 1)
    assert found.sealed is not None and found.parts == []
    _same_bits(store.read_all("motion", 1, len(data), PARTS), data)


@pytest.mark.safety
def test_a_chunk_is_fsynced_with_its_directory_and_new_directories_in_their_parents(
        tmp_path, monkeypatch):
    root = os.path.realpath(tmp_path / "series")
    os.makedirs(root)
    rec = Recorder(root, monkeypatch)
    store = SeriesStore(root)
    store.write_part("motion", 3, 0, PARTS, _samples(10, 2))
    run_dir = os.path.realpath(store.run_dir("motion", 3))
    kind_dir = os.path.dirname(run_dir)
    part = os.path.join(run_dir, "part-000000000000.parquet")
    i_file = rec.index("fsync", lambda p: os.path.basename(p).startswith(".part-0"))
    i_rename = rec.index("replace", lambda p: p.endswith(f" -> {part}"), i_file)
    rec.index("fsync", lambda p: p == run_dir, i_rename)
    # kind=motion/ made in the root, run_id=3/ in kind=motion/: both entries on the device
    i_root = rec.index("fsync", lambda p: p == root)
    i_kind = rec.index("fsync", lambda p: p == kind_dir)
    assert i_root < i_kind < i_file


# -- the store: a device that fails to write back --------------------------------------------
def _eio_on(monkeypatch: pytest.MonkeyPatch, fails: Callable[[str], bool]) -> None:
    def fsync(fd: int) -> None:
        if fails(_fd_path(fd)):
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        REAL_FSYNC(fd)
    monkeypatch.setattr(os, "fsync", fsync)


@pytest.mark.safety
@pytest.mark.parametrize("from_memory", [False, True])
@pytest.mark.parametrize("failing", ["file", "directory"])
def test_a_seal_that_meets_an_io_error_raises_and_keeps_every_chunk(
        tmp_path, monkeypatch, from_memory, failing):
    """EIO from the sealed file's fsync, or from its directory's after the rename: the seal
    raises, no run.parquet and no temporary file is left, every chunk is there and reads."""
    data = _samples(1000, 3)
    store, run_dir, parts = _store_with_parts(tmp_path, data)

    def fails(path: str) -> bool:
        if failing == "file":
            return SEALED_TMP.match(os.path.basename(path)) is not None
        return path == run_dir and os.path.exists(os.path.join(run_dir, "run.parquet"))
    _eio_on(monkeypatch, fails)
    with pytest.raises(OSError) as raised:
        store.seal("motion", 1, PARTS, len(data), data if from_memory else None)
    assert raised.value.errno == errno.EIO
    assert sorted(os.listdir(run_dir)) == sorted(os.path.basename(p) for p in parts)
    _same_bits(store.read_all("motion", 1, len(data), PARTS), data)
    monkeypatch.setattr(os, "fsync", REAL_FSYNC)  # the device is back: the next seal tidies
    store.seal("motion", 1, PARTS, len(data))
    assert os.listdir(run_dir) == ["run.parquet"]
    _same_bits(store.read_all("motion", 1, len(data), PARTS), data)


@pytest.mark.safety
def test_a_chunk_that_meets_an_io_error_raises_and_leaves_nothing(tmp_path, monkeypatch):
    data = _samples(600, 4)
    store, run_dir, parts = _store_with_parts(tmp_path, data)
    _eio_on(monkeypatch, lambda path: _under(path, run_dir))
    with pytest.raises(OSError) as raised:
        store.write_part("motion", 1, 600, PARTS, _samples(300, 5))
    assert raised.value.errno == errno.EIO
    assert sorted(os.listdir(run_dir)) == sorted(os.path.basename(p) for p in parts)


@pytest.mark.safety
def test_a_sealed_object_that_comes_back_short_keeps_the_chunks(tmp_path, monkeypatch):
    """fsspec stores (memory:// here, s3:// in test_series_s3): no fsync, so the sealed
    object's size is read back, and a short one is removed and the chunks kept."""
    store = SeriesStore(f"memory://vsl-durable-{tmp_path.name}", row_group_rows=256)
    data = _samples(900, 6)
    for start in range(0, 900, 300):
        store.write_part("motion", 1, start, PARTS, data[start:start + 300])
    real_pipe = store.fs.pipe_file

    def short(path: str, value: bytes, **kw: object) -> None:
        real_pipe(path, value[:-7] if path.endswith("run.parquet") else value, **kw)
    monkeypatch.setattr(store.fs, "pipe_file", short)
    with pytest.raises(OSError, match=r"kept .* bytes"):
        store.seal("motion", 1, PARTS, 900, data)
    found = store.files("motion", 1)
    assert found.sealed is None and [s for s, _ in found.parts] == [0, 300, 600]
    _same_bits(store.read_all("motion", 1, 900, PARTS), data)
    store.delete_run("motion", 1)


FULL_DISK = textwrap.dedent("""
    import os, resource, signal, sys
    import numpy as np
    from vsl_lab.services.artifacts import SeriesStore
    store = SeriesStore(sys.argv[1])
    data = np.arange(2 * 6000, dtype=np.float32).reshape(6000, 2)
    store.write_part("motion", 1, 0, ["a", "b"], data[:3000])
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    for name, write in (("small chunk", lambda: store.write_part("motion", 1, 3000, ["a", "b"],
                                                                 data[3000:3001])),
                        ("chunk", lambda: store.write_part("motion", 1, 3000, ["a", "b"],
                                                           data[3000:])),
                        ("seal", lambda: store.seal("motion", 1, ["a", "b"], 3000)),
                        ("seal from memory", lambda: store.seal("motion", 1, ["a", "b"], 3000,
                                                                data[:3000]))):
        try:
            write()
        except OSError as exc:
            print(name, "refused:", exc.errno)
        else:
            print(name, "stored")
    print(*sorted(os.listdir(store.run_dir("motion", 1))))
""")


def test_a_full_disk_refuses_the_write_and_leaves_no_temporary_file(tmp_path):
    """The kernel refuses every write (RLIMIT_FSIZE = 0: EFBIG, as ENOSPC would), in a process
    of its own: the chunks and the seal raise, and the directory holds the first chunk only."""
    root = tmp_path / "series"
    out = subprocess.run([sys.executable, "-c", FULL_DISK, str(root)], capture_output=True,
                         text=True, timeout=120, env=os.environ)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[:4] == [f"{w} refused: {errno.EFBIG}"
                         for w in ("small chunk", "chunk", "seal", "seal from memory")], out
    assert lines[4] == "part-000000000000.parquet", out


# -- whole runs through the app, on an emulated failing device --------------------------------
class WriteBackDevice:
    """The series store's device: every ``write()`` lands in the page cache; what an fsync
    flushed (the file as it was then) survives a remount, the rest reads back as zeros (as a
    device that fails on write-back leaves it). ``fails(path, n)`` (the n-th fsync under the
    root) says which fsyncs report EIO."""

    def __init__(self, root: str, fails: Callable[[str, int], bool]) -> None:
        self.root, self.fails = os.path.realpath(root), fails
        self.durable: set[tuple[int, int, int]] = set()
        self.calls = 0
        self.lock = threading.Lock()

    def fsync(self, fd: int) -> None:
        path = _fd_path(fd)
        if not _under(path, self.root):
            REAL_FSYNC(fd)
            return
        with self.lock:
            self.calls += 1
            n = self.calls
        if self.fails(path, n):
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        REAL_FSYNC(fd)
        st = os.fstat(fd)
        if stat.S_ISREG(st.st_mode):
            with self.lock:
                self.durable.add((st.st_ino, st.st_mtime_ns, st.st_size))

    def remount(self) -> list[str]:
        """Zero what was never flushed; returns the files zeroed."""
        zeroed = []
        for folder, _, names in os.walk(self.root):
            for name in names:
                path = os.path.join(folder, name)
                st = os.stat(path)
                if (st.st_ino, st.st_mtime_ns, st.st_size) not in self.durable:
                    with open(path, "r+b") as f:
                        f.write(bytes(st.st_size))
                    zeroed.append(path)
        return zeroed


def _series_root(settings) -> str:  # type: ignore[no-untyped-def]
    from vsl_lab.services.artifacts import default_url
    return settings.artifacts_url or default_url(settings.database_url)


def _npz(client, run_id: int) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    r = client.get(f"{API}/runs/{run_id}/series", params={"format": "npz"})
    assert r.status_code == 200, r.text
    with np.load(io.BytesIO(r.content)) as z:
        return {k: z[k] for k in z.files}


def _motion(client, seed: int) -> tuple[dict, dict]:  # type: ignore[no-untyped-def]
    item = client.post(f"{API}/queue/items", json={"kind": "motion", "seed": seed})
    assert item.status_code == 201, item.text
    done = wait_item(client, item.json()["id"], timeout_s=180)
    return done, client.get(f"{API}/runs/{done['run_id']}").json()


def _seal_dir_fails(path: str, n: int) -> bool:
    return os.path.basename(path).startswith("run_id=") and \
        os.path.exists(os.path.join(path, "run.parquet"))


SCENARIOS: dict[str, tuple[Callable[[str, int], bool], str]] = {
    "dead from the start": (lambda path, n: True, "failed, nothing"),
    "dies mid-run": (lambda path, n: n > 12, "failed, some"),
    "fails at the seal": (lambda path, n: SEALED_TMP.match(os.path.basename(path)) is not None,
                          "completed, all"),
    "fails at the seal's directory": (_seal_dir_fails, "completed, all"),
}


@pytest.mark.safety
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_a_device_failing_on_write_back_never_leaves_a_completed_run_without_its_data(
        client, settings, monkeypatch, scenario):
    """After the run ended the device is "remounted" (what was not flushed reads as zeros):
    the run is ``failed`` with the I/O error named, or completed, and either way its series
    answers exactly the core's samples it counts (an independent simulation of the spec)."""
    fails, expected = SCENARIOS[scenario]
    device = WriteBackDevice(_series_root(settings), fails)
    monkeypatch.setattr(os, "fsync", device.fsync)
    done, run = _motion(client, seed=4)
    monkeypatch.setattr(os, "fsync", REAL_FSYNC)
    device.remount()
    ref = simulate_motion(MotionExperiment(seed=4)).data.astype(np.float32)
    n = run["n_samples"]
    assert done["state"] in ("completed", "failed"), done
    if done["state"] == "completed":
        assert n == ref.shape[0], run
    else:
        assert "Input/output error" in (done["error"] or ""), done
        assert "series store" in done["error"], done  # where to look
    got = _npz(client, run["id"])
    np.testing.assert_allclose(got["t_s"], np.arange(n) / run["sample_rate_hz"])
    for k, name in enumerate(CHANNELS):
        _same_bits(got[name], ref[:n, k])
    state, amount = expected.split(", ")
    assert done["state"] == state, done
    assert {"nothing": n == 0, "some": 0 < n < ref.shape[0], "all": n == ref.shape[0]}[amount]
    run_dir = Path(_series_root(settings)) / "kind=motion" / f"run_id={run['id']}"
    left = sorted(p.name for p in run_dir.iterdir()) if run_dir.exists() else []
    assert not [f for f in left if f.endswith(".tmp")], left


@pytest.mark.safety
def test_a_run_counts_a_chunk_only_once_durable_and_ends_only_after_its_seal(
        client, settings, monkeypatch):
    """On a sound device: each chunk is renamed into place before the database counts it, the
    sealed file is fsynced, renamed and its directory fsynced while the run is still running,
    and only then are the chunks removed and the run completed."""
    db = settings.database_url.removeprefix("sqlite:///")
    root = os.path.realpath(_series_root(settings))
    seen: list[tuple[str, str, int]] = []

    def on_replace(dst: str) -> None:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
            status, n = con.execute("SELECT status, n_samples FROM runs ORDER BY id DESC "
                                    "LIMIT 1").fetchone()
        seen.append((os.path.basename(dst), status, int(n)))

    if not settings.database_url.startswith("sqlite"):
        pytest.skip("reads the run's row through sqlite3")
    rec = Recorder(root, monkeypatch, on_replace)
    done, run = _motion(client, seed=5)
    assert done["state"] == "completed", done
    assert seen and seen[-1][0] == "run.parquet"
    for name, status, n in seen[:-1]:  # a chunk in place: counted up to its first row at most
        assert status == "running" and n <= int(name[5:17]), seen
    assert seen[-1][1] == "running", seen  # sealed while running, counted after (all rows)
    assert seen[-1][2] < run["n_samples"], seen  # the rows sealed from memory not yet counted
    run_dir = os.path.join(root, "kind=motion", f"run_id={run['id']}")
    parts = [os.path.join(run_dir, name) for name, _, _ in seen[:-1]]
    _assert_seal_order(rec, run_dir, parts)
