"""SCP iterates: trajectories that are always the exact integral of their accelerations, with
their continuous-time violations.

An iterate is made from accelerations ``a`` (N, K, 3) only: they are projected (minimum norm)
onto the end conditions ``p_K = goal``, ``v_K = 0`` (``dynamics.project_end_conditions``) and
integrated exactly, ``v[k+1] = v[k] + h a[k]``, ``p[k+1] = p[k] + h v[k] + h^2/2 a[k]`` (seed
report eqs. 1-2; ``reintegrate``), so whatever tolerance the QP was solved to, the iterate is a
trajectory. Its violations are exact in continuous time: per pair-step the minimum of
``||E (p_i(t) - p_j(t))||`` over the step (``collisions.segment_min_distance``), per obstacle and
fixed vehicle likewise. The merit's penalty term (docs/planner.md, "The loop", step 4) is

    violation = sum over pair-steps of max(0, R - dist) + the same for obstacles and fixed vehicles

The pair-steps within ``PAIR_SEARCH_FACTOR R`` (and the segments within ``OTHER_SEARCH_FACTOR R``
of a fixed vehicle) are found once per iterate and kept on it, for the violations, the rows
around it (``rows.py``) and the add-back check alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

import numpy as np

from groundstation.arrays import FloatArray, IntArray
from groundstation.planning import collisions as col
from groundstation.planning.dynamics import effort, project_end_conditions
from groundstation.planning.problem import PlanningProblem
from groundstation.trajectory import integrate_fleet

#: The worst violation of an iterate: ``(kind, i, j, t_s, distance_m)`` with ``kind`` "pair",
#: "obstacle" or "other" (``j`` the other vehicle, the obstacle or the fixed vehicle), or ``()``
#: for an iterate that violates nothing.
Worst: TypeAlias = tuple[str, int, int, float, float] | tuple[()]
#: ``pair_segments``: (i, j, k, distance, tau, radius searched).
PairSegments: TypeAlias = tuple[IntArray, IntArray, IntArray, FloatArray, FloatArray, float]
#: ``other_segments``: (i, o, k, distance, tau); with the radius searched appended on an iterate.
OtherSegments: TypeAlias = tuple[IntArray, IntArray, IntArray, FloatArray, FloatArray]
SearchedOtherSegments: TypeAlias = tuple[IntArray, IntArray, IntArray, FloatArray, FloatArray, float]
#: One obstacle's (or, as "other", the fixed vehicles') violations: (obstacle index or "other",
#: vehicles, steps (for "other": (fixed vehicles, steps)), clearances, tau).
ObstacleHits: TypeAlias = tuple[int | str, IntArray, IntArray | tuple[IntArray, IntArray], FloatArray, FloatArray]


@dataclass
class Iterate:
    p: FloatArray  # (N, K+1, 3)
    v: FloatArray  # (N, K+1, 3)
    a: FloatArray  # (N, K, 3)
    effort: float
    violation: float  # sum over pair-steps of max(0, R - distance): the merit's penalty term
    max_violation_m: float
    worst: Worst  # (kind, i, j, t_s, distance_m) of the worst violation, or ()
    #: ``other_segments`` of this iterate against the fixed vehicles, searched to
    #: ``OTHER_SEARCH_FACTOR * R``: (i, o, k, distance, tau, radius searched), or None
    other_segments: SearchedOtherSegments | None = None
    #: this iterate's pair-steps within ``PAIR_SEARCH_FACTOR * R``: (i, j, k, distance, tau,
    #: radius searched), or None; the violations and the add-back check (``rows.missing_rows``)
    #: share it
    pair_segments: PairSegments | None = None

    @classmethod
    def zeros(cls, num_vehicles: int, num_steps: int) -> Iterate:
        """Every vehicle at the origin and at rest: the iterate that the QP without separation
        rows (the own optima, a tracking QP) is built around (``fleet_qp.FleetQP.build``)."""
        state = np.zeros((num_vehicles, num_steps + 1, 3))
        return cls(state, state.copy(), np.zeros((num_vehicles, num_steps, 3)), 0.0, 0.0, 0.0, ())


def reintegrate(pb: PlanningProblem, a: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Project accelerations onto the end conditions and integrate exactly (eqs. 1-2)."""
    a = project_end_conditions(a, pb.starts_m, pb.goals_m, pb.step_s)
    p, v = integrate_fleet(pb.starts_m, a, pb.step_s)
    return p, v, a


#: ``make_iterate`` finds the pair-steps out to this multiple of R, once per iterate: the
#: violations need R, the add-back check R plus the separation buffer (1e-3 R by default).
PAIR_SEARCH_FACTOR = 1.01

#: Segments whose cheap lower bound (``collisions.segment_distance_lower_bound``) exceeds the
#: radius searched by more than rounding cannot come within it: their exact distance (the cubic
#: roots, most of a search's cost) is not computed, and they are not returned.
BOUND_SLACK = 1.0 + 1e-9

#: ``make_iterate`` finds the segments near fixed vehicles out to this multiple of R, once per
#: iterate, so that the rows around it (``other_rows``: R_eff plus a margin of at most 0.2 R)
#: and the add-back check (``rows.missing_rows``: R_eff) reuse them.
OTHER_SEARCH_FACTOR = 1.25


def other_segments_within(pb: PlanningProblem, it: Iterate, radius_m: float) -> OtherSegments:
    """``other_segments(pb, it.p, it.v, it.a, radius_m)``, from the iterate's own search when
    that reached far enough (the exact distances are the same; only the candidate set differs)."""
    segs = it.other_segments
    if segs is None or segs[5] < radius_m:
        return other_segments(pb, it.p, it.v, it.a, radius_m)
    i, o, k, dist, tau, _ = segs
    return i, o, k, dist, tau


def pair_segments(pb: PlanningProblem, p: FloatArray, v: FloatArray, a: FloatArray, radius_m: float) -> PairSegments:
    """Pair-steps (i, j, k) that come within ``radius_m``, their exact distances and times within
    the step, and the radius (the exact distance only where a cheap lower bound does not rule
    it out: ``BOUND_SLACK``)."""
    i, j, k = col.candidate_pair_segments(p, v, pb.step_s, radius_m, pb.scale)
    if i.size == 0:
        return i, j, k, np.zeros(0), np.zeros(0), radius_m
    d0, dv, da = p[i, k] - p[j, k], v[i, k] - v[j, k], a[i, k] - a[j, k]
    near = col.segment_distance_lower_bound(d0, dv, da, pb.step_s, pb.scale) <= radius_m * BOUND_SLACK
    i, j, k = i[near], j[near], k[near]
    dist, tau = col.segment_min_distance(d0[near], dv[near], da[near], pb.step_s, pb.scale)
    close = dist < radius_m
    return i[close], j[close], k[close], dist[close], tau[close], radius_m


def _violations(
    pb: PlanningProblem,
    p: FloatArray,
    v: FloatArray,
    a: FloatArray,
    others: SearchedOtherSegments | None = None,
    pairs_near: PairSegments | None = None,
) -> tuple[OtherSegments, list[ObstacleHits]]:
    """Every continuous-time violation of the iterate: pairs (i, j, k, dist, tau) and obstacles;
    ``others``: ``other_segments`` of it at a radius of at least R, if computed;
    ``pairs_near``: ``pair_segments`` of it at a radius of at least R, if computed."""
    R = pb.radius_m
    if pairs_near is None or pairs_near[5] < R:
        pairs_near = pair_segments(pb, p, v, a, R)
    i, j, k, dist, tau, _ = pairs_near
    bad = dist < R
    pairs = (i[bad], j[bad], k[bad], dist[bad], tau[bad])
    obst: list[ObstacleHits] = []
    for o, (c, r) in enumerate(pb.spheres):
        clr, tau_o = col.sphere_segment_distance(p, v, a, pb.step_s, np.asarray(c), r)
        vi, vk = np.nonzero(clr < 0)
        obst.append((o, vi, vk, clr[vi, vk], tau_o[vi, vk]))
    for o, (c, r, z0, z1) in enumerate(pb.cylinders):
        clr, tau_o = col.cylinder_segment_distance(p, v, a, pb.step_s, np.asarray(c), r, z0, z1)
        vi, vk = np.nonzero(clr < 0)
        obst.append((len(pb.spheres) + o, vi, vk, clr[vi, vk], tau_o[vi, vk]))
    if pb.others:
        i, fixed, k, dist, tau = other_segments(pb, p, v, a, R) if others is None else others[:5]
        bad = dist < R
        obst.append(("other", i[bad], (fixed[bad], k[bad]), dist[bad] - R, tau[bad]))
    return pairs, obst


def other_segments(pb: PlanningProblem, p: FloatArray, v: FloatArray, a: FloatArray, radius_m: float) -> OtherSegments:
    """Segments (i, o, k) of planned vehicle i that may come within ``radius_m`` of fixed vehicle o,
    with their exact continuous-time distances and times within the step (those that a cheap
    lower bound keeps out of ``radius_m`` are not returned: ``BOUND_SLACK``)."""
    op, ov, oa = pb.others
    e, h = pb.scale, pb.step_s
    motion = col.segment_motion_bound(p, v, h, e)  # (N, K)
    omotion = pb.others_motion if pb.others_motion is not None else col.segment_motion_bound(op, ov, h, e)
    d = (p[:, :-1] * e)[:, None] - (op[:, :-1] * e)[None]  # (N, M, K, 3)
    dist2 = np.einsum("nmkd,nmkd->nmk", d, d)
    reach = radius_m + motion[:, None, :] + omotion[None, :, :]
    i, o, k = np.nonzero(dist2 <= reach * reach)
    d0, dv, da = p[i, k] - op[o, k], v[i, k] - ov[o, k], a[i, k] - oa[o, k]
    near = col.segment_distance_lower_bound(d0, dv, da, h, e) <= radius_m * BOUND_SLACK
    i, o, k, d0, dv, da = i[near], o[near], k[near], d0[near], dv[near], da[near]
    if i.size == 0:
        z = np.zeros(0, dtype=int)
        return z, z, z, np.zeros(0), np.zeros(0)
    dist, tau = col.segment_min_distance(d0, dv, da, h, e)
    return i, o, k, dist, tau


def make_iterate(pb: PlanningProblem, p: FloatArray, v: FloatArray, a: FloatArray) -> Iterate:
    """The iterate ``p, v, a`` (exact integrals, ``reintegrate``) with its effort and its
    violations (module docstring)."""
    segs: SearchedOtherSegments | None = None
    if pb.others:
        radius = OTHER_SEARCH_FACTOR * pb.radius_m
        segs = other_segments(pb, p, v, a, radius) + (radius,)
    close = pair_segments(pb, p, v, a, PAIR_SEARCH_FACTOR * pb.radius_m)
    pairs, obst = _violations(pb, p, v, a, segs, close)
    R = pb.radius_m
    total = float(np.sum(R - pairs[3]))
    worst_amount = 0.0
    worst: Worst = ()
    if pairs[0].size:
        b = int(np.argmin(pairs[3]))
        worst_amount = R - float(pairs[3][b])
        worst = (
            "pair",
            int(pairs[0][b]),
            int(pairs[1][b]),
            float(pairs[2][b] * pb.step_s + pairs[4][b]),
            float(pairs[3][b]),
        )
    for o, vi, vk, clr, tau in obst:
        total += float(np.sum(-clr))
        if vi.size and -float(clr.min()) > worst_amount:
            b = int(np.argmin(clr))
            worst_amount = -float(clr[b])
            if isinstance(o, str):  # "other": the fixed vehicles
                oo, kk = vk
                worst = ("other", int(vi[b]), int(oo[b]), float(kk[b] * pb.step_s + tau[b]), float(clr[b] + R))
            else:
                worst = ("obstacle", int(vi[b]), o, float(vk[b] * pb.step_s + tau[b]), float(clr[b]))
    return Iterate(p, v, a, effort(a, pb.step_s), total, worst_amount, worst, segs, close)
