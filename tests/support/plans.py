"""Plans built by hand for the recording tests (no planner): straight rest-to-rest motions with a
symmetric bang-bang acceleration profile, hovering for one step at each end."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.mission import Cylinder, Mission, Sphere, Vehicle
from groundstation.trajectory import Plan, Trajectory

REPO = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------------------------
# Test plans
# ---------------------------------------------------------------------------------------------


def bang_bang(vehicle_id: str, start, goal, steps: int, step_s: float) -> Trajectory:
    """Rest to rest along a straight line: hover one step, +a for n steps, -a for n, hover one."""
    n = (steps - 2) // 2
    a = (np.asarray(goal, float) - np.asarray(start, float)) / (n * step_s) ** 2
    acc = np.zeros((steps, 3))
    acc[1 : 1 + n] = a
    acc[1 + n : 1 + 2 * n] = -a
    return Trajectory.from_accelerations(vehicle_id, start, acc, step_s)


def crossing_plan(steps: int = 40, step_s: float = 0.1) -> Plan:
    """Three vehicles swap to antipodal points through the centre, at three heights."""
    vehicles = []
    for i in range(3):
        ang = 2 * np.pi * i / 3
        start = np.array([3 * np.cos(ang), 3 * np.sin(ang), 1.0 + 0.7 * i])
        vehicles.append(Vehicle(f"uav{i + 1}", start, np.array([-start[0], -start[1], start[2]])))
    mission = Mission("crossing-3", steps * step_s, 0.6, tuple(vehicles), step_s=step_s)
    stats = {
        "solver": "osqp",
        "solve_time_s": 0.21,
        "iterations": [
            {
                "iteration": k,
                "objective": 40.0 / (k + 1) + 10,
                "max_violation_m": 0.5 * 0.3**k,
                "trust_region_m": 2.0 * 0.6**k,
                "time_s": 0.03,
            }
            for k in range(6)
        ],
    }
    trajectories = [bang_bang(v.id, v.start_m, v.goal_m, steps, step_s) for v in vehicles]
    return Plan(mission, trajectories, stats, assignment=[0, 1, 2])


def obstacle_plan(steps: int = 30, step_s: float = 0.2) -> Plan:
    """Two vehicles passing a sphere and two cylinders (one unbounded in z); no solver stats."""
    vehicles = (
        Vehicle("a", np.array([-4.0, 0.0, 1.0]), np.array([4.0, 0.5, 1.5])),
        Vehicle("b", np.array([-4.0, 2.0, 1.0]), np.array([4.0, -2.0, 2.0])),
    )
    obstacles = (
        Sphere(np.array([0.0, 1.6, 2.6]), 0.8),
        Cylinder(np.array([1.5, -1.6]), 0.5, 0.0, 3.0),
        Cylinder(np.array([-1.5, -1.2]), 0.4),
    )
    mission = Mission(
        "obstacles", steps * step_s, 0.5, vehicles, step_s=step_s, vertical_scale=2.0, obstacles=obstacles
    )
    return Plan(mission, [bang_bang(v.id, v.start_m, v.goal_m, steps, step_s) for v in vehicles])


def assert_same_bits(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
