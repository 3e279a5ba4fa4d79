"""Linearised separation rows around an iterate (seed report eqs. 27-28), in continuous time.

Around the iterate ``q`` each pair-step within reach gets the half-space (eq. 28)::

    eta . E (p_i - p_j) >= R,        eta = E d^q / ||E d^q||,

with ``d^q`` the relative position at the step's closest point in ``q``. Since ``||eta|| = 1``
the half-space implies ``||E (p_i - p_j)|| >= R`` (Cauchy-Schwarz): the linearisation is
conservative. Within a step each path is a quadratic in ``t``, inside the convex hull of its
Bezier control points ``b0 = p_k``, ``b1 = p_k + h/2 v_k``, ``b2 = p_k+1``; the row is imposed on
the three control points of the relative path, ``g . (b_m^i - b_m^j) >= rhs`` with ``g = E eta``,
so the whole segment, not only its samples, is on the safe side. Control points fixed by the
boundary conditions get no row (``_control_point_mask``), and steps touching them are linearised
at the fixed point.

Where a pair is in conflict (``||E d|| < R``) ``eta`` is tilted towards ``z x w`` (``w`` the
relative velocity: both pass on their right) by the amount of the conflict
(``_separation_direction``; docs/planner.md, "Degenerate encounters"). Obstacles get
``g . b_m^i >= r + g . c`` (``obstacle_rows``), fixed vehicles ``g . b_m^i >= R + g . b_m^o``
(``other_rows``). ``split_pair_rows`` splits a pair row into two one-vehicle rows that each take
half of the change the pair needs (method ``split``). ``missing_rows`` finds the pair-steps a
QP's solution brings within R that had no row (the add-back rounds of ``scp.solve_scp``).

Every row is keyed (``pair_keys``: by pair and step) so that it can be recognised across
iterations: the working set and the dual warm start (``fleet_qp.WarmDuals``) map rows by key.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from groundstation.arrays import BoolArray, FloatArray, IntArray
from groundstation.planning import collisions as col
from groundstation.planning.iterate import Iterate, other_segments_within, pair_segments
from groundstation.planning.problem import PlanningProblem

G = TypeVar("G", bound=np.generic)


@dataclass
class SegmentRows:
    """Linearised constraints, one slack each: ``g . (b_m^i - b_m^j) + s >= rhs`` for the control
    points ``m`` in ``mask`` of step ``k`` (``j = -1``: an obstacle, no second vehicle)."""

    keys: IntArray  # (M,) int64, unique, sorted: identifies the constraint across iterations
    i: IntArray
    j: IntArray
    k: IntArray
    g: FloatArray  # (M, 3) coefficient on the relative position
    rhs: FloatArray  # (M, 3): right-hand side per control point
    mask: BoolArray  # (M, 3) bool: which control points get a row

    @classmethod
    def empty(cls) -> SegmentRows:
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z, z, z, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3), bool))

    def __len__(self) -> int:
        return self.keys.size

    def concat(self, other: SegmentRows) -> SegmentRows:
        if len(other) == 0:
            return self
        keys = np.concatenate([self.keys, other.keys])
        order = np.argsort(keys, kind="stable")

        def cat(a: NDArray[G], b: NDArray[G]) -> NDArray[G]:
            return np.concatenate([a, b])[order]

        return SegmentRows(
            keys[order],
            cat(self.i, other.i),
            cat(self.j, other.j),
            cat(self.k, other.k),
            cat(self.g, other.g),
            cat(self.rhs, other.rhs),
            cat(self.mask, other.mask),
        )


def _control_point_mask(k: IntArray, K: int) -> BoolArray:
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


def _separation_direction(d: FloatArray, w: FloatArray, radius_m: float, i: IntArray, j: IntArray) -> FloatArray:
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
    eta: FloatArray = dhat + kappa[:, None] * right
    en = np.linalg.norm(eta, axis=1)
    eta = np.where(en[:, None] > 1e-12, eta / np.maximum(en, 1e-300)[:, None], fallback)
    return eta


def _relative_state(
    dp: FloatArray, dv: FloatArray, da: FloatArray, tau: FloatArray, scale: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Scaled relative position and velocity ``tau`` into a step (the linearisation point)."""
    d = (dp + dv * tau[:, None] + 0.5 * da * (tau**2)[:, None]) * scale
    w = (dv + da * tau[:, None]) * scale
    return d, w


def in_sorted(values: IntArray, sorted_keys: IntArray) -> BoolArray:
    """``np.isin(values, sorted_keys)`` for sorted keys (``SegmentRows.keys``), by binary search."""
    if sorted_keys.size == 0 or values.size == 0:
        return np.zeros(values.shape, dtype=bool)
    pos = np.minimum(np.searchsorted(sorted_keys, values), sorted_keys.size - 1)
    found: BoolArray = sorted_keys[pos] == values
    return found


def pair_keys(pb: PlanningProblem, i: IntArray, j: IntArray, k: IntArray) -> IntArray:
    """The key of pair-step (i, j, k), i < j: the same in every iteration."""
    return (np.asarray(i, np.int64) * pb.num_vehicles + j) * pb.num_steps + k


def row_margins(rows: SegmentRows, it: Iterate, step_s: float) -> FloatArray:
    """``min_m (g . (b_m^i - b_m^j) - rhs)`` per row at ``it`` over its control points ``m``:
    how far the iterate is inside the row's half-space (negative: violated)."""
    if len(rows) == 0:
        return np.zeros(0)
    bi = col.segment_bezier_points(it.p, it.v, step_s, rows.i, rows.k)  # (M, 3 points, 3)
    bj_any = col.segment_bezier_points(it.p, it.v, step_s, np.maximum(rows.j, 0), rows.k)
    bj = np.where((rows.j >= 0)[:, None, None], bj_any, 0.0)
    val = np.einsum("md,mcd->mc", rows.g, bi - bj)
    margins: FloatArray = np.where(rows.mask, val - rows.rhs, np.inf).min(axis=1)
    return margins


def pair_rows(
    pb: PlanningProblem,
    it: Iterate,
    i: IntArray,
    j: IntArray,
    k: IntArray,
    radius_eff_m: float,
    tau_s: FloatArray | None = None,
) -> SegmentRows:
    """Linearised pair rows for steps ``k`` of pairs ``(i, j)`` around the iterate ``it``;
    ``tau_s``: the time of each pair-step's closest approach in ``it`` where the caller has it
    (``iterate.pair_segments``), else found here (``collisions.pair_segment_distances``)."""
    if i.size == 0:
        return SegmentRows.empty()
    K, h, e = pb.num_steps, pb.step_s, pb.scale
    tau = col.pair_segment_distances(it.p, it.v, it.a, h, i, j, k, e)[1] if tau_s is None else tau_s
    tau = np.where(k == 1, 0.0, np.where(k == K - 1, h, tau))
    dp = it.p[i, k] - it.p[j, k]
    dv = it.v[i, k] - it.v[j, k]
    da = it.a[i, k] - it.a[j, k]
    d, w = _relative_state(dp, dv, da, tau, e)
    eta = _separation_direction(d, w, pb.radius_m, i, j)
    g = eta * e  # eta . E d  =  (E eta) . d
    keys = pair_keys(pb, i, j, k)
    order = np.argsort(keys)
    return SegmentRows(
        keys[order],
        i[order],
        j[order],
        k[order],
        g[order],
        np.full((i.size, 3), radius_eff_m),
        _control_point_mask(k[order], K),
    )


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
        pt = it.p[vi, vk] + it.v[vi, vk] * t[:, None] + 0.5 * it.a[vi, vk] * (t**2)[:, None]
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
        pt = it.p[vi, vk] + it.v[vi, vk] * t[:, None] + 0.5 * it.a[vi, vk] * (t**2)[:, None]
        g = (pt - c3) * np.array([1.0, 1.0, 0.0])
        gn = np.linalg.norm(g, axis=1)
        g = np.where(gn[:, None] > 1e-9, g / np.maximum(gn, 1e-300)[:, None], np.array([1.0, 0, 0]))
        parts.append((o, vi, vk, g, r + g @ c3))
    rows = SegmentRows.empty()
    for o, vi, vk, g, rhs in parts:
        if vi.size == 0:
            continue
        keys = base + (np.int64(o) * N + vi) * K + vk
        rows = rows.concat(
            SegmentRows(
                keys.astype(np.int64),
                vi,
                np.full(vi.size, -1),
                vk,
                g,
                np.repeat(rhs[:, None], 3, axis=1),
                _control_point_mask(vk, K),
            )
        )
    return rows


def other_rows(pb: PlanningProblem, it: Iterate, margin_m: float, radius_eff_m: float) -> SegmentRows:
    """Rows keeping planned vehicles off the fixed trajectories ``pb.others``:
    ``g . b_m^i >= R + g . b_m^o`` per control point, ``g = E eta`` linearised as for pairs."""
    if not pb.others:
        return SegmentRows.empty()
    i, o, k, dist, tau = other_segments_within(pb, it, radius_eff_m + margin_m)
    keep = (dist < radius_eff_m + margin_m) & (k >= 1)
    return other_rows_for(pb, it, i[keep], o[keep], k[keep], radius_eff_m, tau[keep])


def _other_keys(pb: PlanningProblem, i: IntArray, o: IntArray, k: IntArray) -> IntArray:
    """The key of (planned vehicle i, fixed vehicle o, step k): above every pair and obstacle key."""
    N, K = pb.num_vehicles, pb.num_steps
    base = np.int64(N) * N * K + np.int64(len(pb.spheres) + len(pb.cylinders)) * N * K
    return base + (o.astype(np.int64) * N + i) * K + k


def other_rows_for(
    pb: PlanningProblem,
    it: Iterate,
    i: IntArray,
    o: IntArray,
    k: IntArray,
    radius_eff_m: float,
    tau_s: FloatArray | None = None,
) -> SegmentRows:
    """Rows for the listed (planned vehicle i, fixed vehicle o, step k), linearised around ``it``;
    ``tau_s``: the time of each one's closest approach in ``it`` where the caller has it
    (``iterate.other_segments``), else found here."""
    if i.size == 0:
        return SegmentRows.empty()
    K, h, e = pb.num_steps, pb.step_s, pb.scale
    op, ov, oa = pb.others
    dp, dv, da = it.p[i, k] - op[o, k], it.v[i, k] - ov[o, k], it.a[i, k] - oa[o, k]
    tau = col.segment_min_distance(dp, dv, da, h, e)[1] if tau_s is None else tau_s
    tau = np.where(k == 1, 0.0, np.where(k == K - 1, h, tau))
    d, w = _relative_state(dp, dv, da, tau, e)
    g = _separation_direction(d, w, pb.radius_m, i, o) * e
    bo = col.segment_bezier_points(op, ov, h, o, k)  # (M, 3 points, 3)
    rhs = radius_eff_m + np.einsum("md,mcd->mc", g, bo)
    keys = _other_keys(pb, i, o, k)
    order = np.argsort(keys)
    return SegmentRows(
        keys[order], i[order], np.full(i.size, -1), k[order], g[order], rhs[order], _control_point_mask(k[order], K)
    )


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
    i, j, k, g = rows.i[pair], rows.j[pair], rows.k[pair], rows.g[pair]
    gbi = np.einsum("md,mcd->mc", g, col.segment_bezier_points(it.p, it.v, step_s, i, k))
    gbj = np.einsum("md,mcd->mc", g, col.segment_bezier_points(it.p, it.v, step_s, j, k))
    half = 0.5 * (rows.rhs[pair] - (gbi - gbj))
    offset = np.int64(1) << np.int64(62)
    keys = offset + 2 * rows.keys[pair]
    out = SegmentRows(keys, i, np.full(i.size, -1), k, g, gbi + half, rows.mask[pair])
    out = out.concat(SegmentRows(keys + 1, j, np.full(j.size, -1), k, -g, -gbj + half, rows.mask[pair]))
    rest = ~pair
    return out.concat(
        SegmentRows(
            rows.keys[rest], rows.i[rest], rows.j[rest], rows.k[rest], rows.g[rest], rows.rhs[rest], rows.mask[rest]
        )
    )


def missing_rows(
    pb: PlanningProblem, it: Iterate, cand: Iterate, rows: SegmentRows, radius_eff_m: float
) -> SegmentRows:
    """Rows (linearised around ``it``) for pair-steps the pruning left out but ``cand`` brings
    within ``radius_eff_m``."""
    segs = cand.pair_segments
    if segs is None or segs[5] < radius_eff_m:
        segs = pair_segments(pb, cand.p, cand.v, cand.a, radius_eff_m)
    ni, nj, nk, nd = segs[:4]
    close = (nd < radius_eff_m) & (nk >= 1)
    ni, nj, nk = ni[close], nj[close], nk[close]
    missing = ~in_sorted(pair_keys(pb, ni, nj, nk), rows.keys)
    extra = pair_rows(pb, it, ni[missing], nj[missing], nk[missing], radius_eff_m)
    if pb.others:
        oi, oo, ok, od, _ = other_segments_within(pb, cand, radius_eff_m)
        close = (od < radius_eff_m) & (ok >= 1)
        oi, oo, ok = oi[close], oo[close], ok[close]
        missing = ~in_sorted(_other_keys(pb, oi, oo, ok), rows.keys)
        extra = extra.concat(other_rows_for(pb, it, oi[missing], oo[missing], ok[missing], radius_eff_m))
    return extra
