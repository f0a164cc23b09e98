"""Statistics of a least-squares fit: standard errors with autocorrelated residuals, and which
parameters a Jacobian cannot determine (used by :mod:`vsl.identify`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def hac_covariance(jac: FloatArray, res: FloatArray, blocks: list[tuple[int, int]],
                    n_channels: int) -> tuple[FloatArray, FloatArray]:
    """Newey–West covariance of least-squares estimates with autocorrelated residuals.

    ``blocks`` are the row ranges of the runs; rows are time-major (all channels of a sample
    together). Returns the covariance and the bread JᵀJ.
    """
    p = jac.shape[1]
    bread = jac.T @ jac
    meat = np.zeros((p, p))
    for a, b in blocks:
        t = (b - a) // n_channels
        g = np.einsum("tcp,tc->tp", jac[a:b].reshape(t, n_channels, p),
                      res[a:b].reshape(t, n_channels))
        gc = g - g.mean(axis=0)
        spec = np.fft.rfft(gc, n=2 * t, axis=0)
        acov = np.fft.irfft(spec * spec.conj(), axis=0)[:t]
        rho = acov / np.maximum(acov[0], 1e-300)
        # bandwidth by Sokal's automatic window: the smallest M with M ≥ 3 τ(M), τ the
        # integrated autocorrelation time of the scores (oscillating correlations cancel in it)
        tau = 1.0 + 2.0 * np.cumsum(rho[1:t // 4], axis=0)
        ok = np.arange(1, tau.shape[0] + 1)[:, None] >= 3.0 * tau
        window = [int(np.argmax(ok[:, j])) + 1 if ok[:, j].any() else t // 4
                  for j in range(p)]
        lags = min(t // 4, 2 * max(window))
        meat += g.T @ g
        for lag in range(1, lags + 1):
            w = 1.0 - lag / (lags + 1.0)
            c = g[lag:].T @ g[:-lag]
            meat += w * (c + c.T)
    inv = np.linalg.pinv(bread)
    return inv @ meat @ inv, bread


def null_space_names(jac: FloatArray, names: list[str]) -> dict[str, str]:
    """Names whose Jacobian column vanishes or that lie in its numerical null space."""
    norms = np.linalg.norm(jac, axis=0)
    out: dict[str, str] = {}
    top = float(np.max(norms)) if norms.size else 0.0
    for name, nrm in zip(names, norms, strict=True):
        if not nrm > 1e-9 * top or top == 0.0:
            out[name] = "it does not change any measured channel of these runs"
    keep = [i for i, n in enumerate(names) if n not in out]
    if len(keep) > 1:
        unit = jac[:, keep] / norms[keep]
        _, sv, vt = np.linalg.svd(unit, full_matrices=False)
        for s, v in zip(sv, vt, strict=True):
            if s < 1e-6 * sv[0]:
                involved = [names[keep[i]] for i in np.nonzero(np.abs(v) > 0.2)[0]]
                for n in involved:
                    others = [o for o in involved if o != n]
                    out.setdefault(n, "these runs only determine a combination of it with "
                                   + ", ".join(others))
    return out


def blocks_of(measured: list[FloatArray]) -> list[tuple[int, int]]:
    """Row ranges of each run's block in the stacked residual vector."""
    out, a = [], 0
    for m in measured:
        out.append((a, a + m.size))
        a += m.size
    return out
