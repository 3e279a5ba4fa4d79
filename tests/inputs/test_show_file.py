"""Show files (``groundstation.show.v1``): what a user gets for good and bad input, and the bad
mission input found when tried as a new user would (ids, connections, sizes).

A bad show stops with one ``MissionError`` naming the field path and the YAML line; through
``gs plan`` that is one line on stderr and exit 2, never a traceback.
"""

from __future__ import annotations

import json
import resource
from pathlib import Path

import numpy as np
import pytest
from support.cli import gs

from groundstation.errors import MissionError
from groundstation.mission import MAX_PLAN_SAMPLES, MAX_VEHICLE_STEPS, load_mission
from groundstation.show import Show, load_mission_or_show, load_show, show_from_dict, show_to_dict

REPO = Path(__file__).resolve().parents[2]
SHOWS = sorted((REPO / "missions").glob("show_*.yaml"))

# A valid show; the bad cases below each change one thing in it.
BASE = """\
name: base-show
step_s: 0.1
avoidance:
  radius_m: 0.5
limits:
  position_min_m: [-6, -6, 0.5]
  position_max_m: [6, 6, 5]
  velocity_max_mps: 3.0
  acceleration_max_mps2: 4.0
obstacles:
  - sphere: {center_m: [0, 0, 4.5], radius_m: 0.4}
origin: {lat_deg: 47.3977, lon_deg: 8.5456, alt_m: 488.0}
vehicles:
  - {id: uav1, start_m: [-1, -3, 1], connection: "udpin:127.0.0.1:14540"}
  - {id: uav2, start_m: [0, -3, 1]}
  - {id: uav3, start_m: [1, -3, 1]}
formations:
  - name: line
    transition_s: 4.0
    hold_s: 1.0
    points_m: [[-1, 0, 2], [0, 0, 2], [1, 0, 2]]
  - name: triangle
    transition_s: auto
    assign: fixed
    points_m: [[0, 1, 2], [-1, -1, 2], [1, -1, 2]]
"""


def load_text(tmp_path, text, name="show.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return load_mission_or_show(path)


def error_of(tmp_path, text) -> MissionError:
    with pytest.raises(MissionError) as e:
        load_text(tmp_path, text)
    return e.value


def test_base_show_loads_with_every_field(tmp_path):
    show = load_text(tmp_path, BASE)
    assert isinstance(show, Show)
    assert show.ids == ["uav1", "uav2", "uav3"] and show.vehicles[0].connection == "udpin:127.0.0.1:14540"
    line, triangle = show.formations
    assert (line.transition_s, line.hold_s, line.assign) == (4.0, 1.0, "free")
    assert triangle.auto and triangle.hold_s == 0.0 and triangle.assign == "fixed"
    assert np.array_equal(triangle.points_m, [[0, 1, 2], [-1, -1, 2], [1, -1, 2]])
    assert show.radius_m == 0.5 and show.origin.lat_deg == 47.3977 and len(show.obstacles) == 1


def test_show_survives_the_round_trip_plan_files_use(tmp_path):
    show = load_text(tmp_path, BASE)
    back = show_from_dict(json.loads(json.dumps(show_to_dict(show))))
    assert show_to_dict(back) == show_to_dict(show)
    assert back.formations[1].auto and np.array_equal(back.starts_m, show.starts_m)


@pytest.mark.parametrize("path", SHOWS, ids=[p.name for p in SHOWS])
def test_every_shipped_show_loads(path):
    show = load_show(path)
    assert len(show.formations) >= 3 and show.limits.has_workspace


BAD = [
    # (what changes, the replacement, field in the message, words in the message)
    (
        "point count",
        ("points_m: [[-1, 0, 2], [0, 0, 2], [1, 0, 2]]", "points_m: [[-1, 0, 2], [0, 0, 2]]"),
        "formations[0].points_m",
        "3 points, got 2",
    ),
    (
        "points closer than R",
        ("[[-1, 0, 2], [0, 0, 2], [1, 0, 2]]", "[[-1, 0, 2], [-0.7, 0, 2], [1, 0, 2]]"),
        "formations[0].points_m[1]",
        "less than avoidance.radius_m 0.5",
    ),
    (
        "point outside the box",
        ("[[-1, 0, 2], [0, 0, 2], [1, 0, 2]]", "[[-1, 0, 2], [0, 0, 2], [9, 0, 2]]"),
        "formations[0].points_m[2]",
        "outside the position box",
    ),
    (
        "point inside an obstacle",
        ("[[0, 1, 2], [-1, -1, 2]", "[[0, 0, 4.5], [-1, -1, 2]"),
        "formations[1].points_m[0]",
        "inside obstacles[0]",
    ),
    ("negative transition", ("transition_s: 4.0", "transition_s: -4.0"), "formations[0].transition_s", "> 0"),
    (
        "transition not whole steps",
        ("transition_s: 4.0", "transition_s: 4.05"),
        "formations[0].transition_s",
        "not a whole multiple of step_s",
    ),
    (
        "transition too short",
        ("transition_s: 4.0", "transition_s: 0.2"),
        "formations[0].transition_s",
        "at least 3 are needed",
    ),
    (
        "transition neither number nor auto",
        ("transition_s: auto", "transition_s: soon"),
        "formations[1].transition_s",
        "'auto'",
    ),
    ("negative hold", ("hold_s: 1.0", "hold_s: -1.0"), "formations[0].hold_s", ">= 0"),
    ("hold not whole steps", ("hold_s: 1.0", "hold_s: 1.05"), "formations[0].hold_s", "whole multiple"),
    ("bad assign", ("assign: fixed", "assign: random"), "formations[1].assign", "free or fixed"),
    (
        "duplicate formation name",
        ("name: triangle", "name: line"),
        "formations[1].name",
        "duplicate formation name 'line'",
    ),
    ("empty list", (BASE[BASE.index("  - name: line") :], "  []\n"), "formations", "at least one formation"),
    (
        "goal_m in a show",
        ("{id: uav2, start_m: [0, -3, 1]}", "{id: uav2, start_m: [0, -3, 1], goal_m: [0, 0, 2]}"),
        "vehicles[1].goal_m",
        "goal_m is a mission key",
    ),
    (
        "duration_s in a show",
        ("step_s: 0.1", "step_s: 0.1\nduration_s: 10.0"),
        "duration_s",
        "duration_s is a mission key",
    ),
    ("assign_goals in a show", ("step_s: 0.1", "step_s: 0.1\nassign_goals: true"), "assign_goals", "mission key"),
    ("unknown formation key", ("hold_s: 1.0", "hold_s: 1.0\n    hold: 2"), "formations[0].hold", "did you mean"),
    (
        "missing points",
        ("    points_m: [[0, 1, 2], [-1, -1, 2], [1, -1, 2]]\n", ""),
        "formations[1].points_m",
        "required key is missing",
    ),
    ("id with a newline", ("id: uav3", 'id: "uav\\n3"'), "vehicles[2].id", "control characters"),
    ("id with a slash", ("id: uav3", "id: uav/3"), "vehicles[2].id", "not a valid id"),
    (
        "connection not a URL",
        ('connection: "udpin:127.0.0.1:14540"', 'connection: "COM3"'),
        "vehicles[0].connection",
        "not a MAVLink URL",
    ),
    ("formation name with a tab", ("name: line", 'name: "li\\tne"'), "formations[0].name", "control characters"),
]


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_a_bad_show_names_the_field_and_line(tmp_path, case):
    _, (old, new), field, words = case
    assert old in BASE
    e = error_of(tmp_path, BASE.replace(old, new, 1))
    assert e.field == field, str(e)
    assert words in str(e), str(e)
    assert e.line is not None, str(e)


def test_a_too_large_transition_is_refused_with_its_size_and_the_limit(tmp_path):
    e = error_of(
        tmp_path, BASE.replace("transition_s: 4.0", "transition_s: 100000.0").replace("step_s: 0.1", "step_s: 0.001")
    )
    assert e.field == "formations[0].transition_s"
    assert "3 vehicle(s) x K = 100000000 steps" in str(e) and f"{MAX_VEHICLE_STEPS:,}" in str(e)


def test_a_show_too_long_to_hold_in_memory_is_refused(tmp_path):
    e = error_of(tmp_path, BASE.replace("hold_s: 1.0", "hold_s: 1.0e+6"))
    assert e.field == "formations" and "too large a show: 3 vehicle(s) x" in str(e)
    assert f"the limit is {MAX_PLAN_SAMPLES:,}" in str(e)


def _at_most_1_gb():
    resource.setrlimit(resource.RLIMIT_DATA, (1 << 30, 1 << 30))


def test_gs_plan_refuses_a_huge_mission_before_allocating_it(tmp_path):
    """The report's first bad input: duration_s 100000 at step_s 0.001 ended in numpy's
    ArrayMemoryError. Now it is one line naming the field, its size and the limit, exit 2, and the
    process never needs more than 1 GB of data (the arrays alone would be several)."""
    path = tmp_path / "huge.yaml"
    path.write_text(
        "name: huge\nduration_s: 100000\nstep_s: 0.001\navoidance: {radius_m: 0.5}\n"
        "vehicles:\n  - {id: a, start_m: [0, 0, 1], goal_m: [10, 0, 1]}\n"
    )
    r = gs("plan", path, "-o", tmp_path / "huge.mcap", preexec_fn=_at_most_1_gb)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "MemoryError" not in r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert line.startswith("error: duration_s: too large to plan: 1 vehicle(s) x K = 100000000 steps")
    assert f"the limit is {MAX_VEHICLE_STEPS:,} vehicle-steps" in line and "(line 2)" in line
    assert not (tmp_path / "huge.mcap").exists()


@pytest.mark.parametrize(
    "field,value,words",
    [
        ("id", '"uav\\n1"', "control characters"),
        ("id", '"uav\\u001b[31m1"', "control characters"),
        ("id", "uav 1", "not a valid id"),
        ("connection", '"serial0"', "not a MAVLink URL"),
        ("connection", '"udpin:127.0.0.1:99999"', "not a MAVLink URL"),
    ],
)
def test_a_mission_refuses_bad_ids_and_connections_at_load(tmp_path, field, value, words):
    vehicle = {"id": "uav1", "start_m": "[0, 0, 1]", "goal_m": "[1, 0, 1]", "connection": '"udpin:127.0.0.1:14540"'}
    vehicle[field] = value
    text = (
        "name: m\nduration_s: 4.0\navoidance: {radius_m: 0.5}\nvehicles:\n  - {"
        + ", ".join(f"{k}: {v}" for k, v in vehicle.items())
        + "}\n"
    )
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(MissionError) as e:
        load_mission(path)
    assert e.value.field == f"vehicles[0].{field}" and words in str(e.value) and e.value.line == 5
    r = gs("plan", path, "-o", tmp_path / "m.mcap")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(f"error: vehicles[0].{field}: ")
    assert "\n" not in r.stderr.strip()  # one line, whatever the id held


def test_a_show_with_a_mission_only_key_exits_2_naming_it(tmp_path):
    path = tmp_path / "show.yaml"
    path.write_text(BASE.replace("step_s: 0.1", "step_s: 0.1\nduration_s: 10.0"))
    r = gs("plan", path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == (
        "error: duration_s: duration_s is a mission key: a show's timing is each "
        "formation's transition_s and hold_s (line 3)"
    )
