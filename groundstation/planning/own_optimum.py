"""Each vehicle's own optimum in closed form, when no limit binds.

Without separation rows the SCP's first QP (``scp.py``, step 1) falls apart into one problem per
vehicle and axis (seed report eqs. 1-2, 8)::

    minimise    h sum_k a_k^2
    subject to  a_0 = 0,   v_K = h sum_k a_k = 0,   p_K - p_0 = h^2 sum_k (K - k - 1/2) a_k

plus the boxes on position, velocity, acceleration and jerk (eqs. 19-26). Without the boxes its
solution is the minimum-norm ``a = M^T (M M^T)^{-1} r`` (``dynamics.project_end_conditions``
applied to ``a = 0``): both end conditions are linear in ``a``, so the optimum is a combination of
the constant and the linearly falling profile. A convex QP's equality-constrained minimiser that
satisfies every inequality is the QP's minimiser, so where the boxes hold there (checked as the
QP states them, on the planner's margins: ``within_boxes``) this is the own optimum exactly,
found with no solver. Where, on top, the own optima keep every separation and obstacle in
continuous time, they are the plan: no method can do better (they are the optimum of a
relaxation, and feasible). A one-vehicle ``gs plan`` then never loads scipy.sparse or a solver.
"""

from __future__ import annotations

import numpy as np

from groundstation.arrays import BoolArray, FloatArray
from groundstation.planning.iterate import reintegrate
from groundstation.planning.problem import FleetTrajectories, PlanningProblem

#: Slack (relative to each bound) by which the closed form must satisfy a box: the QP holds its
#: boxes to its own tolerance, the closed form must hold them outright.
BOX_TOLERANCE = 1e-9


def unconstrained_own_optima(pb: PlanningProblem) -> FleetTrajectories:
    """``(p, v, a)`` of every vehicle's minimum-effort rest-to-rest move, boxes ignored."""
    zeros = np.zeros((pb.num_vehicles, pb.num_steps, 3))
    return reintegrate(pb, zeros)


def within_boxes(pb: PlanningProblem, p: FloatArray, v: FloatArray, a: FloatArray) -> BoolArray:
    """Per vehicle, whether ``p, v, a`` keep every box of the QP (``dynamics.py``): positions
    and velocities at the knots, ``|a_k| <= a_max``, ``|a_k - a_{k-1}| <= h j_max`` and the step to
    the final hover ``|a_{K-1}| <= h j_max``."""
    tol = 1.0 + BOX_TOLERANCE
    h = pb.step_s
    span = np.maximum(np.abs(pb.position_min_m), np.abs(pb.position_max_m)) * BOX_TOLERANCE
    ok = np.all((p >= pb.position_min_m - span) & (p <= pb.position_max_m + span), axis=(1, 2))
    ok &= np.all(np.abs(v) <= pb.velocity_max_mps * tol, axis=(1, 2))
    ok &= np.all(np.abs(a) <= pb.acceleration_max_mps2 * tol, axis=(1, 2))
    jerk_step = h * pb.jerk_max_mps3 * tol
    ok &= np.all(np.abs(np.diff(a, axis=1)) <= jerk_step, axis=(1, 2))
    ok &= np.all(np.abs(a[:, -1]) <= jerk_step, axis=1)
    return np.asarray(ok, dtype=bool)


def own_optima_if_unconstrained(pb: PlanningProblem) -> FleetTrajectories | None:
    """The own optima (``unconstrained_own_optima``) when every vehicle keeps its boxes, else None
    (the QPs are needed)."""
    p, v, a = unconstrained_own_optima(pb)
    if not bool(np.all(within_boxes(pb, p, v, a))):
        return None
    return p, v, a
