"""numba's ``njit`` with an on-disk cache keyed by the source of every compiled module.

numba's own cache is keyed per file and does not notice when a function it inlined from
another file changed (``run_motion`` calls ``controller_step`` from ``control.py``), so a stale
loop could run after an edit. Putting the cache in a directory named by a hash of the package's
sources makes any edit start a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba


def _cache_dir() -> str:
    digest = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for path in sorted(here.glob("*.py")):  # any module may hold or call compiled code
        digest.update(path.read_bytes())
    digest.update(numba.__version__.encode())
    base = os.environ.get("VSL_NUMBA_CACHE_DIR") or os.path.join(
        os.path.expanduser("~"), ".cache", "vsl-lab", "numba"
    )
    return os.path.join(base, digest.hexdigest()[:16])


numba.config.CACHE_DIR = _cache_dir()  # type: ignore[attr-defined]


def njit(func: Callable[..., Any]) -> Any:
    """Compile ``func`` in nopython mode with the on-disk cache; ``.py_func`` is the original."""
    return numba.njit(cache=True)(func)
