"""A coarse first plan: the joint SCP on a grid of fewer, longer steps, resampled onto the
mission's grid as the start of the joint SCP there.

From each vehicle's own optimum (straight lines that collide) the first coupled QP separates
every conflicting pair at once and overshoots: on the 20-vehicle transitions its plan costs 2-4x
the final effort, and the next iterations undo that with the largest QPs of the run and most of
its add-back re-solves. On a grid of a third of the steps those QPs are a third of the size, and
the fine SCP then starts collision-free (in practice) close to its optimum, where it only
polishes with a small trust region (docs/planner.md, "Coarse start").

The coarse problem keeps the duration ``T``: ``K_c = round(fraction K)`` steps of ``h_c = T / K_c``.
Its jerk limit is scaled by ``h / h_c``, so that the resampled plan keeps the fine one (below).

Here are the coarse grid (``coarse_problem``), the resampling onto the fine grid
(``resample_accelerations``) and when to use them (``worth_a_coarse_start``); the SCP loop
plans on the coarse grid itself (``scp._coarse_start``, the loop on the coarse problem).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from groundstation.arrays import FloatArray
from groundstation.planning.iterate import Iterate
from groundstation.planning.problem import PlanningProblem, SCPSettings
from groundstation.planning.warmstart import meets_in_a_crowd

#: fewest steps a coarse grid may have (fewer cannot bend a path around another)
MIN_COARSE_STEPS = 6


def coarse_problem(pb: PlanningProblem, fraction: float) -> PlanningProblem | None:
    """``pb`` on ``round(fraction K)`` steps of equal length over the same duration, or None if that
    grid would have fewer than ``MIN_COARSE_STEPS`` steps or no fewer steps than ``pb``.

    With ``fraction <= 1/2`` (``h_c >= 2 h``) each change ``|Δa| <= j_c h_c`` of the coarse
    acceleration is spread over two consecutive fine changes that no other coarse change touches
    (``resample_accelerations``), so the coarse jerk limit ``j_c = j h / h_c`` keeps the fine one."""
    K = pb.num_steps
    K_c = int(round(fraction * K))
    if K_c < MIN_COARSE_STEPS or K_c >= K:
        return None
    step_c_s = K * pb.step_s / K_c
    return replace(
        pb, num_steps=K_c, step_s=step_c_s, jerk_max_mps3=np.asarray(pb.jerk_max_mps3, float) * (pb.step_s / step_c_s)
    )


def resample_accelerations(
    a_coarse_mps2: FloatArray, step_coarse_s: float, num_steps: int, step_s: float
) -> FloatArray:
    """Piecewise-constant accelerations ``(N, K_c, 3)`` on steps of ``h_c`` onto ``num_steps``
    steps of ``h`` (same duration): each fine step gets the coarse acceleration's mean over it,

        a[k] = (1/h) integral_{kh}^{(k+1)h} a_c(t) dt = sum_c w_kc a_c[c],
        w_kc = |[kh, (k+1)h] ∩ [c h_c, (c+1) h_c]| / h.

    The velocity (the integral of ``a``) then equals the coarse one at every fine sample, each
    fine acceleration is a mean of coarse ones (so within their box), and the velocity between
    samples is linear, so within the coarse velocity box. Positions drift by
    ``|Δa| u (h - u) / 2 <= |Δa| h^2 / 8`` for each coarse change ``Δa`` at ``u`` into a fine
    step (the projection onto the end conditions takes up what is left at the goal).
    """
    K_c = a_coarse_mps2.shape[1]
    edges_c = np.arange(K_c + 1) * step_coarse_s
    t0 = np.arange(num_steps) * step_s
    overlap = np.minimum(edges_c[None, 1:], t0[:, None] + step_s) - np.maximum(edges_c[None, :-1], t0[:, None])
    weights = np.clip(overlap, 0.0, None) / step_s  # (K, K_c), each row sums to 1
    a: FloatArray = np.einsum("kc,ncd->nkd", weights, a_coarse_mps2)
    return a


def worth_a_coarse_start(pb: PlanningProblem, settings: SCPSettings, own_optima: Iterate) -> bool:
    """Whether the SCP should start from a coarse plan rather than from the own optima
    ``own_optima`` (an ``iterate.Iterate``): with ``settings.coarse_fraction`` set, joint coupling
    and no fixed vehicles, for a fleet of at least ``settings.coarse_min_vehicles`` whose own
    optima conflict (closer than R) in at least ``settings.coarse_min_conflicts`` pairs per
    vehicle, unless the vehicles meet in a crowd (``warmstart.meets_in_a_crowd``).

    Where few pairs conflict (the box missions: 3-10 pairs among 12-24 vehicles) the SCP from the
    own optima takes 2-4 cheap iterations and the coarse plan only adds its own time (box 16:
    0.07 -> 0.10 s). Where a crowd meets at one point (antipodal swaps) the coarse plan is far
    from the fine optimum and the fine SCP creeps towards it: the 16-swap ended 12 % lower but in
    2.9x the time (0.82 s against 0.28 s)."""
    if (
        settings.coarse_fraction is None
        or settings.coupling != "joint"
        or pb.others
        or own_optima.max_violation_m == 0.0
        or pb.num_vehicles < settings.coarse_min_vehicles
        or not own_optima.pair_segments
    ):
        return False
    i, j, _, distance_m = own_optima.pair_segments[:4]
    close = distance_m < pb.radius_m
    pairs = np.unique(np.asarray(i)[close].astype(np.int64) * pb.num_vehicles + np.asarray(j)[close]).size
    if pairs < settings.coarse_min_conflicts * pb.num_vehicles:
        return False
    return not meets_in_a_crowd(pb, (own_optima.p, own_optima.v, own_optima.a))
