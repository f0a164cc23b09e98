"""Files that appear whole and durable, or not at all: a local file written under a hidden
temporary name, fsynced, renamed into place and its directory fsynced; an object put in one
PUT once written (the series store's writes: ``services.artifacts``)."""

from __future__ import annotations

import contextlib
import io
import os
import uuid
from typing import Any

from fsspec import AbstractFileSystem


class AtomicObject:
    """Write into memory, then put the object in one PUT (atomic on an object store), and
    only if the writing ended without an exception: an fsspec file object would upload what
    it holds when an exception closes it (a truncated part, or an empty sealed file that
    readers would prefer to the chunks).

    ``verify``: read the object's size back after the PUT and raise :class:`OSError` (the
    object removed) unless it is the size written. There is no fsync on an object store: a
    PUT that succeeded is stored (S3 answers only then, and reads after it see it), so the
    read-back guards against a store or gateway that answered but kept something else."""

    def __init__(self, fs: AbstractFileSystem, path: str, verify: bool = False) -> None:
        self.fs, self.path, self.verify = fs, path, verify
        self.f = io.BytesIO()
        self.size: int | None = None
        """Bytes written, once the object is in place."""

    def __enter__(self) -> Any:
        return self.f

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        try:
            if exc_type is None:
                data = self.f.getvalue()
                self.fs.pipe_file(self.path, data)
                if self.verify:
                    self._check(len(data))
                self.size = len(data)
        finally:
            self.f.close()

    def _check(self, expected: int) -> None:
        self.fs.invalidate_cache(self.path.rsplit("/", 1)[0])
        stored = int(self.fs.info(self.path).get("size") or 0)
        if stored != expected:
            with contextlib.suppress(FileNotFoundError):
                self.fs.rm_file(self.path)
            raise OSError(f"{self.path}: the store kept {stored} bytes of the {expected} "
                          "written; the object was removed")


class AtomicLocalFile:
    """Write to a hidden temporary name beside ``path``; on a clean exit flush and fsync it,
    rename it into place and fsync the directory, so that once the ``with`` block has ended
    the file is on the device under its name. Any failure (the body's, a write-back error
    from ``fsync``, a full disk at the last flush) removes the temporary file, and the file
    renamed into place if the directory's fsync failed and nothing was there before: the
    caller sees an exception and no new file."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.head, name = os.path.split(path)
        self.tmp = os.path.join(self.head, f".{name}.{uuid.uuid4().hex}.tmp")
        self.size: int | None = None
        """Bytes written, once the file is in place."""
        for attempt in range(3):
            try:
                self.f = open(self.tmp, "wb")  # closed in __exit__
                break
            except FileNotFoundError:  # a sweep removed the (empty) directory just now
                if attempt == 2:
                    raise
                makedirs_durable(self.head)

    def __enter__(self) -> Any:
        return self.f

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is not None:
            with contextlib.suppress(OSError):  # the body's error is the one to report
                self.f.close()
            _unlink(self.tmp)
            return
        placed = existed = False
        try:
            try:
                self.f.flush()
                os.fsync(self.f.fileno())
                size = self.f.tell()
            finally:
                self.f.close()
            existed = os.path.exists(self.path)
            os.replace(self.tmp, self.path)
            placed = True
            fsync_directory(self.head)
            self.size = size
        except BaseException:
            if not placed:
                _unlink(self.tmp)
            elif not existed:  # its name may not be on the device: take it back
                _unlink(self.path)
            raise


def fsync_directory(path: str) -> None:
    """fsync the directory ``path``: the names created, renamed or removed in it are then
    on the device."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def makedirs_durable(path: str) -> None:
    """``os.makedirs(path, exist_ok=True)``, each directory it creates then fsynced in its
    parent (so that the files renamed into it later are reachable after a crash)."""
    missing = []
    p = os.path.abspath(path)
    while not os.path.isdir(p):
        missing.append(p)
        parent = os.path.dirname(p)
        if parent == p:
            break
        p = parent
    if not missing:
        return
    os.makedirs(path, exist_ok=True)
    for created in reversed(missing):
        fsync_directory(os.path.dirname(created))


def _unlink(path: str) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
