"""Dense seed baseline: the seed report's SCP formulation, implemented as written, on CVXOPT.

This module is the *speed and quality baseline* that the product's sparse planner is benchmarked
against (``scripts/bench_plan.py``). It is deliberately a faithful, unoptimised transcription of
the seed report (``seeds/000_*.txt``, sections 2-3, Algorithm 2): one optimisation variable, dense
constraint matrices built with numpy, every pair at every step, no pruning, no trust region, no
warm start, and ``cvxopt.solvers.qp`` on dense ``cvxopt.matrix`` data. Do not speed it up: the
gap between this and the product planner is what the benchmark measures.

Time convention (adapted from the seed so results compare with our planner, DESIGN.md)
-------------------------------------------------------------------------------------
Samples ``t_k = k h``, ``k = 0..K``, ``K = T / h``. Vehicle ``i`` holds acceleration ``a_i[k]``
on ``[t_k, t_k+1)`` for ``k = 0..K-1``; ``a_i[K] = 0`` (hover at the goal). The dynamics are the
seed's eqs. 1-2::

    v[k+1] = v[k] + h a[k]                    p[k+1] = p[k] + h v[k] + h^2/2 a[k]

Condensed (eqs. 5-6, at rest at ``t_0``)::

    v_i[k] = h * sum_{m<k} a_i[m]             p_i[k] = p_i[0] + h^2 * sum_{m<k} (k - m - 1/2) a_i[m]

(the seed's ``(2k-3), (2k-5), ..., 1`` times ``h^2/2`` with its 1-based index). The optimisation
variable is ``chi = [a_1[0..K-1], ..., a_N[0..K-1]]`` in R^{3NK}, index ``3 K i + 3 k + axis``.

QP of one iteration (eq. 33, cvxopt's ``min 1/2 x'Px + q'x  s.t.  Gx <= h, Ax = b``)
-------------------------------------------------------------------------------------
* Objective (eqs. 7-8): ``f = h * sum_i sum_k ||a_i[k]||^2``, i.e. ``P = 2h I``, ``q = 0``. The
  seed's ``||a + g||^2`` adds ``2 g' sum_k a_k + const``, and ``sum_k a_k = (v_K - v_0)/h = 0``
  here, so the two objectives differ by a constant and have the same minimiser.
* Equalities (eqs. 9-18), per vehicle: final position ``p_i[K] = goal_i`` (eqs. 9-10), final
  velocity ``v_i[K] = 0`` (eqs. 11-12), initial acceleration ``a_i[0] = 0`` (eqs. 15-16). The
  seed's final acceleration ``a_i[K] = 0`` (eqs. 13-14) is not a variable here (``a_K = 0`` by
  convention); it enters as the last jerk row ``|0 - a_i[K-1]| <= h jmax``.
* Box inequalities (eqs. 19-26), per vehicle and axis, as dense rows:
  position ``pmin <= p_i[k] <= pmax`` for ``k = 1..K`` (eqs. 19-20),
  velocity ``|v_i[k]| <= vmax`` for ``k = 1..K`` (eqs. 21-22),
  acceleration ``|a_i[k]| <= amax`` for ``k = 0..K-1`` (eqs. 23-24),
  jerk ``|a_i[k] - a_i[k-1]| <= h jmax`` for ``k = 1..K`` with ``a_i[K] = 0`` (eqs. 25-26).
* Collision avoidance (eqs. 27-30), every pair ``i < j`` and every step ``k = 1..K``, linearised
  around the previous iterate ``q``. With the ellipsoid metric ``||E d|| >= R``,
  ``E = diag(1, 1, 1/vertical_scale)``, eq. 28 is applied in the scaled coordinates ``E p``::

      alpha = E (p_i^q[k] - p_j^q[k])          alpha' E (p_i[k] - p_j[k]) >= R ||alpha||

  which for ``vertical_scale = 1`` is exactly eq. 28. It is the tangent half-space of the convex
  function ``||E d||``, so every point that satisfies it keeps ``||E (p_i[k] - p_j[k])|| >= R``:
  each collision-constrained iterate is separated at the samples (not necessarily between them).
  **Coincident fallback:** if the previous iterate has ``p_i^q[k] = p_j^q[k]`` (``||alpha||`` below
  1e-9 m, e.g. an exact antipodal swap whose straight lines all meet at one instant) eq. 28 has no
  direction; we then use the unit vector ``u = (cos(theta), sin(theta), 0)`` with
  ``theta = pair_index * golden_angle`` (pair_index counts pairs ``(0,1), (0,2), ..., (1,2), ...``)
  as ``alpha``, i.e. ``u' E (p_i[k] - p_j[k]) >= R``. Deterministic, and it spreads different
  pairs over different horizontal directions. The number of such rows is reported.

Algorithm 2 (no trust region): solve the QP without collision rows (eq. 31) -> ``chi^0``; then
repeatedly linearise around the last iterate, solve the QP with all rows (eq. 32), and stop when
the objective changes by less than ``eps`` (absolute) or after ``max_iterations`` such QPs.
"""

from __future__ import annotations

import math
import time

import numpy as np

#: Golden angle in radians: spreads fallback directions of different pairs around the circle.
_GOLDEN_ANGLE_RAD = math.pi * (3.0 - math.sqrt(5.0))
#: Below this scaled distance (m) two vehicles of the previous iterate count as coincident.
_COINCIDENT_M = 1e-9
#: cvxopt status "unknown" is accepted when both relative residuals are at most this.
_NEAR_OPTIMAL_RESIDUAL = 1e-6


# ----------------------------------------------------------------------------------------------
# Helpers: effort, exact integration, separation
# ----------------------------------------------------------------------------------------------


def effort(accelerations_mps2, step_s: float) -> float:
    """Objective of eqs. 7-8 in our convention: ``h * sum_i sum_k ||a_i[k]||^2``.

    ``accelerations_mps2`` is (N, K, 3) or (K, 3), one acceleration per interval.
    """
    a = np.asarray(accelerations_mps2, dtype=float)
    return float(step_s) * float(np.sum(a * a))


def positions(starts_m, accelerations_mps2, step_s: float, return_velocities: bool = False):
    """Exact integration from rest (eqs. 1-2): ``p[k+1] = p[k] + h v[k] + h^2/2 a[k]``.

    ``starts_m`` is (N, 3), ``accelerations_mps2`` (N, K, 3). Returns positions (N, K+1, 3), and
    with ``return_velocities`` also velocities (N, K+1, 3). Independent of the condensed matrices
    used by the QP, so it cross-checks them.
    """
    a = np.asarray(accelerations_mps2, dtype=float)
    if a.ndim == 2:
        a = a[None]
    h = float(step_s)
    n, k_steps, _ = a.shape
    p = np.empty((n, k_steps + 1, 3))
    v = np.empty((n, k_steps + 1, 3))
    p[:, 0] = np.asarray(starts_m, dtype=float).reshape(n, 3)
    v[:, 0] = 0.0
    for k in range(k_steps):
        p[:, k + 1] = p[:, k] + h * v[:, k] + 0.5 * h * h * a[:, k]
        v[:, k + 1] = v[:, k] + h * a[:, k]
    return (p, v) if return_velocities else p


def min_separation_at_samples(positions_m, vertical_scale: float = 1.0) -> float:
    """Smallest scaled distance ``||E (p_i[k] - p_j[k])||`` over all pairs and samples.

    ``positions_m`` is (N, K+1, 3); ``E = diag(1, 1, 1/vertical_scale)``. Returns ``inf`` for
    fewer than two vehicles. Only the samples are checked, as in the seed's eq. 27.
    """
    p = np.asarray(positions_m, dtype=float)
    if p.shape[0] < 2:
        return math.inf
    scale = np.array([1.0, 1.0, 1.0 / float(vertical_scale)])
    d = (p[:, None, :, :] - p[None, :, :, :]) * scale  # (N, N, K+1, 3)
    dist = np.linalg.norm(d, axis=-1)
    iu = np.triu_indices(p.shape[0], k=1)
    return float(dist[iu].min())


# ----------------------------------------------------------------------------------------------
# Dense matrices of the formulation
# ----------------------------------------------------------------------------------------------


def condensed_matrices(num_steps: int, step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis condensed dynamics (eqs. 5-6): ``v[k] = Sv[k] @ a``, ``p[k] = p[0] + Sp[k] @ a``.

    Both are (K+1, K) lower-triangular: ``Sv[k, m] = h`` and ``Sp[k, m] = h^2 (k - m - 1/2)`` for
    ``m < k``, zero otherwise (row 0 is all zero: the vehicle starts at rest at ``p[0]``).
    """
    K, h = int(num_steps), float(step_s)
    k = np.arange(K + 1)[:, None]
    m = np.arange(K)[None, :]
    before = m < k
    Sv = np.where(before, h, 0.0)
    Sp = np.where(before, h * h * (k - m - 0.5), 0.0)
    return Sv, Sp


def _per_axis(value, name: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def build_base_problem(
    starts_m, goals_m, num_steps, step_s, pos_min_m, pos_max_m, vel_max_mps, acc_max_mps2, jerk_max_mps3
):
    """Dense ``A, b`` (eq. 18) and ``G, h`` without collision rows (eq. 31) for all vehicles.

    Per vehicle the equality block is ``[A_fp; A_fv; A_ia]`` (eqs. 9-16, 9 rows) and the
    inequality block is ``[A_p; -A_p; A_v; -A_v; A_a; -A_a; A_j; -A_j]`` (eqs. 19-26, 24 K rows);
    the full matrices are block diagonal over vehicles (eqs. 18, 31), stored densely.
    Returns ``(A, b, G, h, Sp)`` as numpy arrays (``Sp`` from :func:`condensed_matrices`).
    """
    x0 = np.asarray(starts_m, dtype=float).reshape(-1, 3)
    xf = np.asarray(goals_m, dtype=float).reshape(-1, 3)
    N, K, dt = x0.shape[0], int(num_steps), float(step_s)
    pmin, pmax = _per_axis(pos_min_m, "pos_min_m"), _per_axis(pos_max_m, "pos_max_m")
    vmax, amax = _per_axis(vel_max_mps, "vel_max_mps"), _per_axis(acc_max_mps2, "acc_max_mps2")
    jmax = _per_axis(jerk_max_mps3, "jerk_max_mps3")
    I3 = np.eye(3)
    Sv, Sp = condensed_matrices(K, dt)

    # Per-vehicle blocks acting on chi_i = [a_i[0], ..., a_i[K-1]] (3K entries, axis fastest).
    A_fp = np.kron(Sp[K : K + 1], I3)  # p_i[K] - p_i[0]           (eqs. 9-10)
    A_fv = np.kron(Sv[K : K + 1], I3)  # v_i[K]                    (eqs. 11-12)
    A_ia = np.kron(np.eye(1, K, 0), I3)  # a_i[0]                    (eqs. 15-16)
    A_i = np.vstack([A_fp, A_fv, A_ia])  # (9, 3K)
    A_p = np.kron(Sp[1:], I3)  # p_i[k] - p_i[0], k = 1..K (eqs. 19-20)
    A_v = np.kron(Sv[1:], I3)  # v_i[k], k = 1..K          (eqs. 21-22)
    A_a = np.eye(3 * K)  # a_i[k], k = 0..K-1        (eqs. 23-24)
    D = np.eye(K, k=1)[:K] - np.eye(K)  # row k-1: a[k] - a[k-1], a[K] = 0 (eqs. 25-26)
    A_j = np.kron(D, I3)
    G_i = np.vstack([A_p, -A_p, A_v, -A_v, A_a, -A_a, A_j, -A_j])  # (24K, 3K)

    nv = 3 * K
    A = np.zeros((9 * N, nv * N))
    G = np.zeros((G_i.shape[0] * N, nv * N))
    b = np.zeros(9 * N)
    h = np.zeros(G_i.shape[0] * N)
    for i in range(N):
        A[9 * i : 9 * (i + 1), nv * i : nv * (i + 1)] = A_i
        b[9 * i : 9 * i + 3] = xf[i] - x0[i]
        rows = slice(G_i.shape[0] * i, G_i.shape[0] * (i + 1))
        G[rows, nv * i : nv * (i + 1)] = G_i
        h[rows] = np.concatenate(
            [
                np.tile(pmax - x0[i], K),
                np.tile(x0[i] - pmin, K),
                np.tile(vmax, K),
                np.tile(vmax, K),
                np.tile(amax, K),
                np.tile(amax, K),
                np.tile(dt * jmax, K),
                np.tile(dt * jmax, K),
            ]
        )
    return A, b, G, h, Sp


def collision_rows(starts_m, previous_positions_m, Sp, radius_m, vertical_scale=1.0):
    """Dense linearised collision rows (eqs. 28-30) for every pair ``i < j`` and step ``k = 1..K``.

    ``previous_positions_m`` (N, K+1, 3) is the iterate ``q`` the constraint is linearised about.
    Row ``(pair, k)``, with ``n = E alpha``::

        -n' (Sp[k] a_i - Sp[k] a_j) <= n' (p_i[0] - p_j[0]) - R ||alpha||

    with ``alpha = E (p_i^q[k] - p_j^q[k])`` (or the coincident fallback direction, see the module
    docstring). Returns ``(G_col, h_col, num_fallback_rows)``.
    """
    x0 = np.asarray(starts_m, dtype=float).reshape(-1, 3)
    pq = np.asarray(previous_positions_m, dtype=float)
    N, K = x0.shape[0], Sp.shape[1]
    E = np.array([1.0, 1.0, 1.0 / float(vertical_scale)])
    pairs = [(i, j) for i in range(N) for j in range(i + 1, N)]
    G_col = np.zeros((len(pairs) * K, 3 * K * N))
    h_col = np.zeros(len(pairs) * K)
    fallbacks = 0
    Spk = Sp[1:]  # (K, K): rows k = 1..K
    for pair_index, (i, j) in enumerate(pairs):
        alpha = E * (pq[i, 1:] - pq[j, 1:])  # (K, 3)
        norm = np.linalg.norm(alpha, axis=1)
        coincident = norm < _COINCIDENT_M
        if np.any(coincident):
            theta = pair_index * _GOLDEN_ANGLE_RAD
            alpha[coincident] = [math.cos(theta), math.sin(theta), 0.0]
            norm[coincident] = 1.0
            fallbacks += int(coincident.sum())
        normal = E * alpha  # eq. 28 in scaled coordinates
        # coefficient of a_i[m, axis] in row k: -normal[k, axis] * Sp[k, m]
        block = -(Spk[:, :, None] * normal[:, None, :]).reshape(K, 3 * K)
        rows = slice(pair_index * K, (pair_index + 1) * K)
        G_col[rows, 3 * K * i : 3 * K * (i + 1)] = block
        G_col[rows, 3 * K * j : 3 * K * (j + 1)] = -block
        h_col[rows] = normal @ (x0[i] - x0[j]) - float(radius_m) * norm
    return G_col, h_col, fallbacks


def _solve_qp(P, q, G, h, A, b):
    """One dense CVXOPT QP (eq. 33). Returns ``(x or None, note or None, seconds)``.

    ``x`` is None when cvxopt raises (rank-deficient ``A``, singular KKT system) or ends without
    an acceptable point; ``note`` then says why. Status ``"unknown"`` with both relative
    residuals <= 1e-6 is accepted (note ``"near-optimal"``).
    """
    from cvxopt import matrix, solvers

    t0 = time.perf_counter()
    try:
        sol = solvers.qp(
            matrix(P), matrix(q), matrix(G), matrix(h), matrix(A), matrix(b), options={"show_progress": False}
        )
    except (ValueError, ArithmeticError) as exc:  # rank-deficient A / singular KKT system
        return None, f"cvxopt failed: {exc}", time.perf_counter() - t0
    seconds = time.perf_counter() - t0
    pres, dres = sol["primal infeasibility"], sol["dual infeasibility"]
    if sol["status"] == "optimal":
        return np.array(sol["x"]).ravel(), None, seconds
    if (
        sol["status"] == "unknown"
        and pres is not None
        and dres is not None
        and pres <= _NEAR_OPTIMAL_RESIDUAL
        and dres <= _NEAR_OPTIMAL_RESIDUAL
    ):
        # cvxopt stalled in the last digits (typically "singular KKT matrix" near the optimum)
        # with feasible residuals: accept the iterate, as a user of the seed code would.
        return np.array(sol["x"]).ravel(), "near-optimal", seconds
    return (
        None,
        (
            f"cvxopt status {sol['status']!r} (likely infeasible): primal "
            f"infeasibility {pres}, dual infeasibility {dres}, "
            f"{sol['iterations']} iterations"
        ),
        seconds,
    )


# ----------------------------------------------------------------------------------------------
# Algorithm 2
# ----------------------------------------------------------------------------------------------


def solve_dense_seed(
    starts_m,
    goals_m,
    duration_s,
    step_s,
    radius_m,
    pos_min_m,
    pos_max_m,
    vel_max_mps,
    acc_max_mps2,
    jerk_max_mps3,
    vertical_scale=1.0,
    eps=1e-3,
    max_iterations=30,
) -> dict:
    """Plan N rest-to-rest trajectories with the seed's Algorithm 2 on dense CVXOPT QPs.

    Parameters: ``starts_m``, ``goals_m`` (N, 3) ENU metres; ``duration_s`` T and ``step_s`` h
    with ``K = T / h`` an integer; ``radius_m`` R; ``pos_min_m``/``pos_max_m`` scalar or (3,);
    ``vel_max_mps``, ``acc_max_mps2``, ``jerk_max_mps3`` symmetric per-axis limits, scalar or
    (3,); ``vertical_scale`` >= 1 (ellipsoid ``||(dx, dy, dz/s)|| >= R``); ``eps`` the absolute
    objective change that stops the loop; ``max_iterations`` the most collision-constrained QPs
    solved after the first (collision-free) one.

    Returns a dict:
      ``accelerations_mps2`` (N, K, 3), row k held on [t_k, t_k+1) -- the last successful
        iterate (``None`` if even the first QP failed);
      ``iterations`` number of QPs solved successfully, including the first collision-free one
        (a mission whose straight lines never conflict converges with 2);
      ``objective_history`` ``h * sum ||a||^2`` of each of those QPs, in order;
      ``converged`` True iff ``|f_c - f_p| < eps`` was reached (the returned plan then meets every
        constraint of the last QP, hence the separation at the samples, to solver tolerance);
      ``reason`` None, or why it stopped without converging (solver failure / iteration limit);
      ``solve_time_s`` wall time of the whole call (matrix building + QPs); ``qp_time_s`` time
        inside ``cvxopt.solvers.qp``; ``fallback_rows`` collision rows that used the coincident
        fallback direction (summed over iterations); ``near_optimal_qps`` QPs accepted with
        cvxopt status "unknown" but residuals <= 1e-6; ``num_variables``; ``num_inequalities``
        (of the last QP).
    """
    t_start = time.perf_counter()
    x0 = np.asarray(starts_m, dtype=float).reshape(-1, 3)
    xf = np.asarray(goals_m, dtype=float).reshape(-1, 3)
    if x0.shape != xf.shape:
        raise ValueError("starts_m and goals_m must both be (N, 3)")
    dt = float(step_s)
    K = int(round(float(duration_s) / dt))
    if K < 3 or abs(K * dt - float(duration_s)) > 1e-9 * max(1.0, float(duration_s)):
        raise ValueError("duration_s / step_s must be an integer K >= 3")
    if vertical_scale < 1.0:
        raise ValueError("vertical_scale must be >= 1")
    N = x0.shape[0]

    A, b, G1, h1, Sp = build_base_problem(x0, xf, K, dt, pos_min_m, pos_max_m, vel_max_mps, acc_max_mps2, jerk_max_mps3)
    n = 3 * K * N
    P = 2.0 * dt * np.eye(n)  # cvxopt minimises 1/2 x'Px + q'x, so f = h ||chi||^2 (eq. 8)
    q = np.zeros(n)

    result = {
        "accelerations_mps2": None,
        "iterations": 0,
        "objective_history": [],
        "converged": False,
        "reason": None,
        "solve_time_s": 0.0,
        "qp_time_s": 0.0,
        "fallback_rows": 0,
        "near_optimal_qps": 0,
        "num_variables": n,
        "num_inequalities": G1.shape[0],
    }

    def finish():
        result["solve_time_s"] = time.perf_counter() - t_start
        return result

    # Algorithm 2, line 1: the QP without collision rows (eq. 31).
    chi, reason, seconds = _solve_qp(P, q, G1, h1, A, b)
    result["qp_time_s"] += seconds
    result["near_optimal_qps"] += reason == "near-optimal"
    if chi is None:
        result["reason"] = "first QP (no collision rows): " + reason
        return finish()
    f_p = effort(chi, dt)
    result.update(accelerations_mps2=chi.reshape(N, K, 3), iterations=1)
    result["objective_history"].append(f_p)

    # Lines 4-12: linearise about the last iterate, solve with all rows (eq. 32), until
    # the objective stops changing.
    for _ in range(int(max_iterations)):
        p_q = positions(x0, chi.reshape(N, K, 3), dt)
        G_col, h_col, fallbacks = collision_rows(x0, p_q, Sp, radius_m, vertical_scale)
        result["fallback_rows"] += fallbacks
        G = np.vstack([G1, G_col])
        h = np.concatenate([h1, h_col])
        result["num_inequalities"] = G.shape[0]
        chi_new, reason, seconds = _solve_qp(P, q, G, h, A, b)
        result["qp_time_s"] += seconds
        result["near_optimal_qps"] += reason == "near-optimal"
        if chi_new is None:
            result["reason"] = f"QP {result['iterations'] + 1} (with collision rows): " + reason
            return finish()
        chi = chi_new
        f_c = effort(chi, dt)
        result.update(accelerations_mps2=chi.reshape(N, K, 3), iterations=result["iterations"] + 1)
        result["objective_history"].append(f_c)
        if abs(f_c - f_p) < eps:
            result["converged"] = True
            return finish()
        f_p = f_c
    result["reason"] = (
        f"objective still changing by more than eps={eps} after {max_iterations} collision-constrained QPs"
    )
    return finish()


def antipodal_circle(num_vehicles: int, circle_radius_m: float = 4.0, height_m: float = 1.5):
    """Starts on a horizontal circle and goals diametrically opposite (the benchmark mission)."""
    ang = 2.0 * math.pi * np.arange(num_vehicles) / num_vehicles
    starts = np.stack(
        [circle_radius_m * np.cos(ang), circle_radius_m * np.sin(ang), np.full(num_vehicles, height_m)], axis=1
    )
    return starts, np.stack([-starts[:, 0], -starts[:, 1], starts[:, 2]], axis=1)


if __name__ == "__main__":  # quick timing: python3 scripts/dense_baseline.py [N ...]
    import sys

    for n_vehicles in [int(a) for a in sys.argv[1:]] or [4]:
        s, g = antipodal_circle(n_vehicles)
        out = solve_dense_seed(
            s,
            g,
            duration_s=10.0,
            step_s=0.2,
            radius_m=0.6,
            pos_min_m=[-5, -5, 0.3],
            pos_max_m=[5, 5, 4],
            vel_max_mps=3.0,
            acc_max_mps2=5.0,
            jerk_max_mps3=40.0,
        )
        acc = out["accelerations_mps2"]
        sep = min_separation_at_samples(positions(s, acc, 0.2)) if acc is not None else float("nan")
        print(
            f"N={n_vehicles} K=50: {out['solve_time_s']:.2f} s (qp {out['qp_time_s']:.2f} s), "
            f"{out['iterations']} QPs, converged={out['converged']}, "
            f"effort={out['objective_history'][-1] if out['objective_history'] else None}, "
            f"min sample separation={sep:.4f} m, fallback rows={out['fallback_rows']}, "
            f"reason={out['reason']}",
            flush=True,
        )
