"""Argument checks shared by the numerical core: each error names the argument and the value."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


class InvalidParameter(ValueError):
    """An invalid argument or field of the core: ``name`` is the argument's name (as the
    caller wrote it, e.g. ``"kp"`` of ``ControllerGains``), the message says what is allowed."""

    def __init__(self, name: str, message: str) -> None:
        super().__init__(message)
        self.name = name


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise ``ValueError`` naming ``name`` if not finite."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InvalidParameter(name, f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise InvalidParameter(name, f"{name} must be finite, got {v}")
    return v


def check_positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float if finite and > 0 (≥ 0 with ``allow_zero``)."""
    v = check_finite(name, value)
    if v < 0 or (v == 0 and not allow_zero):
        bound = "≥ 0" if allow_zero else "> 0"
        raise InvalidParameter(name, f"{name} must be {bound}, got {v}")
    return v


def check_in_range(
    name: str,
    value: Any,
    low: float,
    high: float,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Return ``value`` if it lies in the interval; the message gives the interval."""
    v = check_finite(name, value)
    below = v <= low if low_open else v < low
    above = v >= high if high_open else v > high
    if below or above:
        lb = "(" if low_open else "["
        hb = ")" if high_open else "]"
        raise InvalidParameter(name, f"{name} must be in {lb}{low}, {high}{hb}, got {v}")
    return v


def finite_array(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Return ``value`` as a float64 array, or raise if it is empty of meaning (NaN, inf)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidParameter(name, f"{name} must be numeric, got {value!r}") from exc
    if not np.all(np.isfinite(arr)):
        raise InvalidParameter(name, f"{name} must be finite everywhere (found NaN or infinity)")
    return arr


def state_vector(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """A finite array whose last axis has length 2 ([q1, q2] or their rates)."""
    arr = finite_array(name, value)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise InvalidParameter(
            name, f"{name} must have a last axis of length 2, got shape {arr.shape}")
    return arr
