"""Compiled exact HIC search over every pair of sample instants within the window.

For a start index i, every window [t_i, t_j] with j − i ≤ w is bounded by
(∫ a⁺)·(max a⁺)^1.5 over [t_i, t_{i+w}], since (∫a)^2.5 / Δ^1.5 = ∫a · (∫a / Δ)^1.5 and the mean
of a over the window cannot exceed its maximum. Start indices whose bound cannot beat the best
value found so far are skipped, and from a start the search stops at the window length where
(∫ a⁺)^2.5 / Δ^1.5 falls below the best; everything else is searched, so the result is exact.
"""

from __future__ import annotations

import numpy as np

from vsl._jit import njit


@njit
def hic_search(accel, dt, w):  # accel in g, dt in s, w = max samples per window
    n = accel.shape[0]
    cum = np.zeros(n)  # trapezoidal ∫a dt from t_0
    cum_pos = np.zeros(n)  # the same for a⁺ = max(a, 0), for the bound
    for k in range(1, n):
        cum[k] = cum[k - 1] + 0.5 * dt * (accel[k] + accel[k - 1])
        cum_pos[k] = cum_pos[k - 1] + 0.5 * dt * (max(accel[k], 0.0) + max(accel[k - 1], 0.0))
    # sliding maximum of a⁺ over [i, i + w] (monotone deque)
    win_max = np.zeros(n)
    dq = np.empty(n, dtype=np.int64)
    head, tail = 0, 0
    for i in range(n - 1, -1, -1):
        while tail > head and accel[dq[tail - 1]] <= accel[i]:
            tail -= 1
        dq[tail] = i
        tail += 1
        while dq[head] > i + w:
            head += 1
        win_max[i] = max(accel[dq[head]], 0.0)
    # visit start indices in decreasing order of their bound, so the best is found early
    bound = np.empty(n)
    for i in range(n):
        end = min(i + w, n - 1)
        bound[i] = (cum_pos[end] - cum_pos[i]) * win_max[i] ** 1.5
    order = np.argsort(-bound)
    inv_span15 = np.empty(w + 1)  # 1 / Δ^1.5 for Δ = k dt
    inv_span15[0] = 0.0
    for k in range(1, w + 1):
        inv_span15[k] = 1.0 / (k * dt * np.sqrt(k * dt))
    best, best_i, best_j = 0.0, 0, 0
    for r in range(n):
        i = order[r]
        if bound[i] <= best:
            break  # every remaining start is bounded by a value already reached
        end = min(i + w, n - 1)
        a_max = cum_pos[end] - cum_pos[i]
        amax15 = a_max * a_max * np.sqrt(a_max)
        for j in range(i + 1, end + 1):
            k = j - i
            if amax15 * inv_span15[k] <= best:
                break  # area ≤ a_max, so no longer window from i can win
            area = cum[j] - cum[i]
            if area > 0.0:
                value = area * area * np.sqrt(area) * inv_span15[k]
                if value > best:
                    best, best_i, best_j = value, i, j
    return best, best_i, best_j
