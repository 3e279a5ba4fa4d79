"""Goal assignment for interchangeable vehicles (mission key ``assign_goals: true``).

When it does not matter which vehicle takes which goal (formation changes, drone shows), the
goals are permuted to minimise the sum of squared travel distances::

    min_sigma  sum_i ||g_sigma(i) - s_i||^2

solved exactly by the Hungarian method (``scipy.optimize.linear_sum_assignment``). With this
assignment, synchronised straight-line motions are collision-free whenever starts and goals are
spaced at least ``2 sqrt(2) R`` apart (Turpin, Michael & Kumar, "CAPT", 2014); SCP then only has
to repair what the limits and tighter spacings leave.
"""

from __future__ import annotations

import numpy as np

from groundstation.arrays import FloatArray, IntArray


def assign_goals(starts_m: FloatArray, goals_m: FloatArray, scale: FloatArray | None = None) -> IntArray:
    """``assignment[i]``: index of the goal vehicle ``i`` flies to (minimum sum of squared distances,
    measured in the metric ``diag(scale)`` when given)."""
    e = np.ones(3) if scale is None else np.asarray(scale, float)
    s = np.asarray(starts_m, float) * e
    g = np.asarray(goals_m, float) * e
    cost = np.sum(s * s, axis=1)[:, None] + np.sum(g * g, axis=1)[None, :] - 2.0 * s @ g.T
    from scipy.optimize import linear_sum_assignment  # 0.1 s to import: only where goals are assigned

    rows, cols = linear_sum_assignment(cost)
    out = np.empty(len(s), dtype=int)
    out[rows] = cols
    return out
