"""Sequential convex programming for fleet trajectories (Augugliaro, Schoellig & D'Andrea, 2012).

Problem (seed report section 3, in our time convention): for vehicles ``i = 1..N`` and samples
``k = 0..K``::

    minimise    h sum_i sum_k ||a_i[k]||^2                                   (effort, eq. 8)
    subject to  double-integrator dynamics, rest-to-rest boundary conditions  (eqs. 1-2, 9-16)
                per-axis boxes on p, v, a and jerk                            (eqs. 19-26)
                ||E (p_i(t) - p_j(t))|| >= R   for all t in [0, T], i < j      (collision, eq. 27)
                obstacle clearances

The collision constraint is non-convex. Around the previous iterate ``x^q`` it is replaced per
pair and step by the half-space (eq. 28)::

    eta . E (p_i - p_j) >= R,        eta = E d^q / ||E d^q||,   d^q = p_i^q - p_j^q

applied to the three Bezier control points of the step (so the whole quadratic segment, not only
its samples, is on the safe side); since ``||eta|| = 1`` the half-space implies the original
constraint (Cauchy-Schwarz). Each pair-step gets one slack ``s >= 0`` paid ``w s`` in the
objective, so no subproblem is ever infeasible; the final plan must have zero violation.

The loop (seed report Algorithm 1 and 2):
1. solve the QP without collision rows (each vehicle's own optimum); stop if already safe;
   where many of those conflict, start instead from a plan on a coarser grid (coarse.py);
2. linearise around the iterate, keep only pair-steps that can come within reach (pruning tied to
   the trust-region radius rho, with pairs added back when an iterate brings them close), solve;
3. trust-region update on the merit ``J = effort + w * violation``: accept and grow rho by
   ``beta_s`` when the actual decrease is at least ``alpha`` times the predicted one, else reject
   and shrink by ``beta_f``;
4. stop when the objective change is below ``epsilon`` AND the re-integrated plan is collision-free
   in continuous time. Never on the objective alone.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from groundstation.errors import InfeasibleError, LimitsInfeasibleError
from groundstation.planning import collisions as col
from groundstation.planning.coarse import coarse_start, worth_a_coarse_start
from groundstation.planning.dynamics import (ROW_SCALE, Layout, acceleration_bounds, acceleration_rows,
                                             dynamics_rows, effort, effort_hessian, jerk_bounds,
                                             jerk_limit_can_bind, jerk_rows, project_end_conditions,
                                             state_bounds, velocity_limit_can_bind)
from groundstation.planning.qp import QPProblem, QPResult, exact_solver, solve_qp
from groundstation.trajectory import integrate_fleet


@dataclass(frozen=True)
class SCPSettings:
    """Tuning of the SCP loop. Defaults follow the seed report (Algorithm 1) where it gives them."""

    solver: str = "osqp"
    max_iterations: int = 60
    epsilon: float = 1e-3  # relative change of the effort that counts as converged
    alpha: float = 0.1  # Algorithm 1: accept when actual >= alpha * predicted decrease
    beta_success: float = 1.1  # Algorithm 1: grow rho on success
    beta_failure: float = 0.5  # Algorithm 1: shrink rho on failure
    trust_region_m: float | None = None  # initial rho; default max(2 R, 1 m)
    min_trust_region_m: float = 1e-4
    penalty_weight: float = 10.0  # w, raised only while slack is paid
    penalty_max: float = 1e3
    separation_buffer_m: float | None = None  # default 1e-3 R: margin for solver tolerance
    #: rows for pair-steps closer than R + factor * min(rho, R): tied to the trust region while
    #: it is small, but never wider than R (a loose margin in a dense fleet cost 10x).
    prune_margin_factor: float = 0.2
    #: working set of pair rows: of the pair-steps within the pruning margin, only those within
    #: R + ``working_set_factor * R`` at the iterate, or whose row was within that of binding at
    #: the last accepted QP solution, get rows; the add-back rounds supply the rest. Fewer
    #: coupling rows make a smaller KKT factor: a 20-vehicle joint QP took PIQP 0.05-0.08 s
    #: instead of 0.4-0.6 s (docs/planner.md, "The loop", step 2). None: every pair-step within the
    #: pruning margin gets rows (the behaviour before the working set).
    working_set_factor: float | None = 0.01
    #: re-solves when the QP's solution brings pair-steps without rows within R (with the working
    #: set this is how the rows a QP needs arrive, so it is allowed several; without it one round
    #: took 13 % less time than four on the 20-vehicle transitions)
    max_add_back_rounds: int = 8
    #: acceleration rows only where the iterate's |a| is at least this fraction of the bound (in
    #: PIQP's solves), the others added whenever a solution exceeds them; None: all rows
    #: (docs/planner.md, "QP solver")
    acceleration_working_set: float | None = 0.5
    #: while the worst violation exceeds this fraction of R, QPs are solved to 1e-2 only
    coarse_violation_fraction: float = 0.25
    #: OSQP tolerance (eps_abs = eps_rel) of the QPs: coarse while far from feasible, then
    #: ``qp_eps`` while the effort still changes by more than 1 % per iteration, then final (and
    #: final while the worst violation is below 1 % of R)
    qp_eps_coarse: float = 1e-2
    qp_eps: float = 1e-3
    qp_eps_final: float = 1e-4
    #: give up when the worst violation (above R/100) has not fallen by 5 % for this many
    #: iterations (None: never; the decoupled subproblems use it: a boxed-in vehicle plateaus, and
    #: the repair, not more iterations, is what helps)
    stall_iterations: int | None = None
    #: "joint": pair rows couple both vehicles (one QP whose KKT factor fills in with the number
    #: of interacting pairs); "split": each pair row is split into two one-vehicle rows that
    #: each take half of the required separation change (block-diagonal QP, cost linear in N);
    #: "hybrid": split while the iterate still collides, joint once it is collision-free.
    coupling: str = "joint"
    #: Starting trajectory where many straight paths meet: "roundabout" (warmstart.py) or "none".
    warm_start: str = "none"
    #: Joint SCP from colliding own optima (no fixed vehicles), where ``coarse.worth_a_coarse_start``
    #: (at least ``coarse_min_vehicles``, at least ``coarse_min_conflicts`` conflicting pairs per
    #: vehicle, no crowd): plan first on a grid of this fraction of the steps (at most 1/2) and
    #: start from that plan, resampled (coarse.py; None: never). On the 20-vehicle transitions a
    #: third of the steps took 0.73x the time of the own-optimum start (median ratio over 50
    #: instances, same effort on average); at 8 vehicles it cost 1.3x (docs/planner.md, "Coarse start").
    coarse_fraction: float | None = 0.34
    coarse_min_vehicles: int = 10
    coarse_min_conflicts: float = 1.0
    #: trust region (times R) of the fine SCP from the coarse start: it only polishes, and the
    #: pruning margin, tied to rho, keeps its first QP small
    coarse_trust_region_factor: float = 0.15
    #: ... and it grows by this factor (not ``beta_success``) after an accepted step that reached
    #: it: where the coarse plan is far from the fine optimum (antipodal swaps) the small trust
    #: region would otherwise make every step short
    coarse_trust_region_growth: float = 2.0


@dataclass(frozen=True)
class PlanningProblem:
    """The mission as arrays: everything the numerics need, nothing they don't."""

    starts_m: np.ndarray  # (N, 3)
    goals_m: np.ndarray  # (N, 3)
    step_s: float
    num_steps: int
    radius_m: float
    vertical_scale: float
    position_min_m: np.ndarray
    position_max_m: np.ndarray
    velocity_max_mps: np.ndarray
    acceleration_max_mps2: np.ndarray
    jerk_max_mps3: np.ndarray
    spheres: tuple = ()  # ((center (3,), radius), ...)
    cylinders: tuple = ()  # ((center_xy (2,), radius, z_min, z_max), ...)
    ids: tuple = ()
    #: Vehicles whose trajectories are fixed (decoupled planning): (p, v, a) arrays of shape
    #: (M, K+1, 3), (M, K+1, 3), (M, K, 3), and their ids; the planned vehicles must avoid them.
    others: tuple = ()
    other_ids: tuple = ()
    #: ``collisions.segment_motion_bound`` of the fixed vehicles, (M, K), if the caller computed it
    #: once for the subproblem (the fixed trajectories do not change within it).
    others_motion: np.ndarray | None = None

    @property
    def num_vehicles(self) -> int:
        return self.starts_m.shape[0]

    @property
    def scale(self) -> np.ndarray:
        return col.metric_scale(self.vertical_scale)


@dataclass
class SCPResult:
    accelerations_mps2: np.ndarray  # (N, K, 3), exact w.r.t. the end conditions
    positions_m: np.ndarray  # (N, K+1, 3)
    velocities_mps: np.ndarray  # (N, K+1, 3)
    iterations: list[dict] = field(default_factory=list)
    converged: bool = True
    solve_time_s: float = 0.0
    qp_solves: int = 0


# ----------------------------------------------------------------------------------------------
# Iterates: always the exact integral of their accelerations
# ----------------------------------------------------------------------------------------------

@dataclass
class Iterate:
    p: np.ndarray  # (N, K+1, 3)
    v: np.ndarray  # (N, K+1, 3)
    a: np.ndarray  # (N, K, 3)
    effort: float
    violation: float  # sum over pair-steps of max(0, R - distance): the merit's penalty term
    max_violation_m: float
    worst: tuple  # (kind, i, j, t_s, distance_m) of the worst violation, or ()
    #: ``_other_segments`` of this iterate against the fixed vehicles, searched to
    #: ``OTHER_SEARCH_FACTOR * R``: (i, o, k, distance, tau, radius searched), or None
    other_segments: tuple | None = None
    #: this iterate's pair-steps within ``PAIR_SEARCH_FACTOR * R``: (i, j, k, distance, radius
    #: searched), or None; the violations and the add-back check (``_missing_rows``) share it
    pair_segments: tuple | None = None


def _reintegrate(pb: PlanningProblem, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project accelerations onto the end conditions and integrate exactly (eqs. 1-2)."""
    a = project_end_conditions(a, pb.starts_m, pb.goals_m, pb.step_s)
    p, v = integrate_fleet(pb.starts_m, a, pb.step_s)
    return p, v, a


#: ``make_iterate`` finds the pair-steps out to this multiple of R, once per iterate: the
#: violations need R, the add-back check R plus the separation buffer (1e-3 R by default).
PAIR_SEARCH_FACTOR = 1.01

#: ``make_iterate`` finds the segments near fixed vehicles out to this multiple of R, once per
#: iterate, so that the rows around it (``other_rows``: R_eff plus a margin of at most 0.2 R)
#: and the add-back check (``_missing_rows``: R_eff) reuse them.
OTHER_SEARCH_FACTOR = 1.25


def _other_segments_within(pb: PlanningProblem, it: "Iterate", radius_m: float):
    """``_other_segments(pb, it.p, it.v, it.a, radius_m)``, from the iterate's own search when
    that reached far enough (the exact distances are the same; only the candidate set differs)."""
    segs = it.other_segments
    if segs is None or segs[5] < radius_m:
        return _other_segments(pb, it.p, it.v, it.a, radius_m)
    i, o, k, dist, tau, _ = segs
    return i, o, k, dist, tau


def _pair_segments(pb: PlanningProblem, p, v, a, radius_m: float):
    """Pair-steps (i, j, k) that come within ``radius_m``, their exact distances and times within
    the step, and the radius."""
    i, j, k = col.candidate_pair_segments(p, v, pb.step_s, radius_m, pb.scale)
    dist, tau = col.pair_segment_distances(p, v, a, pb.step_s, i, j, k, pb.scale)
    close = dist < radius_m
    return i[close], j[close], k[close], dist[close], tau[close], radius_m


def _violations(pb: PlanningProblem, p, v, a, other_segments=None, pair_segments=None):
    """Every continuous-time violation of the iterate: pairs (i, j, k, dist) and obstacles;
    ``other_segments``: ``_other_segments`` of it at a radius of at least R, if computed;
    ``pair_segments``: ``_pair_segments`` of it at a radius of at least R, if computed."""
    R = pb.radius_m
    if pair_segments is None or pair_segments[5] < R:
        pair_segments = _pair_segments(pb, p, v, a, R)
    i, j, k, dist, tau, _ = pair_segments
    bad = dist < R
    pairs = (i[bad], j[bad], k[bad], dist[bad], tau[bad])
    obst = []
    for o, (c, r) in enumerate(pb.spheres):
        clr, tau_o = col.sphere_segment_distance(p, v, a, pb.step_s, np.asarray(c), r)
        vi, vk = np.nonzero(clr < 0)
        obst.append((o, vi, vk, clr[vi, vk], tau_o[vi, vk]))
    for o, (c, r, z0, z1) in enumerate(pb.cylinders):
        clr, tau_o = col.cylinder_segment_distance(p, v, a, pb.step_s, np.asarray(c), r, z0, z1)
        vi, vk = np.nonzero(clr < 0)
        obst.append((len(pb.spheres) + o, vi, vk, clr[vi, vk], tau_o[vi, vk]))
    if pb.others:
        i, o, k, dist, tau = (_other_segments(pb, p, v, a, R) if other_segments is None
                              else other_segments[:5])
        bad = dist < R
        obst.append(("other", i[bad], (o[bad], k[bad]), dist[bad] - R, tau[bad]))
    return pairs, obst


def _other_segments(pb: PlanningProblem, p, v, a, radius_m: float):
    """Segments (i, o, k) of planned vehicle i that may come within ``radius_m`` of fixed vehicle o,
    with their exact continuous-time distances and times within the step."""
    op, ov, oa = pb.others
    e, h = pb.scale, pb.step_s
    motion = col.segment_motion_bound(p, v, h, e)  # (N, K)
    omotion = pb.others_motion if pb.others_motion is not None else col.segment_motion_bound(op, ov, h, e)
    d = (p[:, :-1] * e)[:, None] - (op[:, :-1] * e)[None]  # (N, M, K, 3)
    dist2 = np.einsum("nmkd,nmkd->nmk", d, d)
    reach = radius_m + motion[:, None, :] + omotion[None, :, :]
    i, o, k = np.nonzero(dist2 <= reach * reach)
    if i.size == 0:
        z = np.zeros(0, dtype=int)
        return z, z, z, np.zeros(0), np.zeros(0)
    dist, tau = col.segment_min_distance(p[i, k] - op[o, k], v[i, k] - ov[o, k], a[i, k] - oa[o, k], h, e)
    return i, o, k, dist, tau


def make_iterate(pb: PlanningProblem, p, v, a) -> Iterate:
    segs = None
    if pb.others:
        radius = OTHER_SEARCH_FACTOR * pb.radius_m
        segs = _other_segments(pb, p, v, a, radius) + (radius,)
    close = _pair_segments(pb, p, v, a, PAIR_SEARCH_FACTOR * pb.radius_m)
    pairs, obst = _violations(pb, p, v, a, segs, close)
    R = pb.radius_m
    total = float(np.sum(R - pairs[3]))
    worst_amount, worst = 0.0, ()
    if pairs[0].size:
        b = int(np.argmin(pairs[3]))
        worst_amount = R - float(pairs[3][b])
        worst = ("pair", int(pairs[0][b]), int(pairs[1][b]),
                 float(pairs[2][b] * pb.step_s + pairs[4][b]), float(pairs[3][b]))
    for o, vi, vk, clr, tau in obst:
        total += float(np.sum(-clr))
        if vi.size and -float(clr.min()) > worst_amount:
            b = int(np.argmin(clr))
            worst_amount = -float(clr[b])
            if o == "other":
                oo, kk = vk
                worst = ("other", int(vi[b]), int(oo[b]), float(kk[b] * pb.step_s + tau[b]),
                         float(clr[b] + R))
            else:
                worst = ("obstacle", int(vi[b]), o, float(vk[b] * pb.step_s + tau[b]), float(clr[b]))
    return Iterate(p, v, a, effort(a, pb.step_s), total, worst_amount, worst, segs, close)


# ----------------------------------------------------------------------------------------------
# Linearised separation rows
# ----------------------------------------------------------------------------------------------

@dataclass
class SegmentRows:
    """Linearised constraints, one slack each: ``g . (b_m^i - b_m^j) + s >= rhs`` for the control
    points ``m`` in ``mask`` of step ``k`` (``j = -1``: an obstacle, no second vehicle)."""

    keys: np.ndarray  # (M,) int64, unique, sorted: identifies the constraint across iterations
    i: np.ndarray
    j: np.ndarray
    k: np.ndarray
    g: np.ndarray  # (M, 3) coefficient on the relative position
    rhs: np.ndarray  # (M, 3): right-hand side per control point
    mask: np.ndarray  # (M, 3) bool: which control points get a row

    @classmethod
    def empty(cls) -> "SegmentRows":
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z, z, z, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3), bool))

    def __len__(self) -> int:
        return self.keys.size

    def concat(self, other: "SegmentRows") -> "SegmentRows":
        if len(other) == 0:
            return self
        keys = np.concatenate([self.keys, other.keys])
        order = np.argsort(keys, kind="stable")
        cat = lambda a, b: np.concatenate([a, b])[order]  # noqa: E731
        return SegmentRows(keys[order], cat(self.i, other.i), cat(self.j, other.j),
                           cat(self.k, other.k), cat(self.g, other.g), cat(self.rhs, other.rhs),
                           cat(self.mask, other.mask))


def _control_point_mask(k: np.ndarray, K: int) -> np.ndarray:
    """Which Bezier control points of step k are decision-dependent.

    Step 0 is fixed (the vehicle rests at its start with ``a_0 = 0``), so are ``b0``, ``b1`` of
    step 1 (``p_1 = p_0``, ``v_1 = 0``) and ``b2 = p_K`` of the last step. Rows on fixed points would
    be constants; the linearisation point of those steps is the fixed point itself, so they hold.
    """
    mask = np.ones((k.size, 3), dtype=bool)
    mask[k == 1, 0] = False
    mask[k == 1, 1] = False
    mask[k == K - 1, 2] = False
    return mask


def _separation_direction(d: np.ndarray, w: np.ndarray, radius_m: float,
                          i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Unit vectors ``eta`` (in the scaled metric) for the linearisation of each pair-step.

    ``d`` is the scaled relative position at the linearisation point and ``w`` the scaled relative
    velocity there. Normally ``eta = d / ||d||`` (eq. 27). Where the pair is in conflict
    (``||d|| < R``) ``eta`` is tilted towards ``r = z x w`` (pass on the right), by the amount of
    the conflict: this breaks the symmetry of head-on encounters (antipodal swaps, where ``d``
    flips sign at the crossing and ``d = 0`` at the centre) deterministically, and vanishes once
    the pair is separated, so converged plans satisfy the untilted linearisation. If ``w`` is
    vertical too, ``r`` is the x axis with the sign fixed by the pair order.
    """
    n = np.linalg.norm(d, axis=1)
    dhat = np.where(n[:, None] > 1e-9, d / np.maximum(n, 1e-300)[:, None], 0.0)
    right = np.stack([w[:, 1], -w[:, 0], np.zeros(len(w))], axis=1)  # z x w
    rn = np.linalg.norm(right, axis=1)
    fallback = np.zeros_like(right)
    fallback[:, 0] = 1.0
    right = np.where(rn[:, None] > 1e-9, right / np.maximum(rn, 1e-300)[:, None], fallback)
    kappa = np.clip(1.0 - n / radius_m, 0.0, 1.0)
    eta = dhat + kappa[:, None] * right
    en = np.linalg.norm(eta, axis=1)
    eta = np.where(en[:, None] > 1e-12, eta / np.maximum(en, 1e-300)[:, None], fallback)
    return eta


def _relative_state(dp, dv, da, tau, scale):
    """Scaled relative position and velocity ``tau`` into a step (the linearisation point)."""
    d = (dp + dv * tau[:, None] + 0.5 * da * (tau ** 2)[:, None]) * scale
    w = (dv + da * tau[:, None]) * scale
    return d, w


def pair_keys(pb: PlanningProblem, i, j, k) -> np.ndarray:
    """The key of pair-step (i, j, k), i < j: the same in every iteration."""
    return (np.asarray(i, np.int64) * pb.num_vehicles + j) * pb.num_steps + k


def row_margins(rows: SegmentRows, it: Iterate, step_s: float) -> np.ndarray:
    """``min_m (g . (b_m^i - b_m^j) - rhs)`` per row at ``it`` over its control points ``m``:
    how far the iterate is inside the row's half-space (negative: violated)."""
    if len(rows) == 0:
        return np.zeros(0)
    b = col.bezier_points(it.p, it.v, step_s)  # (N, K, 3, 3)
    bi = b[rows.i, rows.k]
    bj = np.where((rows.j >= 0)[:, None, None], b[np.maximum(rows.j, 0), rows.k], 0.0)
    val = np.einsum("md,mcd->mc", rows.g, bi - bj)
    return np.where(rows.mask, val - rows.rhs, np.inf).min(axis=1)


def pair_rows(pb: PlanningProblem, it: Iterate, i, j, k, radius_eff_m: float) -> SegmentRows:
    """Linearised pair rows for steps ``k`` of pairs ``(i, j)`` around the iterate ``it``."""
    if i.size == 0:
        return SegmentRows.empty()
    K, h, e = pb.num_steps, pb.step_s, pb.scale
    _, tau = col.pair_segment_distances(it.p, it.v, it.a, h, i, j, k, e)
    tau = np.where(k == 1, 0.0, np.where(k == K - 1, h, tau))
    dp = it.p[i, k] - it.p[j, k]
    dv = it.v[i, k] - it.v[j, k]
    da = it.a[i, k] - it.a[j, k]
    d, w = _relative_state(dp, dv, da, tau, e)
    eta = _separation_direction(d, w, pb.radius_m, i, j)
    g = eta * e  # eta . E d  =  (E eta) . d
    keys = pair_keys(pb, i, j, k)
    order = np.argsort(keys)
    return SegmentRows(keys[order], i[order], j[order], k[order], g[order],
                       np.full((i.size, 3), radius_eff_m), _control_point_mask(k[order], K))


def obstacle_rows(pb: PlanningProblem, it: Iterate, margin_m: float) -> SegmentRows:
    """Linearised obstacle rows ``g . b_m^i >= r + g . c`` for steps within reach of an obstacle."""
    K, h, N = pb.num_steps, pb.step_s, pb.num_vehicles
    base = np.int64(N) * N * K
    parts = []
    for o, (c, r) in enumerate(pb.spheres):
        c = np.asarray(c, float)
        clr, tau = col.sphere_segment_distance(it.p, it.v, it.a, h, c, r)
        vi, vk = np.nonzero(clr < margin_m)
        vk_ok = vk >= 1
        vi, vk = vi[vk_ok], vk[vk_ok]
        t = np.where(vk == 1, 0.0, np.where(vk == K - 1, h, tau[vi, vk]))
        pt = it.p[vi, vk] + it.v[vi, vk] * t[:, None] + 0.5 * it.a[vi, vk] * (t ** 2)[:, None]
        g = pt - c
        gn = np.linalg.norm(g, axis=1)
        g = np.where(gn[:, None] > 1e-9, g / np.maximum(gn, 1e-300)[:, None], np.array([1.0, 0, 0]))
        parts.append((o, vi, vk, g, r + g @ c))
    for oc, (c, r, z0, z1) in enumerate(pb.cylinders):
        o = len(pb.spheres) + oc
        c3 = np.array([c[0], c[1], 0.0])
        clr, tau = col.cylinder_segment_distance(it.p, it.v, it.a, h, np.asarray(c), r, z0, z1)
        vi, vk = np.nonzero(clr < margin_m)
        vk_ok = vk >= 1
        vi, vk = vi[vk_ok], vk[vk_ok]
        t = np.where(vk == 1, 0.0, np.where(vk == K - 1, h, tau[vi, vk]))
        pt = it.p[vi, vk] + it.v[vi, vk] * t[:, None] + 0.5 * it.a[vi, vk] * (t ** 2)[:, None]
        g = (pt - c3) * np.array([1.0, 1.0, 0.0])
        gn = np.linalg.norm(g, axis=1)
        g = np.where(gn[:, None] > 1e-9, g / np.maximum(gn, 1e-300)[:, None], np.array([1.0, 0, 0]))
        parts.append((o, vi, vk, g, r + g @ c3))
    rows = SegmentRows.empty()
    for o, vi, vk, g, rhs in parts:
        if vi.size == 0:
            continue
        keys = base + (np.int64(o) * N + vi) * K + vk
        rows = rows.concat(SegmentRows(keys.astype(np.int64), vi, np.full(vi.size, -1), vk, g,
                                       np.repeat(rhs[:, None], 3, axis=1), _control_point_mask(vk, K)))
    return rows


def other_rows(pb: PlanningProblem, it: Iterate, margin_m: float, radius_eff_m: float) -> SegmentRows:
    """Rows keeping planned vehicles off the fixed trajectories ``pb.others``:
    ``g . b_m^i >= R + g . b_m^o`` per control point, ``g = E eta`` linearised as for pairs."""
    if not pb.others:
        return SegmentRows.empty()
    i, o, k, dist, _ = _other_segments_within(pb, it, radius_eff_m + margin_m)
    keep = (dist < radius_eff_m + margin_m) & (k >= 1)
    return other_rows_for(pb, it, i[keep], o[keep], k[keep], radius_eff_m)


def _other_keys(pb: PlanningProblem, i, o, k) -> np.ndarray:
    N, K = pb.num_vehicles, pb.num_steps
    base = np.int64(N) * N * K + np.int64(len(pb.spheres) + len(pb.cylinders)) * N * K
    return base + (o.astype(np.int64) * N + i) * K + k


def other_rows_for(pb: PlanningProblem, it: Iterate, i, o, k, radius_eff_m: float) -> SegmentRows:
    """Rows for the listed (planned vehicle i, fixed vehicle o, step k), linearised around ``it``."""
    if i.size == 0:
        return SegmentRows.empty()
    K, h, e = pb.num_steps, pb.step_s, pb.scale
    _, tau = col.segment_min_distance(it.p[i, k] - pb.others[0][o, k], it.v[i, k] - pb.others[1][o, k],
                                      it.a[i, k] - pb.others[2][o, k], h, e)
    op, ov, oa = pb.others
    tau = np.where(k == 1, 0.0, np.where(k == K - 1, h, tau))
    dp, dv, da = it.p[i, k] - op[o, k], it.v[i, k] - ov[o, k], it.a[i, k] - oa[o, k]
    d, w = _relative_state(dp, dv, da, tau, e)
    g = _separation_direction(d, w, pb.radius_m, i, o) * e
    bo = col.bezier_points(op, ov, h)[o, k]  # (M, 3 points, 3)
    rhs = radius_eff_m + np.einsum("md,mcd->mc", g, bo)
    keys = _other_keys(pb, i, o, k)
    order = np.argsort(keys)
    return SegmentRows(keys[order], i[order], np.full(i.size, -1), k[order], g[order], rhs[order],
                       _control_point_mask(k[order], K))


def split_pair_rows(rows: SegmentRows, it: Iterate, step_s: float) -> SegmentRows:
    """Split each pair row ``g . (b^i - b^j) >= rhs`` into two one-vehicle rows.

    With ``c = rhs - g . (b^i_q - b^j_q)`` the change the pair needs at the iterate ``q``::

        g . b^i >= g . b^i_q + c / 2        and        -g . b^j >= -g . b^j_q + c / 2

    Their sum is the pair row, so a point meeting both halves meets the pair row (and is safe);
    each half involves one vehicle only, so the QP is block-diagonal over vehicles. Obstacle rows
    pass through unchanged. Keys: ``2 key + side`` in a range above every unsplit key.
    """
    pair = rows.j >= 0
    if not np.any(pair):
        return rows
    b = col.bezier_points(it.p, it.v, step_s)
    i, j, k, g = rows.i[pair], rows.j[pair], rows.k[pair], rows.g[pair]
    gbi = np.einsum("md,mcd->mc", g, b[i, k])
    gbj = np.einsum("md,mcd->mc", g, b[j, k])
    half = 0.5 * (rows.rhs[pair] - (gbi - gbj))
    offset = np.int64(1) << np.int64(62)
    keys = offset + 2 * rows.keys[pair]
    out = SegmentRows(keys, i, np.full(i.size, -1), k, g, gbi + half, rows.mask[pair])
    out = out.concat(SegmentRows(keys + 1, j, np.full(j.size, -1), k, -g, -gbj + half, rows.mask[pair]))
    rest = ~pair
    return out.concat(SegmentRows(rows.keys[rest], rows.i[rest], rows.j[rest], rows.k[rest],
                                  rows.g[rest], rows.rhs[rest], rows.mask[rest]))


# ----------------------------------------------------------------------------------------------
# The QP of one SCP iteration
# ----------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=8)
def _static_structure(num_vehicles: int, num_steps: int, step_s: float, with_jerk: bool):
    """What ``FleetQP`` needs that depends on the sizes alone, built once per size (the decoupled
    method builds a one-vehicle QP for every vehicle and sweep): the number of static rows and
    those rows as COO triplets (jerk rows only ``with_jerk``), the effort Hessian and the indices
    of the positions under the trust region (interior steps k = 2..K-1). Read-only: they are
    shared."""
    L = Layout(num_vehicles, num_steps, step_s)
    blocks = [dynamics_rows(L), sp.identity(L.n_state, format="csr"), acceleration_rows(L)]
    coo = sp.vstack(blocks + [jerk_rows(L)] if with_jerk else blocks, format="coo")
    P = sp.csc_matrix(effort_hessian(L))
    static_coo = (coo.row.astype(np.int64), coo.col.astype(np.int64), coo.data.copy())
    kk = np.broadcast_to(np.arange(num_steps + 1)[None, :, None], (num_vehicles, num_steps + 1, 3)).ravel()
    trust_idx = np.nonzero((kk >= 2) & (kk <= num_steps - 1))[0]
    for arr in (P.data, P.indices, P.indptr, trust_idx, *static_coo):
        arr.flags.writeable = False
    return coo.shape[0], P, static_coo, trust_idx


class FleetQP:
    """Static QP pieces built once (dynamics, bounds, jerk) plus per-iteration separation rows.

    Row order: dynamics equalities, one bound row per state variable, acceleration rows, jerk
    rows (``dynamics.py``; none where ``jerk_limit_can_bind`` says the box implies them), then per
    iteration the separation rows followed by one bound row per slack. Slack variables follow
    the state variables.
    """

    def __init__(self, pb: PlanningProblem):
        self.pb = pb
        self.layout = Layout(pb.num_vehicles, pb.num_steps, pb.step_s)
        L = self.layout
        with_jerk = jerk_limit_can_bind(pb.step_s, pb.acceleration_max_mps2, pb.jerk_max_mps3)
        self.n_static, self.P, self._static_coo, self.trust_idx = _static_structure(
            pb.num_vehicles, pb.num_steps, pb.step_s, with_jerk)
        self.n_dyn = pb.num_vehicles * pb.num_steps * 3
        vmax = np.where(velocity_limit_can_bind(pb.num_steps, pb.step_s, pb.acceleration_max_mps2,
                                                pb.velocity_max_mps), pb.velocity_max_mps, np.inf)
        self.lower, self.upper = state_bounds(L, pb.starts_m, pb.goals_m, pb.position_min_m,
                                              pb.position_max_m, vmax)
        ab = acceleration_bounds(L, pb.acceleration_max_mps2, pb.jerk_max_mps3)
        jb = jerk_bounds(L, pb.jerk_max_mps3) if with_jerk else np.zeros(0)
        self.static_l = np.concatenate([np.zeros(self.n_dyn), self.lower, -ab, -jb])
        self.static_u = np.concatenate([np.zeros(self.n_dyn), self.upper, ab, jb])
        self.acceleration_bound = ab  # in acceleration_rows order (times ROW_SCALE)
        #: where the acceleration rows sit among the static rows
        self.acceleration_slice = slice(self.n_dyn + L.n_state, self.n_dyn + L.n_state + ab.size)

    def acceleration_values(self, a: np.ndarray) -> np.ndarray:
        """``|a|`` in ``acceleration_rows`` order and scale (to compare with the bounds)."""
        return np.abs(np.asarray(a)).ravel() * ROW_SCALE

    def static_row_mask(self, acceleration_rows: np.ndarray | None) -> np.ndarray | None:
        """Which static rows a QP carries: all, or (``acceleration_rows``, one flag per row in
        ``acceleration_rows`` order) only those acceleration rows."""
        if acceleration_rows is None:
            return None
        keep = np.ones(self.n_static, dtype=bool)
        keep[self.acceleration_slice] = acceleration_rows
        return keep

    def _rows_matrix(self, rows: SegmentRows, slot: np.ndarray):
        """The separation rows as COO triplets ``(row, col, value)`` (rows numbered from 0) and
        their lower bounds; ``slot[c]`` is the slack index of segment ``c`` or -1 for a hard row
        (no slack); slack columns follow the state columns."""
        L, h = self.layout, self.pb.step_s
        r_idx, c_idx, vals = [], [], []
        row_slack, row_rhs = [], []
        nrow = 0
        for m in range(3):
            sel = np.nonzero(rows.mask[:, m])[0]
            if sel.size == 0:
                continue
            rid = nrow + np.arange(sel.size)
            nrow += sel.size
            kpos = rows.k[sel] + (1 if m == 2 else 0)
            for who, sign in ((rows.i[sel], 1.0), (rows.j[sel], -1.0)):
                valid = who >= 0
                for d in range(3):
                    coef = sign * rows.g[sel, d]
                    r_idx.append(rid[valid])
                    c_idx.append(L.p(who[valid], kpos[valid], d))
                    vals.append(coef[valid])
                    if m == 1:
                        r_idx.append(rid[valid])
                        c_idx.append(L.v(who[valid], rows.k[sel][valid], d))
                        vals.append(0.5 * h * coef[valid])
            row_slack.append(sel)
            row_rhs.append(rows.rhs[sel, m])
        slack_of_row = slot[np.concatenate(row_slack)] if row_slack else np.zeros(0, int)
        soft_rows = np.nonzero(slack_of_row >= 0)[0]
        r_idx.append(soft_rows)
        c_idx.append(L.n_state + slack_of_row[soft_rows])
        vals.append(np.ones(soft_rows.size))
        rhs = np.concatenate(row_rhs) if row_rhs else np.zeros(0)
        return (np.concatenate(r_idx).astype(np.int64), np.concatenate(c_idx).astype(np.int64),
                np.concatenate(vals)), nrow, rhs

    def build(self, rows: SegmentRows, it: Iterate, rho_m: float, weight: float,
              acceleration_rows: np.ndarray | None = None):
        """Assemble ``l <= A x <= u`` for this iteration (with only the flagged acceleration rows
        if ``acceleration_rows`` is given: the working set of the acceleration box).

        Only segments the iterate itself violates get a slack (soft rows); the others are hard
        rows, which the iterate satisfies, so the QP stays feasible (the iterate is a feasible
        point) while OSQP has fewer slack duals to converge. Returns the QP, the soft mask and
        the slack the iterate needs.
        """
        L = self.layout
        need = self.slack_guess(rows, it)
        soft = need > 1e-9
        S = int(soft.sum())
        M = S
        slot = np.full(len(rows), -1)
        slot[soft] = np.arange(S)
        (br, bc, bv), nrow, rhs = self._rows_matrix(rows, slot)
        sr, sc, sv = self._static_coo
        l = self.static_l.copy()
        u = self.static_u.copy()
        pref = it.p.ravel()
        off = self.n_dyn
        ti = self.trust_idx
        l[off + ti] = np.maximum(self.lower[ti], np.minimum(pref[ti] - rho_m, self.upper[ti]))
        u[off + ti] = np.minimum(self.upper[ti], np.maximum(pref[ti] + rho_m, self.lower[ti]))
        keep = self.static_row_mask(acceleration_rows)
        n_static = self.n_static
        if keep is not None:
            renumber = np.cumsum(keep) - 1
            entry = keep[sr]
            sr, sc, sv = renumber[sr[entry]], sc[entry], sv[entry]
            l, u, n_static = l[keep], u[keep], int(keep.sum())
        slack_rows = n_static + nrow + np.arange(M)
        A = sp.csc_matrix((np.concatenate([sv, bv, np.ones(M)]),
                           (np.concatenate([sr, n_static + br, slack_rows]),
                            np.concatenate([sc, bc, L.n_state + np.arange(M)]))),
                          shape=(n_static + nrow + M, L.n_state + M))
        l = np.concatenate([l, rhs, np.zeros(M)])
        u = np.concatenate([u, np.full(rhs.size, np.inf), np.full(M, np.inf)])
        q = np.concatenate([np.zeros(L.n_state), np.full(M, weight)])
        # slacks: no quadratic term (empty columns appended to P)
        P = sp.csc_matrix((self.P.data, self.P.indices, np.concatenate(
            [self.P.indptr, np.full(M, self.P.indptr[-1])])), shape=(L.n_state + M, L.n_state + M))
        return QPProblem(P, q, A, l, u), soft, need[soft]

    def slack_guess(self, rows: SegmentRows, it: Iterate) -> np.ndarray:
        """Slack needed by the iterate itself: ``max_m (rhs - g . b_m)^+`` per segment."""
        return np.maximum(-row_margins(rows, it, self.pb.step_s), 0.0)


# ----------------------------------------------------------------------------------------------
# The loop
# ----------------------------------------------------------------------------------------------

def _missing_rows(pb: PlanningProblem, it: Iterate, cand: Iterate, rows: SegmentRows,
                  radius_eff_m: float) -> SegmentRows:
    """Rows (linearised around ``it``) for pair-steps the pruning left out but ``cand`` brings
    within ``radius_eff_m``."""
    segs = cand.pair_segments
    if segs is None or segs[5] < radius_eff_m:
        segs = _pair_segments(pb, cand.p, cand.v, cand.a, radius_eff_m)
    ni, nj, nk, nd = segs[:4]
    close = (nd < radius_eff_m) & (nk >= 1)
    ni, nj, nk = ni[close], nj[close], nk[close]
    missing = ~np.isin(pair_keys(pb, ni, nj, nk), rows.keys)
    extra = pair_rows(pb, it, ni[missing], nj[missing], nk[missing], radius_eff_m)
    if pb.others:
        oi, oo, ok, od, _ = _other_segments_within(pb, cand, radius_eff_m)
        close = (od < radius_eff_m) & (ok >= 1)
        oi, oo, ok = oi[close], oo[close], ok[close]
        missing = ~np.isin(_other_keys(pb, oi, oo, ok), rows.keys)
        extra = extra.concat(other_rows_for(pb, it, oi[missing], oo[missing], ok[missing], radius_eff_m))
    return extra


@dataclass
class WarmDuals:
    """OSQP's duals of a solved QP, keyed so that a QP with other separation rows can start from
    them (mapped by pair, step and control point; the static rows keep their positions)."""

    static: np.ndarray
    keys: np.ndarray  # sorted keys of the QP's separation rows
    by_point: tuple  # per control point m: duals per key (0 where the key has no row m)
    soft_keys: np.ndarray
    slack: np.ndarray

    @classmethod
    def of(cls, y: np.ndarray, rows: SegmentRows, soft: np.ndarray, n_static: int) -> "WarmDuals":
        by_point, off = [], n_static
        for m in range(3):
            on = rows.mask[:, m]
            per_key = np.zeros(rows.keys.size)
            per_key[on] = y[off: off + int(on.sum())]
            off += int(on.sum())
            by_point.append(per_key)
        return cls(y[:n_static], rows.keys, tuple(by_point), rows.keys[soft], y[off:])

    def for_rows(self, rows: SegmentRows, soft: np.ndarray) -> np.ndarray:
        """The dual warm start of a QP with ``rows`` (0 for rows these duals did not have)."""
        sep = [_lookup(self.keys, self.by_point[m], rows.keys[rows.mask[:, m]]) for m in range(3)]
        return np.concatenate([self.static, *sep, _lookup(self.soft_keys, self.slack, rows.keys[soft])])


def _given_start(layout: Layout, it: Iterate, qp_iterations: int):
    """A start that no QP of this loop produced (a warm start, a coarse plan, a given plan), in the
    shape of a QP result: its primal point, no duals, no OSQP step size."""
    return QPResult(layout.pack(it.p, it.v), None, "solved", qp_iterations, 0.0)


def _step_reaches_trust_region(fq: FleetQP, x: np.ndarray, it: Iterate, rho_m: float) -> bool:
    """Whether the QP solution ``x`` moved some interior position (per axis) to the trust
    region's edge around the iterate ``it``."""
    ti = fq.trust_idx
    return ti.size > 0 and float(np.max(np.abs(x[ti] - it.p.ravel()[ti]))) >= 0.99 * rho_m


def _merit(it: Iterate, weight: float) -> float:
    return it.effort + weight * it.violation


def _lookup(old_keys: np.ndarray, old_vals: np.ndarray, new_keys: np.ndarray, default: float = 0.0):
    """Values of ``old_vals`` (indexed by sorted ``old_keys``) at ``new_keys``; ``default`` if absent."""
    out = np.full(new_keys.size, default, dtype=float)
    if old_keys.size == 0 or new_keys.size == 0:
        return out
    pos = np.clip(np.searchsorted(old_keys, new_keys), 0, old_keys.size - 1)
    hit = old_keys[pos] == new_keys
    out[hit] = old_vals[pos[hit]]
    return out


def diagnose_limits(pb: PlanningProblem, settings: SCPSettings) -> str:
    """Which vehicle's limits admit no rest-to-rest trajectory (each vehicle solved alone)."""
    bad = []
    for n in range(pb.num_vehicles):
        sub = PlanningProblem(pb.starts_m[n:n + 1], pb.goals_m[n:n + 1], pb.step_s, pb.num_steps,
                              pb.radius_m, pb.vertical_scale, pb.position_min_m, pb.position_max_m,
                              pb.velocity_max_mps, pb.acceleration_max_mps2, pb.jerk_max_mps3)
        fq = FleetQP(sub)
        it = Iterate(np.zeros((1, sub.num_steps + 1, 3)), np.zeros((1, sub.num_steps + 1, 3)),
                     np.zeros((1, sub.num_steps, 3)), 0.0, 0.0, 0.0, ())
        qp, _, _ = fq.build(SegmentRows.empty(), it, np.inf, 0.0)
        res = solve_qp(qp, settings.solver, eps=1e-6, max_iter=50000)
        if not res.ok:
            name = pb.ids[n] if pb.ids else f"vehicle {n}"
            bad.append(name)
    if bad:
        return (f"the limits (position box, velocity, acceleration, jerk) admit no rest-to-rest "
                f"trajectory in {pb.num_steps * pb.step_s:g} s for: {', '.join(bad)}")
    return "the limits admit no trajectory for the fleet"


def solve_scp(pb: PlanningProblem, settings: SCPSettings = SCPSettings(), progress=None,
              initial_a: np.ndarray | None = None) -> SCPResult:
    """Run the SCP loop; returns a plan that is collision-free in continuous time or raises
    ``InfeasibleError`` naming the worst pair (or obstacle), the time and the distance.

    ``initial_a`` (N, K, 3) replaces step 1 (the collision-free-less first QP) with a given
    starting trajectory, e.g. a decoupled plan to refine.
    """
    t_start = time.perf_counter()
    fq = FleetQP(pb)
    L = fq.layout
    R = pb.radius_m
    buffer = settings.separation_buffer_m if settings.separation_buffer_m is not None else 1e-3 * R
    R_eff = R + buffer
    history: list[dict] = []
    qp_solves = 0

    def report(iteration, it, rho, accepted, rows, qp_iters, eps, extra=None):
        entry = dict(iteration=iteration, objective=it.effort, max_violation_m=it.max_violation_m,
                     trust_region_m=float(rho) if np.isfinite(rho) else None,
                     time_s=time.perf_counter() - t_start, accepted=bool(accepted),
                     rows=int(rows), qp_iterations=int(qp_iters), eps=eps, **(extra or {}))
        history.append(entry)
        if progress is not None:
            progress(entry)

    # 1. each vehicle's own optimum: the QP without separation rows
    zero = Iterate(np.zeros((L.num_vehicles, pb.num_steps + 1, 3)), np.zeros((L.num_vehicles, pb.num_steps + 1, 3)),
                   np.zeros((L.num_vehicles, pb.num_steps, 3)), 0.0, 0.0, 0.0, ())
    own_optimum = initial_a is None  # the start is each vehicle's own optimum (until a warm start)
    rho = settings.trust_region_m if settings.trust_region_m is not None else max(2.0 * R, 1.0)
    start_facts = {}  # how the start was found, for the first progress entry
    if initial_a is None:
        qp, _, _ = fq.build(SegmentRows.empty(), zero, np.inf, 0.0)
        res = solve_qp(qp, exact_solver(settings.solver), eps=1e-6, polish=True)
        qp_solves += 1
        if not res.ok:
            raise LimitsInfeasibleError(diagnose_limits(pb, settings))
        it = make_iterate(pb, *_reintegrate(pb, L.unpack(res.x)[2]))
        if worth_a_coarse_start(pb, settings, it):
            start = coarse_start(pb, settings)
            if start is not None:
                cand = make_iterate(pb, *_reintegrate(pb, start[0]))
                qp_solves += start[1]["coarse_qp_solves"]
                if cand.violation < it.violation:
                    it, own_optimum, start_facts = cand, False, dict(start="coarse", **start[1])
                    rho = settings.coarse_trust_region_factor * R
                    res = _given_start(L, it, res.iterations)
        if settings.warm_start == "roundabout" and it.max_violation_m > 0.0:
            from groundstation.planning.warmstart import roundabout_targets, track

            target = roundabout_targets(pb, it.p, it.v, it.a)
            a_w = track(fq, target, settings.solver) if target is not None else None
            if a_w is not None:
                qp_solves += 1
                cand = make_iterate(pb, *_reintegrate(pb, a_w))
                if cand.violation < it.violation:
                    it, own_optimum = cand, False
                    res = _given_start(L, it, res.iterations)
    else:
        it = make_iterate(pb, *_reintegrate(pb, np.asarray(initial_a, float)))
        res = _given_start(L, it, 0)
    report(0, it, rho, True, 0, res.iterations, 1e-6, start_facts)
    # OSQP's step size is not carried over from the first QP: without separation rows it settles
    # near 1e-2, and started there the first QP with rows needed 2-3x the iterations of
    # OSQP's default (performance.md, "step size")
    x_warm, rho_osqp = res.x, None
    warm_duals = None  # WarmDuals of the last accepted QP (OSQP only)
    #: keys of the pair rows within the working-set margin of binding at the last accepted solution
    binding_keys = np.zeros(0, dtype=np.int64)
    weight = settings.penalty_weight
    best_feasible = it if it.max_violation_m == 0.0 else None
    # the own optima are optimal when safe; a warm start (or a given start) still has to be improved
    converged = it.max_violation_m == 0.0 and own_optimum
    last_change = np.inf
    iteration = 0
    least_violation_m, improved_at = it.max_violation_m, 0
    while not converged and iteration < settings.max_iterations:
        if it.max_violation_m < 0.95 * least_violation_m:
            least_violation_m, improved_at = it.max_violation_m, iteration
        if (settings.stall_iterations is not None and it.max_violation_m > 1e-2 * R
                and iteration - improved_at >= settings.stall_iterations):
            break  # stalled while still colliding (not while closing the last millimetres)
        iteration += 1
        eps = settings.qp_eps if last_change > 0.01 else settings.qp_eps_final
        if it.max_violation_m > settings.coarse_violation_fraction * R:
            eps = settings.qp_eps_coarse  # far from feasible: the QP only has to point the way
        elif it.max_violation_m > 0 and it.max_violation_m < 1e-2 * R:
            # nearly safe: close the last millimetres accurately (at 1e-5 one QP of the 32-swap
            # took 4,475 ADMM iterations; at 1e-4 the whole plan took 1,425)
            eps = settings.qp_eps_final
        margin = settings.prune_margin_factor * min(rho, R)
        ci, cj, ck, dist = _pair_segments(pb, it.p, it.v, it.a, R_eff + margin)[:4]
        near = ck >= 1
        if settings.working_set_factor is not None:
            near &= ((dist < R_eff + settings.working_set_factor * R)
                     | np.isin(pair_keys(pb, ci, cj, ck), binding_keys))
        rows = pair_rows(pb, it, ci[near], cj[near], ck[near], R_eff)
        rows = rows.concat(obstacle_rows(pb, it, buffer + margin))
        rows = rows.concat(other_rows(pb, it, margin, R_eff))
        # from 1e-3 on to an interior-point method when the solver is OSQP (qp.EXACT_SOLVER)
        solver = exact_solver(settings.solver) if eps <= settings.qp_eps else settings.solver
        acc_rows = None  # every acceleration row
        if solver == "piqp" and settings.acceleration_working_set is not None:
            # the acceleration box's working set (PIQP only: it takes no warm start, while OSQP's
            # maps the static rows' duals by position)
            acc_rows = fq.acceleration_values(it.a) >= settings.acceleration_working_set * fq.acceleration_bound
        add_back_round = 0
        duals = warm_duals  # the next solve's dual warm start: the last round's, else the last accepted QP's
        while True:
            split = settings.coupling == "split" or (settings.coupling == "hybrid" and it.max_violation_m > 0.0)
            qrows = split_pair_rows(rows, it, pb.step_s) if split else rows
            qp, soft, need = fq.build(qrows, it, rho, weight, acc_rows)
            n_state = L.n_state
            x0 = np.concatenate([x_warm[:n_state], need])
            y0 = duals.for_rows(qrows, soft) if duals is not None else None
            res = solve_qp(qp, solver, x0=x0, y0=y0, rho=rho_osqp, eps=eps, polish=eps <= 1e-5)
            qp_solves += 1
            if not res.ok:
                break
            a_qp = L.unpack(res.x[:n_state])[2]
            cand = make_iterate(pb, *_reintegrate(pb, a_qp))
            # pairs the pruning left out but the new iterate brings close: add and re-solve
            extra = _missing_rows(pb, it, cand, rows, R_eff)
            if add_back_round == settings.max_add_back_rounds:
                extra = SegmentRows.empty()
            over = None
            if acc_rows is not None:
                # acceleration rows left out that the solution exceeds: always added (a QP's
                # solution must keep the box), the rows only change in number, so this ends
                over = ~acc_rows & (fq.acceleration_values(a_qp) > fq.acceleration_bound * (1.0 + 1e-6) + 1e-12)
                acc_rows = acc_rows | over
            if len(extra) == 0 and (over is None or not over.any()):
                break
            rows = rows.concat(extra)
            add_back_round += 1
            x_warm = res.x
            if res.y is not None:  # OSQP: the next round starts from this round's duals too
                duals = WarmDuals.of(res.y, qrows, soft, fq.n_static)
        if not res.ok:
            rho *= settings.beta_failure
            report(iteration, it, rho, False, len(rows), res.iterations, eps)
            if rho < settings.min_trust_region_m:
                break
            continue
        slack = res.x[L.n_state:]
        prev_violation = it.violation
        predicted = cand.effort + weight * float(np.sum(slack))
        actual_decrease = _merit(it, weight) - _merit(cand, weight)
        predicted_decrease = _merit(it, weight) - predicted
        if it.max_violation_m == 0.0 and predicted_decrease <= settings.epsilon * max(it.effort, 1e-9):
            # the model predicts no worthwhile decrease from a collision-free iterate: converged
            converged = True
            report(iteration, it, rho, False, len(rows), res.iterations, eps)
            break
        accepted = actual_decrease >= settings.alpha * predicted_decrease or (
            cand.violation <= it.violation and cand.effort <= it.effort * (1 + 1e-9)) or (
            # safety first: a collision-free candidate from a violating iterate is progress even
            # when the penalty weight is still too low for the merit to say so
            cand.max_violation_m == 0.0 and it.max_violation_m > 0.0)
        if accepted:
            change = abs(cand.effort - it.effort) / max(abs(it.effort), 1e-9)
            last_change = change
            grow = settings.beta_success
            if start_facts.get("start") == "coarse" and _step_reaches_trust_region(fq, res.x, it, rho):
                grow = settings.coarse_trust_region_growth
            it = cand
            rho *= grow
            x_warm, rho_osqp = res.x, res.rho
            warm_duals = WarmDuals.of(res.y, qrows, soft, fq.n_static) if res.y is not None else None
            if settings.working_set_factor is not None:
                binding = row_margins(rows, cand, pb.step_s) < settings.working_set_factor * R
                binding_keys = rows.keys[binding & (rows.j >= 0)]
            if it.max_violation_m == 0.0:
                best_feasible = it
                if change < settings.epsilon:
                    converged = True
            if it.max_violation_m > 0.0 and cand.violation > 0.5 * prev_violation:
                # slack still paid and not shrinking fast: raise the price
                weight = min(weight * 2.0, settings.penalty_max)
        else:
            rho *= settings.beta_failure
        report(iteration, it, rho, accepted, len(rows), res.iterations, eps)
        if rho < settings.min_trust_region_m:
            break

    final = it if it.max_violation_m == 0.0 else best_feasible
    if final is None and start_facts.get("start") == "coarse":
        # the coarse start led to no safe plan: plan from the own optima, as without it
        return solve_scp(pb, replace(settings, coarse_fraction=None), progress)
    if final is None:
        raise _no_safe_plan(pb, it, iteration)
    return SCPResult(final.a, final.p, final.v, history, converged=converged,
                     solve_time_s=time.perf_counter() - t_start, qp_solves=qp_solves)


def _no_safe_plan(pb: PlanningProblem, it: Iterate, iteration: int) -> InfeasibleError:
    """The error for a loop that ended without a collision-free iterate, naming its worst
    violation; ``.worst`` carries ``it.worst`` (kind, index, other index, t, distance) for
    callers that repair (decoupled.py)."""
    R = pb.radius_m
    kind, a_idx, b_idx, t, d = it.worst
    name = lambda n: pb.ids[n] if pb.ids else f"vehicle {n}"  # noqa: E731
    if kind == "other":
        other = pb.other_ids[b_idx] if pb.other_ids else f"fixed vehicle {b_idx}"
        error = InfeasibleError(
            f"no collision-free plan found after {iteration} SCP iterations: {name(a_idx)} and "
            f"{other} come {d:.3f} m apart at t = {t:.2f} s (radius of avoidance {R:g} m)")
    elif kind == "pair":
        error = InfeasibleError(
            f"no collision-free plan found after {iteration} SCP iterations: {name(a_idx)} and "
            f"{name(b_idx)} come {d:.3f} m apart at t = {t:.2f} s (radius of avoidance {R:g} m); "
            f"try a longer duration_s, a smaller radius_m, or looser limits")
    else:
        error = InfeasibleError(
            f"no obstacle-free plan found after {iteration} SCP iterations: {name(a_idx)} is "
            f"{-d:.3f} m inside obstacle {b_idx} at t = {t:.2f} s")
    error.worst = it.worst
    return error
