"""The mission as the plan file stores it (``mission_to_dict``): read back, it is the same mission."""

from __future__ import annotations

import json
import math
from pathlib import Path

from support.missions import assert_same_mission, variant, write  # noqa: E402

from groundstation.mission import (
    load_mission,
    mission_from_dict,
    mission_to_dict,
)

REPO = Path(__file__).resolve().parents[2]
MISSIONS = sorted(p for p in (REPO / "missions").glob("*.yaml") if not p.name.startswith("show_"))


# ---------------------------------------------------------------------------------------------
# Round trip through the plan file's mission dict
# ---------------------------------------------------------------------------------------------


def test_round_trip_keeps_every_field(tmp_path):
    text = variant("assign_goals: false", "assign_goals: true")
    text = variant("  vertical_scale: 1.0", "  vertical_scale: 1.5", text)
    text = variant(
        "  - cylinder: {center_m: [3, 3], radius_m: 0.5, z_min_m: 0, z_max_m: 3}",
        "  - cylinder: {center_m: [3, 3], radius_m: 0.5, z_min_m: 0, z_max_m: 3}\n"
        "  - cylinder: {center_m: [-3, 3], radius_m: 0.4}",
        text,
    )
    m = load_mission(write(tmp_path, text))
    assert m.assign_goals and m.vertical_scale == 1.5 and m.obstacles[2].z_max_m == math.inf
    d = mission_to_dict(m)
    back = mission_from_dict(json.loads(json.dumps(d)))
    assert_same_mission(back, m)
    assert mission_to_dict(back) == d


def test_round_trip_of_an_unbounded_mission():
    m = mission_from_dict(
        {
            "name": "open",
            "duration_s": 3.0,
            "avoidance": {"radius_m": 0.5},
            "vehicles": [{"id": "a", "start_m": [0, 0, 0], "goal_m": [1, 2, 3]}],
        }
    )
    back = mission_from_dict(mission_to_dict(m))
    assert_same_mission(back, m)
    assert not back.limits.has_workspace
