"""The reachability bound: a move the limits cannot make in time is named before any solving."""

from __future__ import annotations

import math
from pathlib import Path

from groundstation.mission import (
    mission_from_dict,
)
from groundstation.planning.feasibility import max_rest_to_rest_distance_m, reachability_problems

REPO = Path(__file__).resolve().parents[2]
MISSIONS = sorted(p for p in (REPO / "missions").glob("*.yaml") if not p.name.startswith("show_"))


# ---------------------------------------------------------------------------------------------
# Reachability
# ---------------------------------------------------------------------------------------------


def _one_vehicle(move_m, duration_s, step_s=0.1, vmax=3.0, amax=5.0, vid="uav2"):
    return mission_from_dict(
        {
            "name": "reach",
            "duration_s": duration_s,
            "step_s": step_s,
            "avoidance": {"radius_m": 0.5},
            "limits": {"velocity_max_mps": vmax, "acceleration_max_mps2": amax},
            "vehicles": [
                {"id": "uav1", "start_m": [0, 0, 0], "goal_m": [0, 0, 0]},
                {"id": vid, "start_m": [5, 0, 0], "goal_m": [5 + move_m[0], move_m[1], move_m[2]]},
            ],
        }
    )


def test_a_20_m_move_in_2_s_is_reported_with_vehicle_distance_and_bound():
    problems = reachability_problems(_one_vehicle((20, 0, 0), 2.0))
    # T' = 2 - 0.1 = 1.9 s > 2 vmax / amax = 1.2 s, so the bound is vmax (T' - vmax/amax) = 3.9 m
    assert problems == [
        "vehicle uav2 must travel 20.0 m along x in 2.0 s but can cover at most 3.9 m "
        "(velocity_max_mps 3.0, acceleration_max_mps2 5.0)"
    ]


def test_a_feasible_mission_has_no_reachability_problems():
    assert reachability_problems(_one_vehicle((3.8, -3.8, 3.8), 2.0)) == []


def test_reachability_reports_each_axis_and_vehicle():
    problems = reachability_problems(_one_vehicle((0, 0, 12.0), 4.1, vid="tall"))
    assert len(problems) == 1 and "vehicle tall" in problems[0] and "along z" in problems[0]


def test_triangle_profile_bound_when_vmax_is_never_reached():
    # vmax 10, amax 2, T' = 3.9 s <= 2 vmax / amax: bound amax T'^2 / 4 = 7.605 m
    assert math.isclose(max_rest_to_rest_distance_m(3.9, 10, 2), 7.605)
    assert reachability_problems(_one_vehicle((7.6, 0, 0), 4.0, vmax=10, amax=2)) == []
    problems = reachability_problems(_one_vehicle((7.7, 0, 0), 4.0, vmax=10, amax=2))
    assert len(problems) == 1 and "at most 7.605 m" in problems[0]


def test_the_first_interval_is_not_usable():
    # In T = 2 s with h = 0.5, only 1.5 s can be used: bound 3 (1.5 - 0.6) = 2.7 m, not 4.2 m.
    assert reachability_problems(_one_vehicle((2.7, 0, 0), 2.0, step_s=0.5)) == []
    assert len(reachability_problems(_one_vehicle((3.0, 0, 0), 2.0, step_s=0.5))) == 1
