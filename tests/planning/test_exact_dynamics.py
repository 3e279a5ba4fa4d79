"""Trajectories are the exact integrals of their accelerations (the seed report's eqs. 1-2), and
sampling them, between the samples and before and after the plan, is exact too."""

from __future__ import annotations

import numpy as np

from groundstation.trajectory import Trajectory, integrate


def test_closed_form_positions_equal_forward_simulation():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(40, 3))
    h = 0.1
    tr = Trajectory.from_accelerations("x", [1.0, -2.0, 3.0], a, h)
    # forward simulation with 1000 semi-implicit sub-steps per interval (exact for constant a)
    p, v = np.array([1.0, -2.0, 3.0]), np.zeros(3)
    dt = h / 1000
    for k in range(40):
        for _ in range(1000):
            p = p + v * dt + 0.5 * a[k] * dt * dt
            v = v + a[k] * dt
        np.testing.assert_allclose(tr.position_m[k + 1], p, atol=1e-9)
        np.testing.assert_allclose(tr.velocity_mps[k + 1], v, atol=1e-9)
    # between samples the exact quadratic
    t = 12 * h + 0.037
    pos, vel, acc = tr.sample(t)
    tau = 0.037
    np.testing.assert_allclose(pos, tr.position_m[12] + tr.velocity_mps[12] * tau + 0.5 * a[12] * tau**2)
    np.testing.assert_allclose(acc, a[12])
    p2, v2 = integrate(np.zeros(3), np.zeros(3), a, h)
    np.testing.assert_allclose(p2[-1] + [1.0, -2.0, 3.0], tr.position_m[-1])


def test_sampling_outside_the_plan_is_at_rest_at_the_start_or_the_goal():
    a = np.zeros((10, 3))
    a[0] = [1.0, -2.0, 0.5]  # a hand-built trajectory need not hover at k = 0
    a[5] = [-1.0, 2.0, -0.5]
    tr = Trajectory.from_accelerations("x", [1.0, 2.0, 3.0], a, 0.1)
    for t, end in ((-0.5, 0), (-1e-9, 0), (tr.duration_s + 2.0, -1)):
        p, v, acc = tr.sample(t)
        np.testing.assert_allclose(p, tr.position_m[end])
        np.testing.assert_allclose(v, tr.velocity_mps[end])
        assert np.all(acc == 0.0), (t, acc)
