"""The sweeps two vehicles at a time (planning/sweeps.py): a pair's two new plans are checked
against each other and the second is re-planned where they meet, the partner is the vehicle
that stays farthest away, and the plan is the same on one core and on two."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from groundstation.planning.collisions import segment_motion_bound
from groundstation.planning.decoupled import (
    _plan_of,
    _subproblem,
    _subproblem_settings,
    cross_collisions,
    replan_vehicle,
)
from groundstation.planning.iterate import make_iterate, reintegrate
from groundstation.planning.parallel import Pair
from groundstation.planning.planner import problem_from_mission
from groundstation.planning.problem import SCPSettings
from groundstation.planning.scp import solve_scp
from groundstation.planning.sweeps import paired_sweep, solve_sweeps, sweep_partner
from groundstation.scenarios import antipodal_swap


def test_a_pair_whose_new_plans_meet_is_replanned_in_turn_and_ends_collision_free():
    """Two vehicles swapping places, started from plans that keep three times R apart: each,
    re-planned against the other's old plan, cuts its detour, so the two new plans meet (the
    Jacobi step alone would collide). The sweep re-plans the second against the first's new
    plan: collision-free in continuous time, and less effort than the start."""
    pb = problem_from_mission(antipodal_swap(2))
    wide = solve_scp(replace(pb, radius_m=3.0 * pb.radius_m))
    p, v, a = (x.copy() for x in reintegrate(pb, wide.accelerations_mps2))
    start = make_iterate(pb, p, v, a)
    settings = _subproblem_settings(SCPSettings(), 4)
    first, second = replan_vehicle(pb, 0, a, p, v, settings), replan_vehicle(pb, 1, a, p, v, settings)
    assert first is not None and second is not None
    assert cross_collisions(pb, _plan_of(first), _plan_of(second)).size == 1  # the case needs the check
    solves, kept_old = paired_sweep(pb, [0, 1], a, p, v, settings, Pair(1))
    end = make_iterate(pb, p, v, a)
    assert end.max_violation_m == 0.0
    assert kept_old == [] and solves > first.qp_solves + second.qp_solves  # the second planned twice
    assert end.effort < 0.95 * start.effort


def test_the_partner_is_the_vehicle_that_stays_farthest_away():
    pb = problem_from_mission(antipodal_swap(4))
    K = pb.num_steps
    p = np.zeros((4, K + 1, 3))
    p[1, :, 0] = 1.0  # 1 m from vehicle 0 throughout
    p[2, :, 0] = 3.0  # 3 m, but 0.5 m at one step
    p[2, K // 2, 0] = 0.5
    p[3, :, 1] = 2.0  # 2 m throughout
    assert sweep_partner(pb, p, 0, [1, 2, 3]) == 3
    assert sweep_partner(pb, p, 0, [1, 2]) == 1
    assert sweep_partner(pb, p, 0, []) is None


def test_the_sweeps_plan_the_same_on_one_core_and_on_two():
    pb = problem_from_mission(antipodal_swap(12))
    one = solve_sweeps(pb, workers=1)
    two = solve_sweeps(pb, workers=2)
    np.testing.assert_array_equal(one.accelerations_mps2, two.accelerations_mps2)
    assert make_iterate(pb, one.positions_m, one.velocities_mps, one.accelerations_mps2).max_violation_m == 0.0


def test_a_replan_against_the_sweeps_kept_motion_bounds_is_the_replan_that_computes_them():
    """The sweep keeps every vehicle's segment motion bound and updates it as plans change: a
    subproblem given those bounds carries the others' rows of them, which are the bounds it
    would compute afresh, bit for bit, and so is its re-plan."""
    pb = problem_from_mission(antipodal_swap(6))
    wide = solve_scp(replace(pb, radius_m=2.0 * pb.radius_m))
    p, v, a = (x.copy() for x in reintegrate(pb, wide.accelerations_mps2))
    settings = _subproblem_settings(SCPSettings(), 4)
    motion = segment_motion_bound(p, v, pb.step_s, pb.scale)
    others = [1, 2, 3, 4, 5]
    kept, fresh = _subproblem(pb, [0], others, a, p, v, motion), _subproblem(pb, [0], others, a, p, v)
    assert kept.others_motion is not None and fresh.others_motion is not None
    np.testing.assert_array_equal(kept.others_motion, motion[others])
    np.testing.assert_array_equal(kept.others_motion, fresh.others_motion)
    first, second = replan_vehicle(pb, 0, a, p, v, settings), replan_vehicle(pb, 0, a, p, v, settings, motion)
    assert first is not None and second is not None and first.qp_solves > 0
    np.testing.assert_array_equal(first.accelerations_mps2, second.accelerations_mps2)
