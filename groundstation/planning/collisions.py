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

import numpy as np
from scipy.spatial import cKDTree


def metric_scale(vertical_scale: float) -> np.ndarray:
    """Diagonal of ``E``: distances are measured as ``||(dx, dy, dz / s)||``."""
    return np.array([1.0, 1.0, 1.0 / float(vertical_scale)])


def bezier_points(p: np.ndarray, v: np.ndarray, step_s: float) -> np.ndarray:
    """Control points of every segment: (N, K, 3 points, 3 axes) from p, v of shape (N, K+1, 3)."""
    b0 = p[:, :-1]
    b1 = p[:, :-1] + 0.5 * step_s * v[:, :-1]
    b2 = p[:, 1:]
    return np.stack([b0, b1, b2], axis=2)


def _cubic_roots_unit(c3, c2, c1, c0):
    """Real roots in [0, 1] of ``c3 s^3 + c2 s^2 + c1 s + c0`` for many cubics at once.

    Returns an (M, 3) array with NaN where there is no root. Near-degenerate leading
    coefficients fall back to the quadratic / linear formula.
    """
    M = c3.shape[0]
    out = np.full((M, 3), np.nan)
    scale = np.maximum.reduce([np.abs(c3), np.abs(c2), np.abs(c1), np.abs(c0), np.full(M, 1e-300)])
    cubic = np.abs(c3) > 1e-10 * scale
    if np.any(cubic):
        b2 = c2[cubic] / c3[cubic]
        b1 = c1[cubic] / c3[cubic]
        b0 = c0[cubic] / c3[cubic]
        comp = np.zeros((b0.size, 3, 3))
        comp[:, 0, :] = -np.stack([b2, b1, b0], axis=1)
        comp[:, 1, 0] = 1.0
        comp[:, 2, 1] = 1.0
        roots = np.linalg.eigvals(comp)
        real = np.abs(roots.imag) <= 1e-7 * np.maximum(1.0, np.abs(roots.real))
        r = np.where(real, roots.real, np.nan)
        out[cubic] = r
    quad = ~cubic & (np.abs(c2) > 1e-10 * scale)
    if np.any(quad):
        a, b, c = c2[quad], c1[quad], c0[quad]
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        out[quad, 0] = (-b + sq) / (2 * a)
        out[quad, 1] = (-b - sq) / (2 * a)
    lin = ~cubic & ~quad & (np.abs(c1) > 1e-300)
    if np.any(lin):
        out[lin, 0] = -c0[lin] / c1[lin]
    out[(out < 0) | (out > 1)] = np.nan
    return out


def segment_min_distance(d0: np.ndarray, dv: np.ndarray, da: np.ndarray, step_s: float,
                         scale: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``min_{0 <= tau <= h} ||E (d0 + dv tau + da tau^2 / 2)||`` for M relative segments.

    ``d0, dv, da`` are (M, 3): relative position, velocity and (constant) acceleration at the
    segment start. With ``s = tau / h`` and ``d(s) = d0 + (h dv) s + (h^2 da / 2) s^2 = A + B s
    + C s^2``, ``d/ds ||d||^2 / 2 = 2 C.C s^3 + 3 B.C s^2 + (B.B + 2 A.C) s + A.B``; the minimum is at
    ``s = 0``, ``s = 1`` or a real root of that cubic in (0, 1). Returns (distance, tau_s).
    """
    e = np.ones(3) if scale is None else scale
    A = d0 * e
    B = dv * e * step_s
    C = da * e * (0.5 * step_s * step_s)
    c3 = 2.0 * np.einsum("md,md->m", C, C)
    c2 = 3.0 * np.einsum("md,md->m", B, C)
    c1 = np.einsum("md,md->m", B, B) + 2.0 * np.einsum("md,md->m", A, C)
    c0 = np.einsum("md,md->m", A, B)
    roots = _cubic_roots_unit(c3, c2, c1, c0)
    s = np.concatenate([np.zeros((A.shape[0], 1)), np.ones((A.shape[0], 1)), roots], axis=1)
    s_filled = np.where(np.isnan(s), 0.0, s)
    pts = A[:, None, :] + B[:, None, :] * s_filled[..., None] + C[:, None, :] * (s_filled ** 2)[..., None]
    dist = np.linalg.norm(pts, axis=2)
    dist[np.isnan(s)] = np.inf
    best = np.argmin(dist, axis=1)
    rows = np.arange(A.shape[0])
    return dist[rows, best], s_filled[rows, best] * step_s


def segment_motion_bound(p: np.ndarray, v: np.ndarray, step_s: float, scale: np.ndarray) -> np.ndarray:
    """Per vehicle and segment, a radius around ``p_k`` (in the metric ``E``) containing the segment.

    The segment lies in the hull of its control points, so ``max(||E(b1 - b0)||, ||E(b2 - b0)||)``
    bounds its distance from ``b0``. Shape (N, K).
    """
    b = bezier_points(p, v, step_s) * scale
    return np.maximum(np.linalg.norm(b[:, :, 1] - b[:, :, 0], axis=-1),
                      np.linalg.norm(b[:, :, 2] - b[:, :, 0], axis=-1))


def candidate_pair_segments(p: np.ndarray, v: np.ndarray, step_s: float, radius_m: float,
                            scale: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (i, j, k), ``i < j``, whose segments ``k`` may come within ``radius_m`` (metric ``E``).

    Complete: if two segments come within ``radius_m`` anywhere, their starts are within
    ``radius_m + m_i + m_j`` (``m`` = ``segment_motion_bound``), so a KD-tree query at every
    sample with radius ``radius_m + 2 max m`` finds every such pair. Cost grows with the number of
    pairs actually near each other, not with N^2.
    """
    N, K1, _ = p.shape
    K = K1 - 1
    if N < 2:
        empty = np.zeros(0, dtype=int)
        return empty, empty, empty
    motion = segment_motion_bound(p, v, step_s, scale)
    ps = p * scale
    out_i, out_j, out_k = [], [], []
    for k in range(K):
        r = radius_m + 2.0 * float(motion[:, k].max())
        if N <= 48:
            d = ps[:, None, k, :] - ps[None, :, k, :]
            dist = np.sqrt(np.einsum("ijd,ijd->ij", d, d))
            ii, jj = np.nonzero(np.triu(dist <= r, 1))
        else:
            pairs = cKDTree(ps[:, k, :]).query_pairs(r, output_type="ndarray")
            if pairs.size == 0:
                continue
            ii, jj = pairs[:, 0], pairs[:, 1]
        if ii.size == 0:
            continue
        keep = np.linalg.norm(ps[ii, k] - ps[jj, k], axis=1) <= radius_m + motion[ii, k] + motion[jj, k]
        out_i.append(ii[keep])
        out_j.append(jj[keep])
        out_k.append(np.full(int(keep.sum()), k))
    if not out_i:
        empty = np.zeros(0, dtype=int)
        return empty, empty, empty
    i = np.concatenate(out_i)
    j = np.concatenate(out_j)
    k = np.concatenate(out_k)
    swap = i > j
    i[swap], j[swap] = j[swap], i[swap]
    return i, j, k


def pair_segment_distances(p: np.ndarray, v: np.ndarray, a: np.ndarray, step_s: float,
                           i: np.ndarray, j: np.ndarray, k: np.ndarray,
                           scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact continuous-time minimum distance (metric ``E``) of each listed pair segment, and its tau."""
    if i.size == 0:
        return np.zeros(0), np.zeros(0)
    d0 = p[i, k] - p[j, k]
    dv = v[i, k] - v[j, k]
    da = a[i, k] - a[j, k]
    return segment_min_distance(d0, dv, da, step_s, scale)


def closest_approach(p: np.ndarray, v: np.ndarray, a: np.ndarray, step_s: float, radius_m: float,
                     scale: np.ndarray, search_radius_m: float | None = None):
    """Continuous-time closest approach over the whole fleet.

    Returns ``(distance_m, i, j, t_s, violations)`` where ``violations`` lists every pair segment
    closer than ``radius_m`` as arrays ``(i, j, k, distance_m, tau_s)``. Pairs farther apart than
    ``search_radius_m`` (default: no limit beyond what the KD-tree search needs) are not
    examined for the minimum; with two or fewer vehicles or none near, distance is ``inf``.
    """
    r = search_radius_m if search_radius_m is not None else radius_m
    i, j, k = candidate_pair_segments(p, v, step_s, r, scale)
    if i.size == 0:
        empty = np.zeros(0, dtype=int)
        return np.inf, -1, -1, 0.0, (empty, empty, empty, np.zeros(0), np.zeros(0))
    dist, tau = pair_segment_distances(p, v, a, step_s, i, j, k, scale)
    best = int(np.argmin(dist))
    bad = dist < radius_m
    return (float(dist[best]), int(i[best]), int(j[best]), float(k[best] * step_s + tau[best]),
            (i[bad], j[bad], k[bad], dist[bad], tau[bad]))


def closest_approach_per_vehicle(p: np.ndarray, v: np.ndarray, a: np.ndarray, step_s: float,
                                 scale: np.ndarray, search_radius_m: float):
    """For each vehicle, the closest approach to any other (distance, other index, time).

    Only pairs within ``search_radius_m`` are examined; vehicles with no neighbour that close
    get ``inf`` and index -1.
    """
    N = p.shape[0]
    best_d = np.full(N, np.inf)
    best_j = np.full(N, -1)
    best_t = np.zeros(N)
    i, j, k = candidate_pair_segments(p, v, step_s, search_radius_m, scale)
    if i.size:
        dist, tau = pair_segment_distances(p, v, a, step_s, i, j, k, scale)
        t = k * step_s + tau
        order = np.argsort(-dist)  # ascending assignment last wins -> smallest distance kept
        for idx in order:
            for me, other in ((i[idx], j[idx]), (j[idx], i[idx])):
                if dist[idx] < best_d[me]:
                    best_d[me], best_j[me], best_t[me] = dist[idx], other, t[idx]
    return best_d, best_j, best_t


# ----------------------------------------------------------------------------------------------
# Static obstacles
# ----------------------------------------------------------------------------------------------

def sphere_segment_distance(p, v, a, step_s, center_m, radius_m):
    """Exact minimum over each segment of ``||p(t) - c|| - r`` for one sphere; (N, K) and tau."""
    N, K1, _ = p.shape
    K = K1 - 1
    d0 = (p[:, :-1] - center_m).reshape(-1, 3)
    dist, tau = segment_min_distance(d0, v[:, :-1].reshape(-1, 3), a[:, :K].reshape(-1, 3), step_s)
    return (dist - radius_m).reshape(N, K), tau.reshape(N, K)


def cylinder_segment_distance(p, v, a, step_s, center_xy_m, radius_m, z_min_m, z_max_m):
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
    zs = [z0, z0 + vz * step_s + 0.5 * az * step_s ** 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(np.abs(az) > 0, -vz / az, -1.0)
    inside = (t_star > 0) & (t_star < step_s)
    zs.append(np.where(inside, z0 + vz * t_star + 0.5 * az * t_star ** 2, z0))
    zlo = np.minimum.reduce(zs)
    zhi = np.maximum.reduce(zs)
    overlaps = (zhi >= z_min_m) & (zlo <= z_max_m)
    # Conservative: a segment that touches the height band counts with its whole horizontal
    # minimum (it never reports a violation as safe).
    clearance = np.where(overlaps, dist - radius_m, np.inf)
    return clearance.reshape(N, K), tau.reshape(N, K)
