"""Collision-aware starting trajectories for the SCP loop: roundabouts where many vehicles meet.

The SCP loop starts from each vehicle's own optimum (straight rest-to-rest moves). Where many of
those paths meet at one place and time (antipodal swaps: every line through the centre at T/2)
the first linearisations couple every pair at once: the KKT factor fills in, OSQP needs
thousands of iterations and the iterates wander (effort up 20x before it comes down). A far
better start is known for such a meeting: every vehicle veers right and the group circulates
around the meeting point, like traffic at a roundabout.

Construction, per *cluster* (vehicles connected by conflicts of the straight paths whose
closest-approach points lie within ``rho_c`` of their centroid ``c``, at least 3 vehicles):

- ``rho_c = 1.15 R / (2 sin(pi / n))``: a circle on which ``n`` vehicles fit with chords
  >= 1.15 R;
- in the horizontal plane every straight path is ``c + beta n_r + sigma(t) u`` (direction ``u``,
  right normal ``n_r = u x z``, signed offset ``beta`` of the line from ``c``, progress
  ``sigma``); the new lateral offset is ``lambda(t) = beta + s max(0, e(sigma) - max(0, s beta))``
  with ``e(sigma) = rho_c sqrt(1 - sigma^2 / sigma_1^2)`` (``sigma_1``: the nearer of start and
  goal along the track), so ``sigma^2 + lambda^2 >= rho_c^2`` where the vehicle needs it and the
  ends stay put. ``s = +1`` (centre on the left: everyone veers right) unless the lines already
  pass the centre mostly the other way (``sum beta < 0``);
- the path ``(sigma, lambda(sigma))`` is timed by its arc length like the straight path
  (``along_the_arc``): at every step the target has covered the fraction of the path that the
  straight path has of its line, so it starts and ends at rest along the path. (Timed by
  ``sigma(t)`` alone, the lateral target jumps to a finite speed at once where the ellipse's ends
  are steep; tracking that gave the bench 64-swap twice the start effort, 1,673 against 775, and
  its sweeps needed four instead of three.) When all ``sigma(t)`` profiles agree (a symmetric
  swap) the vehicles form a rotating, scaled copy of a circle of radius ``>= rho_c``: separated at
  every instant, not only at the samples;
- the fleet then tracks these desired positions in one block-diagonal QP with the exact
  dynamics and every limit (``min h sum ||a||^2 + w sum ||p - p_des||^2``), so the start is a
  trajectory the SCP's trust region can move from (it meets all limits).

The SCP loop decides: the start is used only if it violates less than the straight paths.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np
import scipy.sparse as sp

from groundstation.arrays import FloatArray
from groundstation.planning import collisions as col
from groundstation.planning.fleet_qp import FleetQP
from groundstation.planning.graphs import connected_components
from groundstation.planning.iterate import Iterate
from groundstation.planning.problem import FleetTrajectories, PlanningProblem
from groundstation.planning.qp import QPProblem, solve_qp
from groundstation.planning.rows import SegmentRows

#: Smallest cluster that gets a roundabout: isolated pairs are left to the SCP's own
#: pass-on-the-right linearisation, which handles them in one or two iterations.
MIN_CLUSTER = 3
#: Chord spacing on the roundabout, in units of R.
SPACING = 1.15
#: Weight of the position tracking term relative to the effort (per m^2 and sample).
TRACKING_WEIGHT = 50.0
#: Points on a roundabout path for its arc length (``along_the_arc``).
ARC_SAMPLES = 2001


def roundabout_targets(
    pb: PlanningProblem, p: FloatArray, v: FloatArray, a: FloatArray, min_cluster: int = MIN_CLUSTER
) -> FloatArray | None:
    """Desired positions (N, K+1, 3) with roundabouts at the meeting points of the iterate
    ``p, v, a``; None when no cluster of at least ``min_cluster`` vehicles meets."""
    N, K1, _ = p.shape
    R, h = pb.radius_m, pb.step_s
    i, j, k = col.candidate_pair_segments(p, v, h, R, pb.scale)
    if i.size == 0:
        return None
    dist, tau = col.pair_segment_distances(p, v, a, h, i, j, k, pb.scale)
    bad = dist < R
    if not np.any(bad):
        return None
    i, j, k, dist, tau = i[bad], j[bad], k[bad], dist[bad], tau[bad]
    # closest approach per pair: the segment of minimum distance
    pair = i.astype(np.int64) * N + j
    order = np.lexsort((dist, pair))
    first = np.ones(order.size, bool)
    first[1:] = pair[order][1:] != pair[order][:-1]
    sel = order[first]
    i, j, k, tau = i[sel], j[sel], k[sel], tau[sel]
    t = tau[:, None]
    pi = p[i, k] + v[i, k] * t + 0.5 * a[i, k] * t * t
    pj = p[j, k] + v[j, k] * t + 0.5 * a[j, k] * t * t
    mid = 0.5 * (pi + pj)
    labels = connected_components(N, i, j)
    target = p.copy()
    changed = False
    for lab in np.unique(labels[i]):
        members = np.nonzero(labels == lab)[0]
        n = members.size
        if n < min_cluster:
            continue
        edges = labels[i] == lab
        c = mid[edges].mean(axis=0)
        rho = SPACING * R / (2.0 * np.sin(np.pi / n))
        spread = np.linalg.norm((mid[edges] - c)[:, :2], axis=1)
        if np.median(spread) > rho:  # conflicts spread out: not one meeting point
            continue
        moves = []
        for m in members:
            d = pb.goals_m[m, :2] - pb.starts_m[m, :2]
            length = np.linalg.norm(d)
            if length < 1e-6:
                continue
            u = d / length
            nr = np.array([u[1], -u[0]])  # u x z: the right-hand side of the direction of travel
            q = p[m, :, :2] - c[:2]
            sigma = q @ u
            beta = float(np.median(q @ nr))
            sigma1 = min(abs(sigma[0]), abs(sigma[-1]))
            if sigma1 <= rho:  # starts or ends inside the roundabout: leave it to the SCP
                continue
            moves.append((m, u, nr, sigma, beta, sigma1))
        if len(moves) < min_cluster:
            continue
        total = sum(mv[4] for mv in moves)
        s = -1.0 if total < -1e-6 * R else 1.0
        for m, u, nr, sigma, beta, sigma1 in moves:
            offset = partial(lateral_offset, rho_m=rho, sigma1_m=sigma1, beta_m=beta, side=s)
            sig, lam = along_the_arc(sigma, offset)
            target[m, :, :2] = c[:2] + np.outer(sig, u) + np.outer(lam, nr)
        changed = True
    return target if changed else None


def lateral_offset(x_m: FloatArray, rho_m: float, sigma1_m: float, beta_m: float, side: float) -> FloatArray:
    """The roundabout's lateral offset at progress ``x`` along the track (module docstring):
    ``lambda = beta + s max(0, e(x) - max(0, s beta))``, ``e(x) = rho sqrt(1 - x^2 / sigma_1^2)``."""
    env = rho_m * np.sqrt(np.clip(1.0 - (x_m / sigma1_m) ** 2, 0.0, None))
    lam: FloatArray = beta_m + side * np.maximum(0.0, env - max(0.0, side * beta_m))
    return lam


def along_the_arc(
    sigma: FloatArray, offset: Callable[[FloatArray], FloatArray], samples: int = ARC_SAMPLES
) -> tuple[FloatArray, FloatArray]:
    """The roundabout path ``(x, offset(x))`` for ``x`` from ``sigma[0]`` to ``sigma[-1]``, timed
    like the straight path: at step ``k`` the target has covered the same fraction of the path's
    arc length as ``sigma_k`` of the straight track, ``S(x_k) = S_total (sigma_k - sigma_0) /
    (sigma_K - sigma_0)``. ``S`` is measured on a polyline of ``samples`` points, spaced as
    ``cos`` is (dense at the ends, where an ellipse's offset is steep), and the targets
    ``(x_k, y_k)`` are read off that polyline. They start and end at rest along the path, as the
    straight path does; ``(sigma_k, offset(sigma_k))``, the path timed by ``sigma`` alone, jumps to
    a lateral speed at once where the offset is steep (the ellipse's ends), and tracking that gave
    the 64-swaps twice the start effort (docs/performance.md, "Eighth pass")."""
    x = 0.5 * (sigma[0] + sigma[-1]) + 0.5 * (sigma[0] - sigma[-1]) * np.cos(np.linspace(0.0, np.pi, samples))
    y = offset(x)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    covered = arc[-1] * (sigma - sigma[0]) / (sigma[-1] - sigma[0])
    return np.interp(covered, arc, x), np.interp(covered, arc, y)


#: Smallest meeting that makes ``auto`` start large fleets with the roundabout: in a dense random
#: fleet three or four paths meet here and there (a 50-vehicle transition instance has such
#: clusters, and the roundabout run took 65 s where ``refine`` takes 37-50 s); a swap or a show
#: brings a large share of the fleet to one point.
CROWD = 8


def meets_in_a_crowd(pb: PlanningProblem, optima: FleetTrajectories) -> bool:
    """Whether at least ``CROWD`` of the vehicles' own optima ``optima = (p, v, a)`` (straight
    rest-to-rest moves, ``decoupled.own_trajectories``) meet at one point and time, as
    ``roundabout_targets`` finds meetings."""
    p, v, a = optima
    return roundabout_targets(pb, p, v, a, min_cluster=CROWD) is not None


def track(fq: FleetQP, target: FloatArray, solver: str = "osqp") -> FloatArray | None:
    """Accelerations (N, K, 3) of the fleet tracking ``target`` positions within every limit:
    ``min h sum ||a||^2 + w sum_k ||p_k - target_k||^2`` subject to the dynamics and bounds of
    ``fq`` (a ``fleet_qp.FleetQP``; block-diagonal over vehicles). None if the solver fails."""
    L = fq.layout
    N, K = L.num_vehicles, L.num_steps
    zero = Iterate.zeros(N, K)
    qp, _, _ = fq.build(SegmentRows.empty(), zero, np.inf, 0.0)
    w = TRACKING_WEIGHT * fq.pb.step_s
    diag = np.zeros(L.n_state)
    diag[: L.n_p] = 2.0 * w
    P = (qp.P + sp.diags(diag, format="csc")).tocsc()
    q = np.zeros(L.n_state)
    q[: L.n_p] = -2.0 * w * target.ravel()
    res = solve_qp(QPProblem(P, q, qp.A, qp.l, qp.u), solver, eps=1e-5)
    if not res.ok:
        return None
    a: FloatArray = L.unpack(res.solution)[2].copy()
    return a
