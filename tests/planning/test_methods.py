"""Planning methods (docs/planner.md, "Methods"): each returns a verified plan or a clear failure;
the decoupled pass repairs, the blocks and the sweeps lower the effort, ``auto`` picks among them,
and the same plans come out of one process or two."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.errors import InfeasibleError
from groundstation.planning import plan_mission
from groundstation.planning.decoupled import solve_decoupled
from groundstation.planning.planner import problem_from_mission
from groundstation.planning.verify import verify_plan
from groundstation.scenarios import TRANSITION_RADIUS_M, transition_mission


def _ellipsoidal_gaps(points, scale=2.0):
    e = np.array([1.0, 1.0, 1.0 / scale])
    d = (points[:, None] - points[None, :]) * e
    dist = np.linalg.norm(d, axis=-1)
    return dist[np.triu_indices(len(points), 1)]


@pytest.mark.parametrize("n,seed", [(4, 0), (4, 1), (6, 2), (8, 3)])
def test_transition_benchmark_instances_are_valid_and_plan_verified(n, seed):
    m = transition_mission(n, seed)
    assert np.all(_ellipsoidal_gaps(m.starts_m) > TRANSITION_RADIUS_M)
    assert np.all(_ellipsoidal_gaps(m.goals_m) > TRANSITION_RADIUS_M)
    assert np.all(m.starts_m >= m.limits.position_min_m) and np.all(m.starts_m <= m.limits.position_max_m)
    assert m.vertical_scale == 2.0 and m.limits.acceleration_max_mps2[0] == 1.0
    plan = plan_mission(m)
    assert verify_plan(plan).ok


def test_transition_generator_is_deterministic():
    a, b = transition_mission(8, 7), transition_mission(8, 7)
    np.testing.assert_array_equal(a.starts_m, b.starts_m)
    np.testing.assert_array_equal(a.goals_m, b.goals_m)
    assert not np.array_equal(a.starts_m, transition_mission(8, 8).starts_m)


@pytest.mark.parametrize("method", ["scp", "hybrid", "roundabout", "split", "decoupled", "refine", "blocks", "sweep"])
def test_each_method_returns_a_verified_plan_or_a_clear_failure(method):
    m = transition_mission(6, 11)
    try:
        plan = plan_mission(m, method=method)
    except InfeasibleError as e:
        assert "cf" in str(e) and "apart" in str(e)  # names the vehicles and the distance
        return
    assert plan.stats["method"] == method
    assert verify_plan(plan).ok


def test_gs_plan_offers_exactly_the_planners_methods():
    """The cli lists the methods itself (importing the planner would load numpy and scipy for
    ``gs --help``); this keeps the two lists from drifting apart."""
    from groundstation.cli import plan
    from groundstation.planning.planner import METHODS

    option = next(p for p in plan.params if p.name == "method")
    assert tuple(option.type.choices) == METHODS


def test_decoupled_repairs_a_vehicle_boxed_in_by_higher_priorities():
    """transition_mission(8, 1): with fixed priorities one vehicle finds no way past those planned
    before it; re-planned jointly with the one it conflicts with, the fleet plans and verifies."""
    pb = problem_from_mission(transition_mission(8, 1))
    with pytest.raises(InfeasibleError, match="apart"):
        solve_decoupled(pb, max_group=1, max_restarts=0)
    stages = []
    solve_decoupled(pb, progress=stages.append)
    assert stages[-1]["repairs"] >= 1
    plan = plan_mission(transition_mission(8, 1), method="decoupled")
    assert plan.stats["method"] == "decoupled" and verify_plan(plan).ok


def test_a_vehicle_that_finds_no_way_goes_next_and_the_pass_still_ends_collision_free():
    """transition_mission(8, 1) without group repair: the boxed-in vehicle is planned next, on its
    own optimum, and the planned vehicles that optimum conflicts with after it; the pass ends
    collision-free in continuous time after that one restart."""
    from groundstation.planning.iterate import make_iterate

    pb = problem_from_mission(transition_mission(8, 1))
    stages = []
    res = solve_decoupled(pb, max_group=1, max_restarts=1, progress=stages.append)
    assert stages[-1]["restarts"] == 1 and stages[-1]["repairs"] == 0
    it = make_iterate(pb, res.positions_m, res.velocities_mps, res.accelerations_mps2)
    assert it.max_violation_m == 0.0


def test_auto_sends_a_crowd_to_the_sweeps_and_a_scattered_fleet_to_refine_or_blocks():
    """A 32-swap (every path through the centre) counts as a crowd, a 50-vehicle random transition
    at 1/m^3 (a few 3-vehicle meetings) does not; the chain follows (docs/planner.md, Methods)."""
    from groundstation.planning.decoupled import own_trajectories
    from groundstation.planning.planner import method_chain
    from groundstation.planning.problem import SCPSettings
    from groundstation.planning.warmstart import meets_in_a_crowd
    from groundstation.scenarios import antipodal_swap

    swap = problem_from_mission(antipodal_swap(32))
    scattered = problem_from_mission(transition_mission(50, 0, duration_s=20.0, density_per_m3=1.0))
    assert meets_in_a_crowd(swap, own_trajectories(swap, SCPSettings()))
    assert not meets_in_a_crowd(scattered, own_trajectories(scattered, SCPSettings()))
    assert method_chain("auto", 33, crowd=True)[:2] == ["sweep", "roundabout"]
    assert method_chain("auto", 32, crowd=True)[:2] == ["sweep-scp", "sweep"]
    assert method_chain("auto", 50, crowd=False)[0] == "refine"
    assert method_chain("auto", 100, crowd=False)[0] == "blocks"
    assert method_chain("auto", 24, crowd=True)[:2] == ["sweep-scp", "scp"]
    assert method_chain("auto", 24, crowd=False)[0] == "scp"


def test_a_small_crowd_gets_the_joint_scp_from_the_sweeps_and_a_lower_effort():
    """A 12-swap with the goals turned 0.05 rad is a crowd of at most 24: ``auto`` plans it with
    ``sweep-scp``, whose plan is collision-free in continuous time and at least 5 % below the
    joint SCP's from straight lines (10.28 against 11.63 when measured; docs/planner.md)."""
    from groundstation.scenarios import antipodal_swap

    mission = antipodal_swap(12, rotate_goals_rad=0.05)
    auto = plan_mission(mission)
    joint = plan_mission(mission, method="scp")
    assert auto.stats["method"] == "sweep-scp"
    assert verify_plan(auto).ok and verify_plan(auto).min_separation_m >= mission.radius_m
    assert auto.effort() < 0.95 * joint.effort()


def test_coupling_blocks_cut_the_weak_link_between_two_clusters():
    """Two 5-vehicle clusters, each fully coupled, joined by one close pair-step, and a vehicle
    close to no one: blocks of 5 are the two clusters; the loner is left out unless listed as
    off its optimum, and then packed as a piece of one."""
    from groundstation.planning.blocks import coupling_blocks

    a, b = range(0, 5), range(5, 10)
    pairs = [(x, y) for c in (a, b) for x in c for y in c if x < y] + [(4, 5)]
    i, j = (np.array(z) for z in zip(*pairs))
    blocks = coupling_blocks(11, i, j, block_size=5)
    assert sorted(map(list, blocks)) == [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9]]
    blocks = coupling_blocks(11, i, j, block_size=6, extra=np.array([10]))
    assert sorted(len(x) for x in blocks) == [5, 6] and 10 in np.concatenate(blocks)


def test_two_processes_give_the_plans_of_one():
    """The decoupled pass and the block refinement take their units in twos (parallel.Pair): on
    two processes (a forked worker) the plans are bit-identical to those of one process."""
    from groundstation.planning.blocks import refine_blocks
    from groundstation.planning.decoupled import own_trajectories
    from groundstation.planning.problem import SCPSettings

    pb = problem_from_mission(transition_mission(24, 1, duration_s=10.0, density_per_m3=1.0))
    optima = own_trajectories(pb, SCPSettings())
    own_effort = np.sum(optima[2] ** 2, axis=(1, 2)) * pb.step_s
    one, two = (solve_decoupled(pb, optima=optima, workers=w) for w in (1, 2))
    np.testing.assert_array_equal(one.accelerations_mps2, two.accelerations_mps2)
    assert one.qp_solves > 1  # the pass planned vehicles, it did not just keep the own optima
    one, two = (refine_blocks(pb, one, own_effort, block_size=8, max_rounds=2, workers=w) for w in (1, 2))
    np.testing.assert_array_equal(one.accelerations_mps2, two.accelerations_mps2)


def test_block_refinement_shares_the_avoidance_the_decoupled_plan_left_to_one_vehicle():
    """24 vehicles at 1/m^3 in blocks of 8: every round lowers the effort, the result verifies in
    continuous time, is at least 3 % below the decoupled plan and within 5 % of the joint SCP
    (measured: decoupled 1.462, blocks 1.388, joint 1.362)."""
    from groundstation.planning.blocks import solve_blocks
    from groundstation.trajectory import Plan, Trajectory

    m = transition_mission(24, 1, duration_s=10.0, density_per_m3=1.0)
    pb = problem_from_mission(m)
    decoupled = solve_decoupled(pb)
    stages = []
    res = solve_blocks(pb, block_size=8, progress=stages.append)
    rounds = [s["objective"] for s in stages if s.get("stage") == "blocks"]
    assert len(rounds) >= 2 and all(b <= a * (1 + 1e-9) for a, b in zip(rounds, rounds[1:]))
    assert max(s.get("blocks", 0) for s in stages) >= 3
    plan = Plan(
        m,
        [
            Trajectory.from_accelerations(v.id, v.start_m, res.accelerations_mps2[n], m.step_s)
            for n, v in enumerate(m.vehicles)
        ],
    )
    assert verify_plan(plan).ok
    effort_decoupled = float(np.sum(decoupled.accelerations_mps2**2) * m.step_s)
    assert plan.effort() < 0.97 * effort_decoupled
    assert plan.effort() < 1.05 * plan_mission(m, method="scp").effort()


def test_sweeps_plan_a_swap_safely_and_each_sweep_lowers_the_effort():
    """Gauss-Seidel from the roundabout start on a 12-vehicle antipodal swap (every straight path
    through the centre at once): safe in continuous time, effort falling sweep by sweep, and no
    worse than 10 % above the joint SCP's on the same swap."""
    from groundstation.planning.sweeps import solve_sweeps
    from groundstation.scenarios import antipodal_swap

    m = antipodal_swap(12)
    stages = []
    solve_sweeps(problem_from_mission(m), progress=stages.append)
    efforts = [s["objective"] for s in stages]
    assert len(efforts) >= 2 and all(b <= a * (1 + 1e-9) for a, b in zip(efforts, efforts[1:]))
    assert stages[-1]["max_violation_m"] == 0.0
    plan = plan_mission(m, method="sweep")
    assert plan.stats["method"] == "sweep" and verify_plan(plan).ok
    joint = plan_mission(m, method="scp")
    assert plan.effort() <= 1.10 * joint.effort()
