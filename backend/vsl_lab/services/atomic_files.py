"""Files that appear whole or not at all: a local file written under a hidden temporary
name and renamed into place, an object put in one PUT once written (the series store's
writes: ``services.artifacts``)."""

from __future__ import annotations

import io
import os
import uuid
from typing import Any

from fsspec import AbstractFileSystem


class AtomicObject:
    """Write into memory, then put the object in one PUT (atomic on an object store), and
    only if the writing ended without an exception: an fsspec file object would upload what
    it holds when an exception closes it (a truncated part, or an empty sealed file that
    readers would prefer to the chunks)."""

    def __init__(self, fs: AbstractFileSystem, path: str) -> None:
        self.fs, self.path = fs, path
        self.f = io.BytesIO()

    def __enter__(self) -> Any:
        return self.f

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is None:
            self.fs.pipe_file(self.path, self.f.getvalue())
        self.f.close()


class AtomicLocalFile:
    """Write to a hidden temporary name beside ``path``, then rename it into place."""

    def __init__(self, path: str) -> None:
        self.path = path
        head, name = os.path.split(path)
        self.tmp = os.path.join(head, f".{name}.{uuid.uuid4().hex}.tmp")
        for attempt in range(3):
            try:
                self.f = open(self.tmp, "wb")  # closed in __exit__
                break
            except FileNotFoundError:  # a sweep removed the (empty) directory just now
                if attempt == 2:
                    raise
                os.makedirs(head, exist_ok=True)

    def __enter__(self) -> Any:
        return self.f

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        self.f.close()
        if exc_type is None:
            os.replace(self.tmp, self.path)
        else:
            os.unlink(self.tmp)
