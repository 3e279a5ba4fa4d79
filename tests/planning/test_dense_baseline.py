"""The dense seed baseline (scripts/dense_baseline.py) plans what the seed report's method plans.

These pin the baseline the sparse planner is benchmarked against: it reaches the goals, keeps the
box limits and the sample separation, matches the closed-form minimum effort, and stops at once
when no pair conflicts.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cvxopt")

_PATH = Path(__file__).resolve().parents[2] / "scripts" / "dense_baseline.py"
_spec = importlib.util.spec_from_file_location("dense_baseline", _PATH)
db = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(db)

LIMITS = dict(
    pos_min_m=[-5.0, -5.0, 0.3], pos_max_m=[5.0, 5.0, 4.0], vel_max_mps=3.0, acc_max_mps2=5.0, jerk_max_mps3=40.0
)
LOOSE = dict(pos_min_m=-1e3, pos_max_m=1e3, vel_max_mps=1e3, acc_max_mps2=1e3, jerk_max_mps3=1e5)
TOL = 1e-6


def closed_form_effort(start_m, goal_m, duration_s, step_s) -> float:
    """Minimum ``h * sum ||a_k||^2`` rest to rest with ``a_0 = 0``, no limits (numpy KKT solve).

    Per axis the free accelerations are ``a_1..a_{K-1}``; the end conditions are
    ``v_K = h sum a_m = 0`` and ``p_K - p_0 = h^2 sum (K - m - 1/2) a_m = d``. The least-norm
    solution of ``C a = r`` is ``a = C' (C C')^{-1} r``.
    """
    K = int(round(duration_s / step_s))
    h = step_s
    m = np.arange(1, K)
    C = np.vstack([h * np.ones(K - 1), h * h * (K - m - 0.5)])
    total = 0.0
    for d in np.asarray(goal_m, float) - np.asarray(start_m, float):
        a = C.T @ np.linalg.solve(C @ C.T, np.array([0.0, d]))
        total += h * float(a @ a)
    return total


def assert_within_limits(acc, starts, step_s, limits):
    p, v = db.positions(starts, acc, step_s, return_velocities=True)
    assert np.all(p[:, 1:] >= np.asarray(limits["pos_min_m"]) - TOL)
    assert np.all(p[:, 1:] <= np.asarray(limits["pos_max_m"]) + TOL)
    assert np.all(np.abs(v) <= limits["vel_max_mps"] + TOL)
    assert np.all(np.abs(acc) <= limits["acc_max_mps2"] + TOL)
    # jerk rows (eq. 25) including the rest conditions a_0 = 0 and a_K = 0
    padded = np.concatenate([acc, np.zeros_like(acc[:, :1])], axis=1)
    assert np.all(np.abs(acc[:, 0]) <= TOL)
    assert np.all(np.abs(np.diff(padded, axis=1)) <= step_s * limits["jerk_max_mps3"] + TOL)


def test_two_vehicles_swapping_with_lateral_offset_reach_goals_within_limits_and_apart():
    starts = np.array([[-2.0, -0.1, 1.5], [2.0, 0.1, 1.5]])
    goals = np.array([[2.0, -0.1, 1.5], [-2.0, 0.1, 1.5]])
    radius, h = 0.6, 0.2
    out = db.solve_dense_seed(starts, goals, 6.0, h, radius, **LIMITS)

    assert out["converged"], out["reason"]
    acc = out["accelerations_mps2"]
    assert acc.shape == (2, 30, 3)
    p, v = db.positions(starts, acc, h, return_velocities=True)
    np.testing.assert_allclose(p[:, -1], goals, atol=1e-6)
    np.testing.assert_allclose(v[:, -1], 0.0, atol=1e-6)
    assert_within_limits(acc, starts, h, LIMITS)
    assert db.min_separation_at_samples(p) >= radius - 1e-4
    # the straight-line first iterate collides, so avoidance had to cost effort
    hist = out["objective_history"]
    assert out["iterations"] == len(hist) >= 3
    assert hist[-1] > hist[0]
    assert abs(hist[-1] - hist[-2]) < 1e-3
    assert hist[-1] == pytest.approx(db.effort(acc, h))


def test_single_vehicle_with_loose_limits_has_closed_form_minimum_effort():
    start, goal = np.array([[0.0, 0.0, 1.0]]), np.array([[3.0, -2.0, 2.5]])
    out = db.solve_dense_seed(start, goal, 4.0, 0.1, 0.5, **LOOSE)

    assert out["converged"], out["reason"]
    reference = closed_form_effort(start[0], goal[0], 4.0, 0.1)
    assert db.effort(out["accelerations_mps2"], 0.1) == pytest.approx(reference, rel=1e-2)
    p = db.positions(start, out["accelerations_mps2"], 0.1)
    np.testing.assert_allclose(p[0, -1], goal[0], atol=1e-6)


def test_parallel_lanes_that_never_meet_stop_after_two_qps_at_the_independent_optimum():
    starts = np.array([[-2.0, 0.0, 1.5], [-2.0, 2.0, 1.5], [0.0, -3.0, 1.0]])
    goals = np.array([[2.0, 0.0, 1.5], [2.0, 2.0, 2.5], [1.0, -3.0, 1.0]])
    h, T = 0.2, 5.0
    out = db.solve_dense_seed(starts, goals, T, h, 0.6, **LIMITS)

    assert out["converged"], out["reason"]
    assert out["iterations"] <= 2
    independent = [db.solve_dense_seed(s[None], g[None], T, h, 0.6, **LIMITS) for s, g in zip(starts, goals)]
    optimum = sum(r["objective_history"][-1] for r in independent)
    assert db.effort(out["accelerations_mps2"], h) == pytest.approx(optimum, rel=1e-6)
    # the limits do not bind on these short moves: that optimum is also the closed form
    assert optimum == pytest.approx(sum(closed_form_effort(s, g, T, h) for s, g in zip(starts, goals)), rel=1e-4)


def test_condensed_matrices_match_exact_integration():
    rng = np.random.default_rng(7)
    K, h = 12, 0.25
    acc = rng.normal(size=(2, K, 3))
    starts = rng.normal(size=(2, 3))
    p, v = db.positions(starts, acc, h, return_velocities=True)
    Sv, Sp = db.condensed_matrices(K, h)
    for i in range(2):
        np.testing.assert_allclose(Sv @ acc[i], v[i], atol=1e-12)
        np.testing.assert_allclose(starts[i] + Sp @ acc[i], p[i], atol=1e-12)


def test_coincident_vehicles_get_a_deterministic_fallback_normal_that_still_separates():
    K, h, radius = 4, 0.5, 0.6
    _, Sp = db.condensed_matrices(K, h)
    starts = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    prev = np.zeros((2, K + 1, 3))
    prev[0] = starts[0]
    prev[1] = starts[1]
    prev[1, 2] = prev[0, 2]  # coincide at k = 2
    G, hc, fallbacks = db.collision_rows(starts, prev, Sp, radius, vertical_scale=2.0)
    assert fallbacks == 1
    G2, hc2, _ = db.collision_rows(starts, prev, Sp, radius, vertical_scale=2.0)
    np.testing.assert_array_equal(G, G2)  # deterministic
    # the fallback row (k = 2) is u' E (p_0 - p_1) >= R with u = +x for pair 0
    x = np.zeros(2 * 3 * K)
    d = starts[0] - starts[1]
    assert G[1] @ x - hc[1] == pytest.approx(-(d[0] - radius))


def test_vertical_scale_keeps_the_ellipsoid_distance_at_samples():
    starts = np.array([[-2.0, 0.05, 1.5], [2.0, -0.05, 1.6]])
    goals = np.array([[2.0, 0.05, 1.5], [-2.0, -0.05, 1.6]])
    out = db.solve_dense_seed(starts, goals, 6.0, 0.2, 0.6, vertical_scale=2.0, **LIMITS)
    assert out["converged"], out["reason"]
    p = db.positions(starts, out["accelerations_mps2"], 0.2)
    assert db.min_separation_at_samples(p, vertical_scale=2.0) >= 0.6 - 1e-4


def test_infeasible_mission_reports_failure_instead_of_raising():
    # goals closer than R: every collision-constrained QP is infeasible at k = K
    starts = np.array([[-2.0, 0.0, 1.5], [2.0, 0.0, 1.5]])
    goals = np.array([[0.1, 0.0, 1.5], [-0.1, 0.0, 1.5]])
    out = db.solve_dense_seed(starts, goals, 4.0, 0.2, 0.6, **LIMITS)
    assert out["converged"] is False
    assert isinstance(out["reason"], str) and out["reason"]
    assert out["iterations"] == 1  # only the collision-free first QP succeeded
    assert out["accelerations_mps2"].shape == (2, 20, 3)

    # a start outside the box makes even the first QP infeasible
    out = db.solve_dense_seed(starts + [0, 0, 10.0], goals, 4.0, 0.2, 0.6, **LIMITS)
    assert out["converged"] is False and out["accelerations_mps2"] is None
    assert out["reason"].startswith("first QP")


def test_step_must_divide_duration():
    with pytest.raises(ValueError):
        db.solve_dense_seed(np.zeros((1, 3)), np.ones((1, 3)), 1.0, 0.3, 0.5, **LOOSE)
