"""The multiple-shooting fit's per-window normal equations, against the per-sample sums."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from vsl._shooting import window_inverse, window_products


@pytest.mark.parametrize(("n", "window"), [(1000, 100), (1049, 100), (1070, 100), (37, 100)])
def test_window_products_are_the_sums_over_each_windows_samples(n: int, window: int) -> None:
    rng = np.random.default_rng(n)
    starts = np.arange(0, n, window)
    if starts.size > 1 and n - starts[-1] < window // 2:
        starts = starts[:-1]  # as vsl.output_error cuts a run: a short tail joins
    run = SimpleNamespace(starts=starts, lengths=np.diff(np.append(starts, n)))
    a, b = rng.normal(size=(n, 3, 4)), rng.normal(size=(n, 3, 2))
    oracle = np.add.reduceat(np.einsum("nci,ncj->nij", a, b), starts)
    assert np.allclose(window_products(a, b, run), oracle, rtol=1e-12, atol=1e-12)
    inv = window_inverse(a, run)
    gram = np.add.reduceat(np.einsum("nci,ncj->nij", a, a), starts)
    assert np.allclose(np.matmul(inv, gram), np.eye(4), atol=1e-8)
