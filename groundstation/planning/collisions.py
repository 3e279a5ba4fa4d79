"""Continuous-time separation between vehicles and obstacles, and pair pruning.

Within step ``k`` every path is the quadratic ``p(t_k + tau) = p_k + v_k tau + a_k tau^2 / 2``,
``0 <= tau <= h``. Its quadratic Bezier control points are::

    b0 = p_k,   b1 = p_k + h/2 v_k,   b2 = p_k+1

and the segment lies in their convex hull. Separation uses the mission's ellipsoidal metric
``||E d||`` with ``E = diag(1, 1, 1/s)`` (``s`` = ``vertical_scale``, downwash).

The exact minimum of ``||E d(tau)||`` on a segment is found from the roots of the derivative of
the quartic ``||E d(tau)||^2`` (a cubic), so "safe in continuous time" is a statement about the
whole path, not about samples.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from groundstation.arrays import FloatArray, IntArray


def _kd_tree(points_m: FloatArray) -> Any:
    """``scipy.spatial.cKDTree(points_m)``, imported when first needed: scipy.spatial costs
    0.2-0.3 s to import, and a plan whose vehicles never come near each other needs no tree."""
    from scipy.spatial import cKDTree

    return cKDTree(points_m)


def metric_scale(vertical_scale: float) -> FloatArray:
    """Diagonal of ``E``: distances are measured as ``||(dx, dy, dz / s)||``."""
    return np.array([1.0, 1.0, 1.0 / float(vertical_scale)])


def bezier_points(p: FloatArray, v: FloatArray, step_s: float) -> FloatArray:
    """Control points of every segment: (N, K, 3 points, 3 axes) from p, v of shape (N, K+1, 3)."""
    b0 = p[:, :-1]
    b1 = p[:, :-1] + 0.5 * step_s * v[:, :-1]
    b2 = p[:, 1:]
    return np.stack([b0, b1, b2], axis=2)


def segment_bezier_points(p: FloatArray, v: FloatArray, step_s: float, n: IntArray, k: IntArray) -> FloatArray:
    """``bezier_points(p, v, step_s)[n, k]`` for the listed vehicle-steps only: (M, 3 points, 3)."""
    b0 = p[n, k]
    return np.stack([b0, b0 + 0.5 * step_s * v[n, k], p[n, k + 1]], axis=1)


def _cubic_roots(b2: FloatArray, b1: FloatArray, b0: FloatArray) -> FloatArray:
    """The roots of the monic cubics ``s^3 + b2 s^2 + b1 s + b0`` in closed form, (M, 3).

    With ``s = t - b2 / 3`` the depressed cubic ``t^3 + p t + q = 0`` has discriminant
    ``D = (q/2)^2 + (p/3)^3``. ``D > 0``: one real root by Cardano's formula in its
    cancellation-free form ``t = u - p / (3u)``, ``u = cbrt(-q/2 - sign(q) sqrt(D))``, and the
    complex pair's real part ``-t/2`` in the other two columns. ``D <= 0``: three real roots,
    ``t_m = 2 sqrt(-p/3) cos(acos(3q / (2p) sqrt(-3/p)) / 3 - 2 pi m / 3)``.
    """
    shift = b2 / 3.0
    p = b1 - b2 * shift
    q = (2.0 / 27.0) * b2**3 - shift * b1 + b0
    disc = (0.5 * q) ** 2 + (p / 3.0) ** 3
    one = disc > 0
    u = np.cbrt(-0.5 * q - np.copysign(np.sqrt(np.where(one, disc, 0.0)), q))
    t1 = np.where(u != 0.0, u - p / (3.0 * np.where(u != 0.0, u, 1.0)), 0.0)
    neg_p = np.where(p < 0, -p, 1.0)  # three real roots need p < 0 (p = 0 there: a triple root)
    arg = np.where(p < 0, -1.5 * q / neg_p * np.sqrt(3.0 / neg_p), 0.0)
    phi = np.arccos(np.clip(arg, -1.0, 1.0)) / 3.0
    mag = 2.0 * np.sqrt(np.where(p < 0, neg_p / 3.0, 0.0))
    out = np.empty((b2.size, 3))
    real = -0.5 * t1  # the complex pair's real part
    for m in range(3):
        three = mag * np.cos(phi - (2.0 * np.pi / 3.0) * m)
        out[:, m] = np.where(one, t1 if m == 0 else real, three) - shift
    return out


def _critical_points_unit(c3: FloatArray, c2: FloatArray, c1: FloatArray, c0: FloatArray) -> FloatArray:
    """Candidate minimisers in [0, 1] of a quartic whose derivative is ``c3 s^3 + c2 s^2 + c1 s + c0``,
    for many at once: (M, 3), every entry in [0, 1].

    Every real root of the derivative in [0, 1] is among them (and, harmlessly, the real part of
    a complex pair, or a clipped root outside [0, 1]: extra points can only bring a minimum
    found by evaluation closer to the true one). Closed form where the cubic term matters
    (``_cubic_roots``), the quadratic or linear formula where it does not, then two Newton
    steps on the full cubic to restore the digits the closed form loses.
    """
    M = c3.shape[0]
    scale = np.maximum(np.maximum(np.maximum(np.abs(c3), np.abs(c2)), np.maximum(np.abs(c1), np.abs(c0))), 1e-300)
    with np.errstate(all="ignore"):
        cubic = np.abs(c3) > 1e-6 * scale
        if cubic.all():  # the usual case: no gather and scatter
            s = _cubic_roots(c2 / c3, c1 / c3, c0 / c3)
        else:
            s = np.zeros((M, 3))
            ci = np.nonzero(cubic)[0]
            s[ci] = _cubic_roots(c2[ci] / c3[ci], c1[ci] / c3[ci], c0[ci] / c3[ci])
        li = np.nonzero(~cubic)[0]
        if li.size:
            a, b, c = c2[li], c1[li], c0[li]
            quad = np.abs(a) > 1e-12 * scale[li]
            sq = np.sqrt(np.maximum(b * b - 4.0 * a * c, 0.0))
            a_ = np.where(quad, a, 1.0)
            line = np.where(np.abs(b) > 0, -c / np.where(np.abs(b) > 0, b, 1.0), 0.0)
            s[li] = np.where(
                quad[:, None],
                np.stack([(-b + sq) / (2 * a_), (-b - sq) / (2 * a_), -b / (2 * a_)], axis=1),
                line[:, None],
            )
        # np.minimum(np.maximum()) is np.clip without its wrapper's cost
        s = np.minimum(np.maximum(np.where(np.isfinite(s), s, 0.0), -0.5), 1.5)
        c3, c2, c1, c0, tiny = c3[:, None], c2[:, None], c1[:, None], c0[:, None], 1e-12 * scale[:, None]
        for _ in range(2):
            g = ((c3 * s + c2) * s + c1) * s + c0
            dg = (3.0 * c3 * s + 2.0 * c2) * s + c1
            steep = np.abs(dg) > tiny
            step = np.where(steep, g / np.where(steep, dg, 1.0), 0.0)
            s = np.minimum(np.maximum(s - np.where(np.isfinite(step), step, 0.0), -0.5), 1.5)
    return np.minimum(np.maximum(s, 0.0), 1.0)


def segment_min_distance(
    d0: FloatArray, dv: FloatArray, da: FloatArray, step_s: float, scale: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Exact ``min_{0 <= tau <= h} ||E (d0 + dv tau + da tau^2 / 2)||`` for M relative segments.

    ``d0, dv, da`` are (M, 3): relative position, velocity and (constant) acceleration at the
    segment start. With ``s = tau / h`` and ``d(s) = d0 + (h dv) s + (h^2 da / 2) s^2 = A + B s
    + C s^2``, ``d/ds ||d||^2 / 2 = 2 C.C s^3 + 3 B.C s^2 + (B.B + 2 A.C) s + A.B``; the minimum is at
    ``s = 0``, ``s = 1`` or a real root of that cubic in (0, 1) (``_critical_points_unit``).
    Returns (distance, tau_s).
    """
    e = np.ones(3) if scale is None else scale
    A = d0 * e
    B = dv * e * step_s
    C = da * e * (0.5 * step_s * step_s)
    c3 = 2.0 * np.einsum("md,md->m", C, C)
    c2 = 3.0 * np.einsum("md,md->m", B, C)
    c1 = np.einsum("md,md->m", B, B) + 2.0 * np.einsum("md,md->m", A, C)
    c0 = np.einsum("md,md->m", A, B)
    s = np.empty((A.shape[0], 5))  # the ends s = 0 and 1, then the critical points
    s[:, 0], s[:, 1], s[:, 2:] = 0.0, 1.0, _critical_points_unit(c3, c2, c1, c0)
    pts = A[:, None, :] + B[:, None, :] * s[..., None] + C[:, None, :] * (s * s)[..., None]
    dist2 = np.einsum("mcd,mcd->mc", pts, pts)
    best = np.argmin(dist2, axis=1)
    rows = np.arange(A.shape[0])
    return np.sqrt(dist2[rows, best]), s[rows, best] * step_s


def segment_distance_lower_bound(
    d0: FloatArray, dv: FloatArray, da: FloatArray, step_s: float, scale: FloatArray | None = None
) -> FloatArray:
    """A lower bound on ``segment_min_distance(d0, dv, da, step_s, scale)[0]``, for M relative
    segments at a fraction of its cost.

    The relative segment ``d(s) = A + B s + C s^2`` (``segment_min_distance``) is the quadratic
    Bezier curve with control points ``q0 = A``, ``q1 = A + B / 2``, ``q2 = A + B + C`` and lies in
    their convex hull, so for any unit vector ``u``, ``||d(s)|| >= u . d(s) >= min_c u . q_c``.
    Taken for ``u`` along ``q0`` and along ``q2``, the larger of the two bounds.
    """
    e = np.ones(3) if scale is None else scale
    q0 = d0 * e
    q1 = q0 + dv * e * (0.5 * step_s)
    q2 = q0 + (dv * step_s + da * (0.5 * step_s * step_s)) * e
    n0 = np.sqrt(np.einsum("md,md->m", q0, q0))
    n2 = np.sqrt(np.einsum("md,md->m", q2, q2))
    # u . q = (q . q0) / |q0|; where q0 = 0 the products are 0 too, and so is the bound
    lb0 = np.minimum(
        n0, np.minimum(np.einsum("md,md->m", q1, q0), np.einsum("md,md->m", q2, q0)) / np.maximum(n0, 1e-300)
    )
    lb2 = np.minimum(
        n2, np.minimum(np.einsum("md,md->m", q0, q2), np.einsum("md,md->m", q1, q2)) / np.maximum(n2, 1e-300)
    )
    bound: FloatArray = np.maximum(lb0, lb2)
    return bound


def segment_motion_bound(p: FloatArray, v: FloatArray, step_s: float, scale: FloatArray) -> FloatArray:
    """Per vehicle and segment, a radius around ``p_k`` (in the metric ``E``) containing the segment.

    The segment lies in the hull of its control points, so ``max(||E(b1 - b0)||, ||E(b2 - b0)||)``
    bounds its distance from ``b0``. Shape (N, K).
    """
    b = bezier_points(p, v, step_s) * scale
    bound: FloatArray = np.maximum(
        np.linalg.norm(b[:, :, 1] - b[:, :, 0], axis=-1), np.linalg.norm(b[:, :, 2] - b[:, :, 0], axis=-1)
    )
    return bound


#: Up to this many vehicles ``candidate_pair_segments`` computes all N (N - 1) K / 2 pair
#: distances at once; above, a KD-tree per step (its cost grows with the pairs actually near each
#: other). Measured on straight-line moves: 4.6 against 11.2 ms at N = 64, K = 60 (the 64-swap),
#: 17 against 18 ms at N = 100, K = 100, 85 against 31 ms at N = 200, K = 100; and below the
#: threshold a plan never imports scipy.spatial (0.1-0.25 s of a process).
DENSE_PAIR_SEARCH_MAX_N = 100


@lru_cache(maxsize=8)
def _upper_pairs(num_vehicles: int) -> tuple[IntArray, IntArray]:
    """Every pair ``i < j`` of ``num_vehicles``, i-major (``numpy.triu_indices``)."""
    i, j = np.triu_indices(num_vehicles, 1)
    return i, j


def candidate_pair_segments(
    p: FloatArray, v: FloatArray, step_s: float, radius_m: float, scale: FloatArray, motion: FloatArray | None = None
) -> tuple[IntArray, IntArray, IntArray]:
    """All (i, j, k), ``i < j``, whose segments ``k`` may come within ``radius_m`` (metric ``E``).

    Complete: if two segments come within ``radius_m`` anywhere, their starts are within
    ``radius_m + m_i + m_j`` (``m`` = ``segment_motion_bound``, computed here unless the caller
    passes it as ``motion``), so a KD-tree query at every sample with radius ``radius_m + 2 max m``
    finds every such pair. Cost grows with the number of pairs actually near each other, not with
    N^2.
    """
    N, K1, _ = p.shape
    K = K1 - 1
    if N < 2:
        empty = np.zeros(0, dtype=int)
        return empty, empty, empty
    if motion is None:
        motion = segment_motion_bound(p, v, step_s, scale)
    ps = p * scale
    if N <= DENSE_PAIR_SEARCH_MAX_N:
        # every pair at every step at once (0.2 ms instead of 3.5 ms for a loop over 49 steps at
        # N = 20), in the loop's order (k, i, j)
        i, j = _upper_pairs(N)
        d = ps[j, :-1] - ps[i, :-1]  # (pairs, K, 3)
        dist = np.sqrt(np.einsum("pkd,pkd->kp", d, d))
        reach = radius_m + motion.T[:, i] + motion.T[:, j]  # (K, pairs)
        kk, pair = np.nonzero(dist <= reach)
        return i[pair], j[pair], kk
    out_i, out_j, out_k = [], [], []
    for k in range(K):
        r = radius_m + 2.0 * float(motion[:, k].max())
        pairs = _kd_tree(ps[:, k, :]).query_pairs(r, output_type="ndarray")
        if pairs.size == 0:
            continue
        ii, jj = pairs[:, 0], pairs[:, 1]
        keep = np.linalg.norm(ps[ii, k] - ps[jj, k], axis=1) <= radius_m + motion[ii, k] + motion[jj, k]
        out_i.append(ii[keep])
        out_j.append(jj[keep])
        out_k.append(np.full(int(keep.sum()), k))
    if not out_i:
        empty = np.zeros(0, dtype=int)
        return empty, empty, empty
    i = np.concatenate(out_i)
    j = np.concatenate(out_j)
    kk = np.concatenate(out_k)
    swap = i > j
    i[swap], j[swap] = j[swap], i[swap]
    return i, j, kk


def pair_segment_distances(
    p: FloatArray, v: FloatArray, a: FloatArray, step_s: float, i: IntArray, j: IntArray, k: IntArray, scale: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Exact continuous-time minimum distance (metric ``E``) of each listed pair segment, and its tau."""
    if i.size == 0:
        return np.zeros(0), np.zeros(0)
    d0 = p[i, k] - p[j, k]
    dv = v[i, k] - v[j, k]
    da = a[i, k] - a[j, k]
    return segment_min_distance(d0, dv, da, step_s, scale)


def closest_approach(
    p: FloatArray,
    v: FloatArray,
    a: FloatArray,
    step_s: float,
    radius_m: float,
    scale: FloatArray,
    search_radius_m: float | None = None,
) -> tuple[float, int, int, float, tuple[IntArray, IntArray, IntArray, FloatArray, FloatArray]]:
    """Continuous-time closest approach over the whole fleet.

    Returns ``(distance_m, i, j, t_s, violations)`` where ``violations`` lists every pair segment
    closer than ``radius_m`` as arrays ``(i, j, k, distance_m, tau_s)``. Pairs farther apart than
    ``search_radius_m`` (default: ``radius_m``) are not examined for the minimum; with two or
    fewer vehicles or none near, distance is ``inf``.

    The search starts at ``1.25 radius_m`` and doubles up to ``search_radius_m`` only while it
    finds nothing closer than its radius (the candidate search is complete, so a minimum below
    the radius searched is the global one). Exact distances are computed only for segments
    whose lower bound ``||E(p_i - p_j)|| - m_i - m_j`` does not exceed both ``radius_m`` and the
    smallest distance seen at a sample (``candidate_pair_segments``): the others can neither
    violate nor be the minimum.
    """
    r_max = search_radius_m if search_radius_m is not None else radius_m
    r = min(1.25 * radius_m, r_max)
    empty = np.zeros(0, dtype=int)
    motion = segment_motion_bound(p, v, step_s, scale)
    while True:
        i, j, k = candidate_pair_segments(p, v, step_s, r, scale, motion)
        if i.size:
            start = np.linalg.norm((p[i, k] - p[j, k]) * scale, axis=1)
            end = np.linalg.norm((p[i, k + 1] - p[j, k + 1]) * scale, axis=1)
            lower = start - motion[i, k] - motion[j, k]
            need = lower <= max(radius_m, float(np.minimum(start, end).min()))
            i, j, k = i[need], j[need], k[need]
            dist, tau = pair_segment_distances(p, v, a, step_s, i, j, k, scale)
            best = int(np.argmin(dist))
            if dist[best] <= r or r >= r_max:
                bad = dist < radius_m
                return (
                    float(dist[best]),
                    int(i[best]),
                    int(j[best]),
                    float(k[best] * step_s + tau[best]),
                    (i[bad], j[bad], k[bad], dist[bad], tau[bad]),
                )
        if r >= r_max:
            return np.inf, -1, -1, 0.0, (empty, empty, empty, np.zeros(0), np.zeros(0))
        r = min(2.0 * r, r_max)


def closest_approach_per_vehicle(
    p: FloatArray, v: FloatArray, a: FloatArray, step_s: float, scale: FloatArray, search_radius_m: float
) -> tuple[FloatArray, IntArray, FloatArray]:
    """For each vehicle, the closest approach to any other (distance, other index, time).

    Only pairs within ``search_radius_m`` are examined; vehicles with no neighbour that close
    get ``inf`` and index -1. Exact distances are computed only for segments that could be a
    vehicle's closest: a segment whose lower bound ``||E(p_i - p_j)|| - m_i - m_j`` exceeds the
    smallest sampled distance of both its vehicles cannot be (as in ``closest_approach``). Of
    equal distances the first pair segment found is kept.
    """
    N = p.shape[0]
    best_d = np.full(N, np.inf)
    best_j = np.full(N, -1)
    best_t = np.zeros(N)
    motion = segment_motion_bound(p, v, step_s, scale)
    i, j, k = candidate_pair_segments(p, v, step_s, search_radius_m, scale, motion)
    if not i.size:
        return best_d, best_j, best_t
    start = np.linalg.norm((p[i, k] - p[j, k]) * scale, axis=1)
    end = np.linalg.norm((p[i, k + 1] - p[j, k + 1]) * scale, axis=1)
    sampled = np.full(N, np.inf)  # an upper bound on each vehicle's closest approach
    np.minimum.at(sampled, i, np.minimum(start, end))
    np.minimum.at(sampled, j, np.minimum(start, end))
    need = start - motion[i, k] - motion[j, k] <= np.maximum(sampled[i], sampled[j])
    i, j, k = i[need], j[need], k[need]
    dist, tau = pair_segment_distances(p, v, a, step_s, i, j, k, scale)
    me = np.concatenate([i, j])
    other = np.concatenate([j, i])
    d2 = np.concatenate([dist, dist])
    t2 = np.concatenate([k * step_s + tau] * 2)
    order = np.lexsort((np.arange(me.size), d2, me))  # per vehicle, smallest distance first
    first = order[np.r_[True, me[order][1:] != me[order][:-1]]]
    best_d[me[first]], best_j[me[first]], best_t[me[first]] = d2[first], other[first], t2[first]
    return best_d, best_j, best_t


# ----------------------------------------------------------------------------------------------
# Static obstacles
# ----------------------------------------------------------------------------------------------


def sphere_segment_distance(
    p: FloatArray, v: FloatArray, a: FloatArray, step_s: float, center_m: FloatArray, radius_m: float
) -> tuple[FloatArray, FloatArray]:
    """Exact minimum over each segment of ``||p(t) - c|| - r`` for one sphere; (N, K) and tau."""
    N, K1, _ = p.shape
    K = K1 - 1
    d0 = (p[:, :-1] - center_m).reshape(-1, 3)
    dist, tau = segment_min_distance(d0, v[:, :-1].reshape(-1, 3), a[:, :K].reshape(-1, 3), step_s)
    return (dist - radius_m).reshape(N, K), tau.reshape(N, K)


def cylinder_segment_distance(
    p: FloatArray,
    v: FloatArray,
    a: FloatArray,
    step_s: float,
    center_xy_m: FloatArray,
    radius_m: float,
    z_min_m: float,
    z_max_m: float,
) -> tuple[FloatArray, FloatArray]:
    """Horizontal clearance ``min ||p_xy(t) - c|| - r`` of each segment that reaches the cylinder's
    height band ``[z_min, z_max]``; ``+inf`` for segments entirely above or below it. (N, K), tau.
    """
    N, K1, _ = p.shape
    K = K1 - 1
    scale = np.array([1.0, 1.0, 0.0])
    c = np.array([center_xy_m[0], center_xy_m[1], 0.0])
    d0 = (p[:, :-1] - c).reshape(-1, 3)
    vv = v[:, :-1].reshape(-1, 3)
    aa = a[:, :K].reshape(-1, 3)
    dist, tau = segment_min_distance(d0, vv, aa, step_s, scale)
    # Height range of each segment (exact extremes of the quadratic z(tau)).
    z0, vz, az = d0[:, 2], vv[:, 2], aa[:, 2]
    zs = [z0, z0 + vz * step_s + 0.5 * az * step_s**2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(np.abs(az) > 0, -vz / az, -1.0)
    inside = (t_star > 0) & (t_star < step_s)
    zs.append(np.where(inside, z0 + vz * t_star + 0.5 * az * t_star**2, z0))
    zlo = np.minimum.reduce(zs)
    zhi = np.maximum.reduce(zs)
    overlaps = (zhi >= z_min_m) & (zlo <= z_max_m)
    # Conservative: a segment that touches the height band counts with its whole horizontal
    # minimum (it never reports a violation as safe).
    clearance = np.where(overlaps, dist - radius_m, np.inf)
    return clearance.reshape(N, K), tau.reshape(N, K)
