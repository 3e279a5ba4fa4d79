"""The coarse start (planning/coarse.py): the joint SCP on a third of the steps, resampled onto the
mission's grid as the fine SCP's start. Its promises: the resampling keeps the velocities and
the limits, the plan is as safe and as cheap as the one from the own optima."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.planning import plan_mission
from groundstation.planning.coarse import MIN_COARSE_STEPS, coarse_problem, resample_accelerations
from groundstation.planning.planner import problem_from_mission
from groundstation.planning.problem import SCPSettings
from groundstation.planning.verify import verify_plan
from groundstation.scenarios import TRANSITION_RADIUS_M, transition_mission
from groundstation.trajectory import Trajectory, integrate


@pytest.mark.parametrize("num_coarse", [10, 9])  # steps of 0.6 s (on the fine grid) and 0.667 s
def test_resampling_keeps_every_sampled_velocity_and_bounds_the_drift(num_coarse):
    rng = np.random.default_rng(num_coarse)
    h, K = 0.2, 30
    h_c = K * h / num_coarse
    a_c = rng.uniform(-1.0, 1.0, (2, num_coarse, 3))
    a = resample_accelerations(a_c, h_c, K, h)
    assert a.shape == (2, K, 3)
    assert np.abs(a).max() <= np.abs(a_c).max() + 1e-12  # means of coarse values
    t = np.arange(K + 1) * h
    for n in range(2):
        p, v = integrate(np.zeros(3), np.zeros(3), a[n], h)
        # the coarse plan, exactly, at the fine samples
        p_c, v_c, _ = Trajectory.from_accelerations("coarse", np.zeros(3), a_c[n], h_c).sample(t)
        np.testing.assert_allclose(v, v_c, atol=1e-12)
        drift = np.abs(p - p_c).max(axis=0)
        jumps = np.abs(np.diff(a_c[n], axis=0)).sum(axis=0)
        assert np.all(drift <= jumps * h * h / 8.0 + 1e-12)
        if num_coarse == 10:  # coarse steps on fine boundaries: the same trajectory
            assert drift.max() < 1e-6
    # each coarse change lands on two consecutive fine changes, no larger than itself
    assert np.abs(np.diff(a, axis=1)).max() <= np.abs(np.diff(a_c, axis=1)).max() + 1e-12


def test_coarse_problem_keeps_the_duration_and_scales_the_jerk_limit():
    pb = problem_from_mission(transition_mission(20, 0))
    pb_c = coarse_problem(pb, 0.34)
    assert pb_c.num_steps == round(0.34 * pb.num_steps)
    assert pb_c.num_steps * pb_c.step_s == pytest.approx(pb.num_steps * pb.step_s)
    np.testing.assert_allclose(pb_c.jerk_max_mps3, pb.jerk_max_mps3 * pb.step_s / pb_c.step_s)
    assert coarse_problem(pb, (MIN_COARSE_STEPS - 1) / pb.num_steps) is None


def test_coarse_start_plans_as_safely_and_as_cheaply_as_the_own_optima():
    """12-vehicle transitions (the benchmark's cube): the plans from the coarse start keep R in
    continuous time and cost what the plans from the own optima cost, on average (a start may
    lead to another local optimum: at 20 vehicles from 8.6 % lower to 11.9 % higher)."""
    ratios = []
    for seed in range(1, 5):  # 13-17 conflicting pairs among the own optima: >= 1 per vehicle
        m = transition_mission(12, seed)
        plan = plan_mission(m, method="scp")
        without = plan_mission(m, method="scp", settings=SCPSettings(coarse_fraction=None))
        first = plan.stats["iterations"][0]
        assert first["start"] == "coarse" and first["coarse_steps"] == round(0.34 * m.num_steps)
        assert "start" not in without.stats["iterations"][0]
        for p in (plan, without):
            assert verify_plan(p).min_separation_m >= TRANSITION_RADIUS_M
        ratios.append(plan.effort() / without.effort())
    assert np.mean(ratios) < 1.02 and max(ratios) < 1.06


def test_coarse_start_keeps_a_jerk_limit_that_binds():
    """With a jerk limit the acceleration box does not imply (h j < 2 a_max), the coarse plan's
    scaled limit keeps the resampled start, and so the plan, within it."""
    from dataclasses import replace

    m = transition_mission(12, 2)
    m = replace(m, limits=replace(m.limits, jerk_max_mps3=np.full(3, 1.0)))  # h j = 0.2 < 2 m/s^2
    plan = plan_mission(m, method="scp")
    assert plan.stats["iterations"][0]["start"] == "coarse"
    report = verify_plan(plan)
    assert report.ok and report.min_separation_m >= TRANSITION_RADIUS_M
    a = np.stack([t.acceleration_mps2 for t in plan.trajectories])
    assert np.abs(np.diff(a, axis=1)).max() / m.step_s <= 1.0 * (1 + 1e-6)
    assert np.abs(np.diff(a, axis=1)).max() / m.step_s > 0.9 * 1.0  # it binds


def test_small_fleets_few_conflicts_and_crowds_start_from_the_own_optima():
    """Where the coarse plan costs more than it saves (``coarse.worth_a_coarse_start``): fewer than
    10 vehicles (1.3x at 8), fewer conflicting pairs than vehicles (seed 0 of the 12-vehicle
    transitions: 8), or a crowd meeting at one point (the 12-vehicle antipodal swap)."""
    from groundstation.scenarios import antipodal_swap

    for m in (transition_mission(8, 0), transition_mission(12, 0), antipodal_swap(12)):
        plan = plan_mission(m, method="scp")
        assert "start" not in plan.stats["iterations"][0], m.name
        assert verify_plan(plan).ok
