"""Waiting for a condition, not for a time: one poll loop for the tests."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_for(probe: Callable[[], T], timeout_s: float, what: str, every_s: float = 0.05) -> T:
    """Call ``probe`` until it returns something truthy, and return that; an AssertionError
    naming ``what`` (and the last value) once ``timeout_s`` passed without it. The deadline
    only bounds how long a failure takes: make it generous."""
    deadline = time.monotonic() + timeout_s
    while True:
        got = probe()
        if got:
            return got
        if time.monotonic() >= deadline:
            raise AssertionError(f"{what} did not happen within {timeout_s} s (last: {got!r})")
        time.sleep(every_s)
