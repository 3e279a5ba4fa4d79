"""Goal assignment (mission key ``assign_goals``): the goals permuted to the minimum sum of squared
distances, the assignment recorded in the plan and carried by its file."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np

from groundstation.mission import Mission, Vehicle, mission_to_dict
from groundstation.planning import plan_mission
from groundstation.planning.assignment import assign_goals
from groundstation.planning.verify import verify_plan


def test_assign_goals_minimises_squared_distance_and_is_recorded():
    starts = np.array([[0.0, 0, 2], [2, 0, 2], [4, 0, 2]])
    goals = np.array([[4.0, 3, 2], [0, 3, 2], [2, 3, 2]])  # listed in a crossing order
    a = assign_goals(starts, goals)
    assert a.tolist() == [1, 2, 0]  # each takes the goal straight ahead
    m = Mission(
        "swap-formation",
        6.0,
        0.5,
        tuple(Vehicle(f"u{i}", starts[i], goals[i]) for i in range(3)),
        step_s=0.2,
        assign_goals=True,
    )
    plan = plan_mission(m)
    assert plan.assignment == [1, 2, 0]
    assert verify_plan(plan).ok
    np.testing.assert_allclose(plan.trajectories[0].position_m[-1], goals[1], atol=1e-9)
    fixed = plan_mission(replace(m, assign_goals=False))
    assert plan.effort() < fixed.effort()


def test_assignment_survives_the_plan_file(tmp_path):
    import yaml

    starts = [[0.0, 0, 2], [2, 0, 2], [4, 0, 2]]
    goals = [[4.0, 3, 2], [0, 3, 2], [2, 3, 2]]
    m = Mission(
        "assigned",
        6.0,
        0.5,
        tuple(Vehicle(f"u{i}", np.array(starts[i]), np.array(goals[i])) for i in range(3)),
        step_s=0.2,
        assign_goals=True,
    )
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(mission_to_dict(m)))
    out = tmp_path / "p.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "groundstation", "plan", str(f), "-o", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["totals"]["assignment"] == [1, 2, 0]
    c = subprocess.run([sys.executable, "-m", "groundstation", "check", str(out)], capture_output=True, text=True)
    assert c.returncode == 0, c.stdout
