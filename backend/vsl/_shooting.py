"""Per-window normal equations of the multiple-shooting fit (:mod:`vsl.output_error`): the
windows' sums of Jᵀ J and Jᵀ r over their samples, as batched products."""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class Windows(Protocol):
    """A run cut into windows: ``starts`` (first sample of each), ``lengths`` (samples)."""

    starts: NDArray[np.int64]
    lengths: NDArray[np.int64]


def window_products(a: FloatArray, b: FloatArray, run: Windows) -> FloatArray:
    """Σ over each window's samples and channels of aᵀb (windows × p × q) for a (n × channels
    × p) and b (n × channels × q): one batched product over the windows (all but the last are
    ``lengths[0]`` samples long) instead of one per sample."""
    n_win, size = len(run.starts), int(run.lengths[0])
    full = n_win if run.lengths[-1] == size else n_win - 1
    split = full * size
    a_w = a[:split].reshape(full, -1, a.shape[-1])
    b_w = b[:split].reshape(full, -1, b.shape[-1])
    out = np.matmul(a_w.transpose(0, 2, 1), b_w)
    if full < n_win:
        tail = a[split:].reshape(-1, a.shape[-1]).T @ b[split:].reshape(-1, b.shape[-1])
        out = np.concatenate([out, tail[None]])
    return np.asarray(out)


def window_inverse(jx: FloatArray, run: Windows) -> FloatArray:
    """(JᵀJ)⁻¹ of each window's states (windows × 4 × 4), regularised by a hair."""
    g = window_products(jx, jx, run)
    tr = np.trace(g, axis1=1, axis2=2)[:, None, None]
    return np.asarray(np.linalg.inv(g + 1e-12 * tr * np.eye(4)))
