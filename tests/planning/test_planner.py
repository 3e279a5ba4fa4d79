"""The planner's promises (``plan_mission``): exact plans within every limit, safe in continuous
time, deterministic, and clear failures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.missions import limits

from groundstation.errors import InfeasibleError
from groundstation.mission import Limits, Mission, Sphere, Vehicle, load_mission
from groundstation.planning import plan_mission
from groundstation.planning.collisions import metric_scale
from groundstation.planning.verify import verify_plan
from groundstation.trajectory import Plan, Trajectory

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def mission(vehicles, duration_s=6.0, radius_m=0.5, step_s=0.2, box=5.0, **kw) -> Mission:
    lim = kw.pop("limits", limits(box))
    vs = tuple(Vehicle(f"uav{i + 1}", np.asarray(s, float), np.asarray(g, float)) for i, (s, g) in enumerate(vehicles))
    return Mission("test", duration_s, radius_m, vs, step_s=step_s, limits=lim, **kw)


def assert_plan_exact_and_within_limits(plan: Plan) -> None:
    """Every equality and box limit of the formulation, checked directly on the samples."""
    m = plan.mission
    h, K = m.step_s, m.num_steps
    lim = m.limits
    for n, tr in enumerate(plan.trajectories):
        p, v, a = tr.position_m, tr.velocity_mps, tr.acceleration_mps2
        assert p.shape == (K + 1, 3)
        np.testing.assert_allclose(p[1:], p[:-1] + h * v[:-1] + 0.5 * h * h * a[:-1], atol=1e-12, rtol=0)
        np.testing.assert_allclose(v[1:], v[:-1] + h * a[:-1], atol=1e-12, rtol=0)
        np.testing.assert_array_equal(p[0], m.vehicles[n].start_m)
        np.testing.assert_allclose(p[K], m.vehicles[n].goal_m, atol=1e-9, rtol=0)
        np.testing.assert_allclose(v[[0, K]], 0.0, atol=1e-9)
        np.testing.assert_array_equal(a[[0, K]], 0.0)
        assert np.all(np.abs(v) <= lim.velocity_max_mps * (1 + 1e-6))
        assert np.all(np.abs(a) <= lim.acceleration_max_mps2 * (1 + 1e-6))
        assert np.all(np.abs(np.diff(a, axis=0)) / h <= lim.jerk_max_mps3 * (1 + 1e-6))
        assert np.all(p >= lim.position_min_m - 1e-6) and np.all(p <= lim.position_max_m + 1e-6)


def brute_min_separation(plan: Plan, samples_per_step: int = 200) -> float:
    """Minimum pairwise distance on a fine time grid (independent of the exact root finder)."""
    t = np.linspace(0.0, plan.duration_s, plan.mission.num_steps * samples_per_step + 1)
    pts = np.stack([tr.sample(t)[0] for tr in plan.trajectories])  # (N, T, 3)
    e = metric_scale(plan.mission.vertical_scale)
    best = np.inf
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            best = min(best, float(np.linalg.norm((pts[i] - pts[j]) * e, axis=1).min()))
    return best


def test_jerk_rows_are_left_out_only_where_the_acceleration_box_implies_them():
    from groundstation.planning.dynamics import jerk_limit_can_bind

    assert not jerk_limit_can_bind(0.2, 4.0, 40.0)  # h j_max = 8 = 2 a_max: implied by the box
    assert jerk_limit_can_bind(0.2, 4.0, 39.0)
    assert jerk_limit_can_bind(0.2, np.full(3, 4.0), np.array([40.0, 40.0, 10.0]))  # any axis
    # where it binds, it is enforced: 3 m in 3 s would jump from hover to 2 m/s^2 in one step
    # (10 m/s^3) as the effort optimum; at 5 m/s^3 the plan sits on the jerk limit, not past it
    lim = limits(jerk=5.0)
    plan = plan_mission(mission([((0, 0, 1), (3, 0, 1))], duration_s=3.0, limits=lim))
    assert_plan_exact_and_within_limits(plan)
    a = plan.trajectories[0].acceleration_mps2
    assert np.abs(np.diff(a, axis=0)).max() / 0.2 > 0.95 * 5.0


def test_velocity_box_is_left_out_only_where_the_acceleration_box_implies_it():
    from groundstation.planning.dynamics import velocity_limit_can_bind

    # K = 30 steps of 0.2 s at 4 m/s^2: |v| <= 0.2 * 4 * 14 = 11.2 m/s from rest to rest
    assert not velocity_limit_can_bind(30, 0.2, 4.0, 11.3).any()
    assert list(velocity_limit_can_bind(30, 0.2, 4.0, np.array([11.3, 11.1, 1e3]))) == [False, True, False]
    # where it binds, it is enforced: 6 m in 4 s peaks at 2.25 m/s on the effort optimum
    lim = limits(velocity=2.0)
    plan = plan_mission(mission([((-3, 0, 1), (3, 0, 1))], duration_s=4.0, limits=lim))
    assert_plan_exact_and_within_limits(plan)
    assert np.abs(plan.trajectories[0].velocity_mps).max() > 0.99 * 2.0


def test_acceleration_rows_left_out_of_a_qp_come_back_when_its_solution_needs_them():
    """The QPs carry acceleration rows only where the iterate's |a| is at least half the bound
    (``SCPSettings.acceleration_working_set``). A 2 m move in 4 s needs 0.75 m/s^2 at most, but
    swapping through a 1.5 m radius needs the full 0.7 m/s^2 box: the rows the QP's solution
    exceeds are added and it is solved again, so the plan sits on the box, not past it, at the
    effort of the QPs with every row."""
    from groundstation.planning.problem import SCPSettings

    lim = limits(acceleration=0.7)
    m = mission([((-1, 0, 2), (1, 0, 2)), ((1, 0, 2), (-1, 0, 2))], duration_s=4.0, radius_m=1.5, limits=lim)
    plan = plan_mission(m, method="scp")
    every_row = plan_mission(m, method="scp", settings=SCPSettings(acceleration_working_set=None))
    assert_plan_exact_and_within_limits(plan)
    assert np.abs(np.stack([t.acceleration_mps2 for t in plan.trajectories])).max() > 0.99 * 0.7
    assert abs(plan.effort() - every_row.effort()) < 1e-4 * every_row.effort()


@pytest.mark.parametrize("seed", [1, 3])
def test_working_set_carries_fewer_pair_rows_to_the_same_optimum(seed):
    """The working set (``SCPSettings.working_set_factor``) only decides which pair-steps get
    rows in each QP; the add-back rounds supply the rest. On 12-vehicle transitions it carries
    less than half the pair rows per QP on average, the plans keep R in continuous time, and the
    effort is that of the SCP without it (within 1 %)."""
    from groundstation.planning.problem import SCPSettings
    from groundstation.scenarios import TRANSITION_RADIUS_M, transition_mission

    m = transition_mission(12, seed)
    # from the own optima (no coarse start), where the QPs are largest
    full = plan_mission(
        m, method="scp", settings=SCPSettings(working_set_factor=None, max_add_back_rounds=1, coarse_fraction=None)
    )
    ws = plan_mission(m, method="scp", settings=SCPSettings(coarse_fraction=None))
    mean_rows = lambda p: np.mean([h["rows"] for h in p.stats["iterations"][1:]])  # noqa: E731
    assert mean_rows(ws) < 0.5 * mean_rows(full)
    for p in (full, ws):
        assert verify_plan(p).min_separation_m >= TRANSITION_RADIUS_M
    assert abs(ws.effort() - full.effort()) < 0.01 * full.effort()


def test_head_on_swap_separates_deterministically_in_continuous_time():
    """Two vehicles exactly through each other: eta is undefined at the crossing point."""
    m = mission([([-3, 0, 2], [3, 0, 2]), ([3, 0, 2], [-3, 0, 2])], duration_s=6.0, radius_m=0.8)
    plan1 = plan_mission(m)
    plan2 = plan_mission(m)
    assert_plan_exact_and_within_limits(plan1)
    assert brute_min_separation(plan1) >= 0.8 - 1e-9
    np.testing.assert_array_equal(plan1.positions_m(), plan2.positions_m())


def test_straight_lines_that_never_meet_keep_each_vehicles_own_optimum():
    """The seed report's Fig. 13 failure: here the first QP already is the answer."""
    m = mission([([-3, -2, 1.5], [3, -2, 1.5]), ([-3, 2, 2.5], [3, 2, 2.5])], duration_s=6.0)
    plan = plan_mission(m)
    assert len(plan.stats["iterations"]) == 1  # only the collision-free first QP
    single = plan_mission(mission([([-3, -2, 1.5], [3, -2, 1.5])], duration_s=6.0))
    np.testing.assert_allclose(plan.trajectories[0].position_m, single.trajectories[0].position_m, atol=1e-6)
    # rest-to-rest along a straight line, no sideways motion
    assert np.abs(plan.trajectories[0].position_m[:, 1] + 2).max() < 1e-9


def test_samples_alone_are_not_enough_verifier_catches_collision_between_samples():
    """Two fast vehicles cross between two samples: every sample is >= R apart, the path is not."""
    h, K = 0.5, 4
    m = mission(
        [([-2.05, 0, 2], [2.05, 0, 2]), ([2.05, 0.0, 2], [-2.05, 0, 2])],
        duration_s=K * h,
        step_s=h,
        radius_m=0.5,
        limits=Limits(
            velocity_max_mps=np.full(3, 100.0), acceleration_max_mps2=np.full(3, 100.0), jerk_max_mps3=np.full(3, 1e4)
        ),
    )
    # samples at x = -2.05, -1.3, 0.3, 1.3, 2.05 and the mirror image: >= 0.6 m apart at every
    # sample, but the two paths cross between t = 0.5 s and t = 1.0 s
    tr1 = Trajectory(
        "uav1",
        h,
        np.array([[-2.05, 0, 2], [-1.3, 0, 2], [0.3, 0, 2], [1.3, 0, 2], [2.05, 0, 2.0]]),
        np.zeros((5, 3)),
        np.zeros((5, 3)),
    )
    tr2 = Trajectory("uav2", h, tr1.position_m * [-1, 1, 1], np.zeros((5, 3)), np.zeros((5, 3)))
    for tr in (tr1, tr2):  # make them consistent piecewise-quadratic paths through those points
        acc = np.zeros((K, 3))
        vel = np.zeros((K + 1, 3))
        for k in range(K):
            acc[k] = 2 * (tr.position_m[k + 1] - tr.position_m[k] - h * vel[k]) / h**2
            vel[k + 1] = vel[k] + h * acc[k]
        tr.velocity_mps, tr.acceleration_mps2 = vel, np.vstack([acc, np.zeros((1, 3))])
    plan = Plan(m, [tr1, tr2])
    samples = np.linalg.norm(tr1.position_m - tr2.position_m, axis=1)
    assert samples.min() >= 0.5
    report = verify_plan(plan)
    assert not report.ok
    assert any("uav1 and uav2" in v and "apart" in v for v in report.violations)
    assert report.min_separation_m < 0.5


def test_sixteen_vehicle_swap_keeps_its_radius_in_continuous_time():
    m = load_mission(MISSIONS / "swap_16.yaml")
    plan = plan_mission(m)
    assert_plan_exact_and_within_limits(plan)
    assert brute_min_separation(plan, samples_per_step=40) >= m.radius_m - 1e-9


def test_obstacle_is_avoided_in_continuous_time():
    m = mission([([-3, 0, 2], [3, 0, 2])], duration_s=6.0, obstacles=(Sphere(np.array([0.0, 0.0, 2.0]), 1.0),))
    plan = plan_mission(m)
    t = np.linspace(0, 6, 6001)
    pts = plan.trajectories[0].sample(t)[0]
    assert np.linalg.norm(pts - [0, 0, 2], axis=1).min() >= 1.0 - 1e-9
    assert verify_plan(plan).ok


def test_too_short_duration_is_diagnosed_with_vehicle_distance_and_bound(tmp_path):
    m = mission([([-4, 0, 2], [4, 0, 2])], duration_s=1.0, step_s=0.1)
    with pytest.raises(InfeasibleError) as e:
        plan_mission(m)
    msg = str(e.value)
    assert "uav1" in msg and "8.0 m" in msg


def test_no_safe_plan_names_the_pair(tmp_path):
    """Two vehicles must swap inside a corridor narrower than R: exit 3 names them."""
    lim = Limits(
        position_min_m=np.array([-4, -0.1, 1.9]),
        position_max_m=np.array([4, 0.1, 2.1]),
        velocity_max_mps=np.full(3, 4.0),
        acceleration_max_mps2=np.full(3, 4.0),
        jerk_max_mps3=np.full(3, 40.0),
    )
    m = mission([([-3, 0, 2], [3, 0, 2]), ([3, 0, 2], [-3, 0, 2])], duration_s=6.0, radius_m=0.5, limits=lim)
    with pytest.raises(InfeasibleError) as e:
        plan_mission(m, settings=None)
    msg = str(e.value)
    assert "uav1" in msg and "uav2" in msg and "t =" in msg


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(2, 6), seed=st.integers(0, 10_000))
def test_random_missions_plan_and_verify_or_fail_with_a_reason(n, seed):
    rng = np.random.default_rng(seed)
    R = 0.6

    def spaced():
        pts = []
        while len(pts) < n:
            c = rng.uniform([-3, -3, 1], [3, 3, 3])
            if all(np.linalg.norm(c - q) >= R for q in pts):
                pts.append(c)
        return pts

    m = mission(list(zip(spaced(), spaced())), duration_s=float(rng.choice([3.0, 5.0, 8.0])), radius_m=R)
    try:
        plan = plan_mission(m)
    except InfeasibleError as e:
        assert str(e)  # a reason, naming what failed
        assert ("uav" in str(e)) or ("limits" in str(e))
        return
    assert verify_plan(plan).ok
    assert_plan_exact_and_within_limits(plan)
    assert brute_min_separation(plan, samples_per_step=20) >= R - 1e-9
