"""`gs show` draws a plan to a PNG a person can read; the distance panel is exact between steps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support.cli import gs
from support.plans import bang_bang, obstacle_plan

from groundstation.mission import Mission, Vehicle
from groundstation.plots import min_pairwise_distance, plot_plan
from groundstation.recording import write_plan_mcap
from groundstation.trajectory import Plan, Trajectory

REPO = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def make_plan(vehicles, steps=40, step_s=0.1, radius_m=0.6, stats=None, **mission) -> Plan:
    m = Mission("show-test", steps * step_s, radius_m, tuple(vehicles), step_s=step_s, **mission)
    return Plan(m, [bang_bang(v.id, v.start_m, v.goal_m, steps, step_s) for v in vehicles], stats or {})


def three_crossing(stats=True) -> Plan:
    vehicles = []
    for i in range(3):
        ang = 2 * np.pi * i / 3
        s = np.array([3 * np.cos(ang), 3 * np.sin(ang), 1.0 + 0.7 * i])
        vehicles.append(Vehicle(f"uav{i + 1}", s, np.array([-s[0], -s[1], s[2]])))
    its = [
        {
            "iteration": k,
            "objective": 40.0 / (k + 1) + 10,
            "max_violation_m": 0.5 * 0.3**k if k < 4 else 0.0,
            "trust_region_m": 2.0 * 0.6**k,
            "time_s": 0.03,
        }
        for k in range(6)
    ]
    return make_plan(vehicles, stats={"solver": "osqp", "iterations": its, "solve_time_s": 0.2} if stats else {})


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 20_000, f"{path} is only {len(data)} bytes: nearly empty figure?"


def test_gs_show_writes_a_png_next_to_the_plan_file(tmp_path):
    write_plan_mcap(tmp_path / "crossing.mcap", three_crossing())
    run = gs("show", str(tmp_path / "crossing.mcap"))
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == str(tmp_path / "crossing.png")
    assert_png(tmp_path / "crossing.png")


def test_gs_show_draws_obstacles_and_a_plan_without_solver_stats(tmp_path):
    plan = obstacle_plan()  # two vehicles, a sphere and two cylinders, no solver stats
    write_plan_mcap(tmp_path / "obstacles.mcap", plan)
    run = gs("show", str(tmp_path / "obstacles.mcap"), "-o", str(tmp_path / "out" / "..." / "x.png"))
    assert run.returncode == 2 and "x.png" in run.stderr and "Traceback" not in run.stderr
    run = gs("show", str(tmp_path / "obstacles.mcap"), "-o", str(tmp_path / "picture.png"))
    assert run.returncode == 0, run.stderr
    assert_png(tmp_path / "picture.png")


@pytest.mark.parametrize("content", [None, b"not an mcap file at all"])
def test_gs_show_of_a_bad_file_exits_2_naming_it(tmp_path, content):
    path = tmp_path / "plan.mcap"
    if content is not None:
        path.write_bytes(content)
    run = gs("show", str(path))
    assert run.returncode == 2
    assert str(path) in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "plan.png").exists()


def test_a_single_vehicle_plan_still_plots(tmp_path):
    plan = make_plan([Vehicle("solo", np.array([0.0, 0.0, 1.0]), np.array([2.0, 1.0, 2.0]))])
    assert_png(plot_plan(plan, tmp_path / "solo.png"))


def test_closest_distance_is_found_between_steps_in_the_mission_metric():
    # Vehicle a flies along x from -2 to 2 (h = 0.1 s, one hover step, 20 steps at +1 m/s², 20 at
    # -1 m/s²), passing x = 0.05955 at t = 2.13 s, between two steps. Vehicle b hovers there,
    # 0.5 m higher; with vertical scale 2 the mission metric counts dz / 2, so the closest
    # approach is 0.25, while sampling only at the steps would see more.
    h = 0.1
    acc = np.zeros((41, 3))
    acc[1:21, 0], acc[21:41, 0] = 1.0, -1.0
    a = Trajectory.from_accelerations("a", [-2.0, 0.0, 1.0], acc, h)
    b = Trajectory.from_accelerations("b", [0.05955, 0.0, 1.5], np.zeros((41, 3)), h)
    mission = Mission(
        "cross",
        4.1,
        0.2,
        (Vehicle("a", a.position_m[0], a.position_m[-1]), Vehicle("b", b.position_m[0], b.position_m[-1])),
        step_s=h,
        vertical_scale=2.0,
    )
    t, d, pair = min_pairwise_distance(Plan(mission, [a, b]), subsamples=10)
    k = int(np.argmin(d))
    assert t[k] == pytest.approx(2.13)
    assert d[k] == pytest.approx(0.25, abs=1e-9)
    assert pair[k].tolist() == [0, 1]
    at_steps = np.linalg.norm((a.position_m - b.position_m) * [1, 1, 0.5], axis=1).min()
    assert at_steps > d[k] + 5e-3
