"""A mission file, read and checked: every field, the defaults, and one message naming the field and
the YAML line for each bad input (exit 2 through ``gs plan``)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.missions import BASE, line_of, load_error, variant, write  # noqa: E402

from groundstation.errors import MissionError
from groundstation.mission import (
    DEFAULT_ACCELERATION_MAX_MPS2,
    DEFAULT_JERK_MAX_MPS3,
    DEFAULT_STEP_S,
    DEFAULT_VELOCITY_MAX_MPS,
    Cylinder,
    Sphere,
    load_mission,
    mission_from_dict,
    mission_to_dict,
)

REPO = Path(__file__).resolve().parents[2]
MISSIONS = sorted(p for p in (REPO / "missions").glob("*.yaml") if not p.name.startswith("show_"))


def test_base_mission_loads_with_every_field(tmp_path):
    m = load_mission(write(tmp_path, BASE))
    assert m.name == "base" and m.num_steps == 80 and m.ids == ["uav1", "uav2"]
    assert m.radius_m == 0.5 and m.vertical_scale == 1.0 and m.assign_goals is False
    np.testing.assert_array_equal(m.limits.velocity_max_mps, [3, 3, 3])
    np.testing.assert_array_equal(m.limits.acceleration_max_mps2, [5, 5, 4])
    np.testing.assert_array_equal(m.limits.position_min_m, [-5, -5, 0.3])
    assert isinstance(m.obstacles[0], Sphere) and m.obstacles[0].radius_m == 0.8
    assert isinstance(m.obstacles[1], Cylinder) and m.obstacles[1].z_max_m == 3
    np.testing.assert_array_equal(m.obstacles[1].center_m, [3, 3])
    assert m.origin.lat_deg == 47.3977 and m.origin.alt_m == 488.0
    assert m.vehicles[0].connection == "udpin:127.0.0.1:14540" and m.vehicles[1].connection is None
    np.testing.assert_array_equal(m.goals_m, [[3, 0, 1.5], [0, -2, 2.5]])


def test_omitted_optional_keys_take_documented_defaults(tmp_path):
    text = """\
name: minimal
duration_s: 2.0
avoidance: {radius_m: 0.5}
vehicles:
  - {id: a, start_m: [0, 0, 1], goal_m: [1, 0, 1]}
"""
    m = load_mission(write(tmp_path, text))
    assert m.step_s == DEFAULT_STEP_S and m.num_steps == 20
    assert m.vertical_scale == 1.0 and m.obstacles == () and m.origin is None
    assert not m.limits.has_workspace
    assert np.all(np.isinf(m.limits.position_min_m)) and np.all(m.limits.position_min_m < 0)
    assert np.all(np.isinf(m.limits.position_max_m)) and np.all(m.limits.position_max_m > 0)
    np.testing.assert_array_equal(m.limits.velocity_max_mps, [DEFAULT_VELOCITY_MAX_MPS] * 3)
    np.testing.assert_array_equal(m.limits.acceleration_max_mps2, [DEFAULT_ACCELERATION_MAX_MPS2] * 3)
    np.testing.assert_array_equal(m.limits.jerk_max_mps3, [DEFAULT_JERK_MAX_MPS3] * 3)


# (what is changed: old text -> new text, expected field path, snippet on the expected line,
#  a phrase the message must contain)
BAD_CASES = [
    # unknown keys, at every level, with a suggestion when misspelt
    ("duration_s: 8.0", "durration_s: 8.0", "durration_s", "durration_s", "did you mean 'duration_s'"),
    ("step_s: 0.1", "step_s: 0.1\ncolour: red", "colour", "colour", "allowed keys: name, duration_s"),
    (
        "  vertical_scale: 1.0",
        "  vertical_scal: 1.0",
        "avoidance.vertical_scal",
        "vertical_scal",
        "did you mean 'vertical_scale'",
    ),
    ("  jerk_max_mps3: 40.0", "  jerk_max: 40.0", "limits.jerk_max", "jerk_max", "jerk_max_mps3"),
    (
        "{center_m: [0, 3, 2], radius_m: 0.8}",
        "{centre_m: [0, 3, 2], radius_m: 0.8}",
        "obstacles[0].sphere.centre_m",
        "sphere:",
        "did you mean 'center_m'",
    ),
    ("alt_m: 488.0}", "altitude_m: 488.0}", "origin.altitude_m", "origin:", "alt_m"),
    ("    goal_m: [0, -2, 2.5]", "    gaol_m: [0, -2, 2.5]", "vehicles[1].gaol_m", "gaol_m", "did you mean 'goal_m'"),
    # missing required keys: the line is that of the enclosing mapping
    ("name: base\n", "", "name", "duration_s: 8.0", "required key is missing"),
    ("  radius_m: 0.5\n", "", "avoidance.radius_m", "avoidance:", "required key is missing"),
    ("    goal_m: [0, -2, 2.5]\n", "", "vehicles[1].goal_m", "- id: uav2", "required key is missing"),
    ("    start_m: [-3, 0, 1.5]\n", "", "vehicles[0].start_m", "- id: uav1", "required key is missing"),
    # wrong types (a boolean is not a number)
    ("duration_s: 8.0", "duration_s: true", "duration_s", "duration_s", "expected a number, got a boolean"),
    ("name: base", "name: 12", "name", "name:", "expected a string"),
    ("name: base", 'name: "  "', "name", "name:", "must not be empty"),
    ("  radius_m: 0.5", "  radius_m: big", "avoidance.radius_m", "radius_m: big", "expected a number"),
    ("  radius_m: 0.5", "  radius_m: 1e3", "avoidance.radius_m", "radius_m: 1e3", "1.0e+3"),
    ("    start_m: [-3, 0, 1.5]", "    start_m: [-3, no, 1.5]", "vehicles[0].start_m[1]", "start_m", "got a boolean"),
    ("    start_m: [-3, 0, 1.5]", "    start_m: 3", "vehicles[0].start_m", "start_m", "expected 3 numbers"),
    (
        "    goal_m: [0, -2, 2.5]",
        "    goal_m: [0, -2]",
        "vehicles[1].goal_m",
        "goal_m: [0, -2]",
        "expected 3 numbers, got 2",
    ),
    ("assign_goals: false", "assign_goals: 1", "assign_goals", "assign_goals", "expected true or false"),
    (
        "    connection: udpin:127.0.0.1:14540",
        '    connection: ""',
        "vehicles[0].connection",
        "connection",
        "must not be empty",
    ),
    (
        "    connection: udpin:127.0.0.1:14540",
        "    connection: 14540",
        "vehicles[0].connection",
        "connection",
        "expected a string",
    ),
    (
        "avoidance:\n  radius_m: 0.5\n  vertical_scale: 1.0",
        "avoidance: 0.5",
        "avoidance",
        "avoidance:",
        "expected a mapping",
    ),
    # ids
    ("  - id: uav2", "  - id: uav1", "vehicles[1].id", ("- id: uav1", 2), "vehicles[0] and vehicles[1]"),
    ("  - id: uav2", '  - id: ""', "vehicles[1].id", 'id: ""', "must not be empty"),
    ("  - id: uav2", "  - id: 2", "vehicles[1].id", "id: 2", "expected a string"),
    # NaN / inf anywhere
    ("    start_m: [-3, 0, 1.5]", "    start_m: [.nan, 0, 1.5]", "vehicles[0].start_m[0]", "start_m", "must be finite"),
    ("duration_s: 8.0", "duration_s: .inf", "duration_s", "duration_s", "must be finite"),
    (
        "  velocity_max_mps: 3.0",
        "  velocity_max_mps: .inf",
        "limits.velocity_max_mps",
        "velocity_max",
        "must be finite",
    ),
    ("alt_m: 488.0}", "alt_m: .nan}", "origin.alt_m", "origin:", "must be finite"),
    ("z_max_m: 3}", "z_max_m: -.inf}", "obstacles[1].cylinder.z_max_m", "cylinder:", "must be finite"),
    # positive durations, steps, radii; vertical scale; K
    ("duration_s: 8.0", "duration_s: 0", "duration_s", "duration_s", "must be > 0"),
    ("step_s: 0.1", "step_s: -0.1", "step_s", "step_s", "must be > 0"),
    ("  radius_m: 0.5", "  radius_m: 0.0", "avoidance.radius_m", "radius_m: 0.0", "must be > 0"),
    ("  vertical_scale: 1.0", "  vertical_scale: 0.5", "avoidance.vertical_scale", "vertical_scale", "must be >= 1"),
    ("duration_s: 8.0", "duration_s: 8.05", "duration_s", "duration_s", "would not be whole"),
    ("duration_s: 8.0", "duration_s: 0.2", "duration_s", "duration_s", "at least 3"),
    # limits
    ("  velocity_max_mps: 3.0", "  velocity_max_mps: -3.0", "limits.velocity_max_mps", "velocity_max", "must be > 0"),
    (
        "  acceleration_max_mps2: [5, 5, 4]",
        "  acceleration_max_mps2: [5, 0, 4]",
        "limits.acceleration_max_mps2[1]",
        "acceleration_max",
        "must be > 0",
    ),
    (
        "  acceleration_max_mps2: [5, 5, 4]",
        "  acceleration_max_mps2: [5, 5]",
        "limits.acceleration_max_mps2",
        "acceleration_max",
        "expected 3 numbers, got 2",
    ),
    (
        "  jerk_max_mps3: 40.0",
        "  jerk_max_mps3: fast",
        "limits.jerk_max_mps3",
        "jerk_max",
        "expected a number or [x, y, z]",
    ),
    ("  position_max_m: [5, 5, 4]", "  position_max_m: [5, 5, 0.3]", "limits.position_max_m", "position_max_m", "on z"),
    (
        "  position_min_m: [-5, -5, 0.3]",
        "  position_min_m: [-5, -5]",
        "limits.position_min_m",
        "position_min_m",
        "expected 3 numbers, got 2",
    ),
    # obstacles
    (
        "  - sphere: {center_m: [0, 3, 2], radius_m: 0.8}",
        "  - sphere: {center_m: [0, 3, 2], radius_m: 0.8}\n    cylinder: {center_m: [1, 1], radius_m: 1}",
        "obstacles[0]",
        "- sphere:",
        "exactly one of 'sphere' or 'cylinder'",
    ),
    (
        "  - sphere: {center_m: [0, 3, 2], radius_m: 0.8}",
        "  - box: {center_m: [0, 3, 2]}",
        "obstacles[0].box",
        "- box:",
        "allowed keys: sphere, cylinder",
    ),
    (
        "{center_m: [0, 3, 2], radius_m: 0.8}",
        "{center_m: [0, 3], radius_m: 0.8}",
        "obstacles[0].sphere.center_m",
        "sphere:",
        "expected 3 numbers, got 2",
    ),
    (
        "{center_m: [3, 3], radius_m: 0.5,",
        "{center_m: [3, 3, 0], radius_m: 0.5,",
        "obstacles[1].cylinder.center_m",
        "cylinder:",
        "expected 2 numbers, got 3",
    ),
    ("radius_m: 0.8}", "radius_m: -0.8}", "obstacles[0].sphere.radius_m", "sphere:", "must be > 0"),
    (
        "z_min_m: 0, z_max_m: 3}",
        "z_min_m: 3, z_max_m: 3}",
        "obstacles[1].cylinder.z_max_m",
        "cylinder:",
        "z_min_m must be < z_max_m",
    ),
    (
        "  - sphere: {center_m: [0, 3, 2], radius_m: 0.8}",
        "  - [0, 3, 2]",
        "obstacles[0]",
        "- [0, 3, 2]",
        "exactly one of",
    ),
    # origin
    ("lat_deg: 47.3977", "lat_deg: 91", "origin.lat_deg", "origin:", "[-90, 90]"),
    ("lon_deg: 8.5456", "lon_deg: -180.5", "origin.lon_deg", "origin:", "[-180, 180]"),
    # starts / goals: box and obstacles
    (
        "    start_m: [-3, 0, 1.5]",
        "    start_m: [-3, 0, 4.5]",
        "vehicles[0].start_m",
        "start_m: [-3, 0, 4.5]",
        "outside the position box: z 4.5 > limits.position_max_m 4",
    ),
    (
        "    goal_m: [3, 0, 1.5]",
        "    goal_m: [-6, 0, 1.5]",
        "vehicles[0].goal_m",
        "goal_m: [-6, 0, 1.5]",
        "x -6 < limits.position_min_m -5",
    ),
    (
        "    goal_m: [3, 0, 1.5]",
        "    goal_m: [0.2, 3, 2.3]",
        "vehicles[0].goal_m",
        "goal_m: [0.2, 3",
        "inside obstacles[0] (sphere",
    ),
    (
        "    start_m: [0, -3, 1.5]",
        "    start_m: [3.2, 3.2, 1.0]",
        "vehicles[1].start_m",
        "start_m: [3.2",
        "inside obstacles[1] (cylinder",
    ),
    # starts / goals closer than R
    (
        "    start_m: [0, -3, 1.5]",
        "    start_m: [-3, 0.3, 1.7]",
        "vehicles[1].start_m",
        "start_m: [-3, 0.3",
        "starts of uav1 (vehicles[0]) and uav2 (vehicles[1]) are 0.360555 m apart",
    ),
    (
        "    goal_m: [0, -2, 2.5]",
        "    goal_m: [3, 0.1, 1.5]",
        "vehicles[1].goal_m",
        "goal_m: [3, 0.1",
        "goals of uav1 (vehicles[0]) and uav2 (vehicles[1])",
    ),
    # vehicles list
    ("vehicles:\n  - id: uav1", "vehicles: []\nold:\n  - id: uav1", "vehicles", "vehicles: []", "at least one vehicle"),
]


@pytest.mark.parametrize("old,new,field,line_snippet,phrase", BAD_CASES, ids=[f"{c[2]}:{c[4][:24]}" for c in BAD_CASES])
def test_bad_mission_names_field_and_line(tmp_path, old, new, field, line_snippet, phrase):
    if field == "vehicles" and "at least one" in phrase:
        text = BASE[: BASE.index("vehicles:")] + "vehicles: []\n"
    else:
        text = variant(old, new)
    err = load_error(tmp_path, text)
    assert err.field == field, str(err)
    snippet, occurrence = line_snippet if isinstance(line_snippet, tuple) else (line_snippet, 1)
    assert err.line == line_of(text, snippet, occurrence), str(err)
    assert phrase in err.message, str(err)
    assert str(err) == f"{field}: {err.message} (line {err.line})"


def test_missing_vehicles_is_reported(tmp_path):
    text = BASE[: BASE.index("vehicles:")]
    err = load_error(tmp_path, text)
    assert err.field == "vehicles" and "required key is missing" in err.message
    assert err.line == line_of(text, "name: base")


def test_starts_exactly_R_apart_are_allowed(tmp_path):
    # 0.3-0.4-0.5 triangle: exactly R = 0.5 apart
    text = variant("    start_m: [0, -3, 1.5]", "    start_m: [-2.7, 0.4, 1.5]")
    m = load_mission(write(tmp_path, text))
    assert math.isclose(np.linalg.norm(m.starts_m[0] - m.starts_m[1]), 0.5)


def test_vertical_scale_shrinks_vertical_distance(tmp_path):
    # 0.8 m apart vertically: fine with s = 1, but 0.8 / 2 = 0.4 < R with s = 2
    close_above = variant("    start_m: [0, -3, 1.5]", "    start_m: [-3, 0, 2.3]")
    load_mission(write(tmp_path, close_above))
    text = variant("  vertical_scale: 1.0", "  vertical_scale: 2.0", close_above)
    err = load_error(tmp_path, text)
    assert err.field == "vehicles[1].start_m" and "0.4 m apart" in err.message
    assert "dz/2" in err.message


def test_point_on_obstacle_boundary_or_above_cylinder_is_allowed(tmp_path):
    on_sphere = variant("    goal_m: [3, 0, 1.5]", "    goal_m: [0, 3, 2.8]")  # exactly radius 0.8
    load_mission(write(tmp_path, on_sphere))
    above_cylinder = variant("    goal_m: [3, 0, 1.5]", "    goal_m: [3, 3, 3.5]")  # z_max_m is 3
    load_mission(write(tmp_path, above_cylinder))


def test_duplicate_yaml_key_is_an_error(tmp_path):
    text = variant("step_s: 0.1", "step_s: 0.1\nstep_s: 0.2")
    err = load_error(tmp_path, text)
    assert err.field == "step_s" and "duplicate key" in err.message
    assert err.line == line_of(text, "step_s: 0.2")


def test_file_not_found(tmp_path):
    with pytest.raises(MissionError) as info:
        load_mission(tmp_path / "nope.yaml")
    assert info.value.field.endswith("nope.yaml") and "not found" in info.value.message


def test_yaml_syntax_error_gives_file_and_line(tmp_path):
    text = variant("    goal_m: [3, 0, 1.5]", "    goal_m: [3, 0, 1.5")
    path = write(tmp_path, text)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert info.value.field == str(path) and "not valid YAML" in info.value.message
    assert info.value.line is not None and info.value.line >= line_of(text, "goal_m: [3, 0, 1.5")


@pytest.mark.parametrize(
    "text,phrase", [("", "empty file"), ("- a\n- b\n", "expected a mapping"), ("just words\n", "expected a mapping")]
)
def test_not_a_mission_mapping(tmp_path, text, phrase):
    path = write(tmp_path, text)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert info.value.field == str(path) and phrase in info.value.message


def test_binary_file_is_rejected(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert "not a text file" in info.value.message


def test_mission_from_dict_without_lines_reports_the_field():
    d = mission_to_dict(
        mission_from_dict(
            {
                "name": "x",
                "duration_s": 1.0,
                "avoidance": {"radius_m": 1},
                "vehicles": [{"id": "a", "start_m": [0, 0, 0], "goal_m": [1, 0, 0]}],
            }
        )
    )
    d["vehicles"][0]["goal_m"] = [1, 0]
    with pytest.raises(MissionError) as info:
        mission_from_dict(d)
    assert info.value.field == "vehicles[0].goal_m" and info.value.line is None
    assert str(info.value) == "vehicles[0].goal_m: expected 3 numbers, got 2"


@settings(max_examples=200, deadline=None)
@given(k=st.integers(3, 5000), h=st.sampled_from([0.01, 0.02, 0.05, 0.1, 0.2, 0.25, 0.3, 0.7]))
def test_any_whole_number_of_steps_is_accepted(k, h):
    """``duration_s = K * step_s`` computed in floating point (0.1 * 3 = 0.30000000000000004) is whole."""
    m = mission_from_dict(
        {
            "name": "k",
            "duration_s": k * h,
            "step_s": h,
            "avoidance": {"radius_m": 1},
            "vehicles": [{"id": "a", "start_m": [0, 0, 0], "goal_m": [0, 0, 0]}],
        }
    )
    assert m.num_steps == k


# ---------------------------------------------------------------------------------------------
# CLI: exit code 2, the field in one message, no traceback
# ---------------------------------------------------------------------------------------------


def test_gs_plan_bad_mission_exits_2_with_field_and_no_traceback(tmp_path):
    path = write(tmp_path, variant("    goal_m: [0, -2, 2.5]", "    goal_m: [0, -2]"))
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation", "plan", str(path), "-o", str(tmp_path / "out.mcap")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 2, proc.stderr
    assert "vehicles[1].goal_m" in proc.stderr and "line" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout


BAD_INPUT_CLASSES = [
    ("unknown key", ("  vertical_scale: 1.0", "  vertical_scal: 1.0"), "avoidance.vertical_scal"),
    ("duplicate id", ("  - id: uav2", "  - id: uav1"), "vehicles[1].id"),
    ("NaN", ("duration_s: 8.0", "duration_s: .nan"), "duration_s"),
    ("non-positive duration", ("duration_s: 8.0", "duration_s: -8.0"), "duration_s"),
    ("non-positive step", ("step_s: 0.1", "step_s: 0"), "step_s"),
    ("start outside the box", ("    start_m: [-3, 0, 1.5]", "    start_m: [-9, 0, 1.5]"), "vehicles[0].start_m"),
    ("goal inside an obstacle", ("    goal_m: [3, 0, 1.5]", "    goal_m: [0, 3, 2]"), "vehicles[0].goal_m"),
    ("starts closer than R", ("    start_m: [0, -3, 1.5]", "    start_m: [-3, 0.2, 1.5]"), "vehicles[1].start_m"),
]


@pytest.mark.parametrize("label,change,field", BAD_INPUT_CLASSES, ids=[c[0] for c in BAD_INPUT_CLASSES])
def test_every_bad_input_class_exits_2_naming_the_field(tmp_path, capsys, label, change, field):
    """Through the real CLI entry point (in-process): exit 2, the field path, no traceback."""
    from groundstation import cli

    path = write(tmp_path, variant(*change))
    argv = sys.argv
    sys.argv = ["gs", "plan", str(path), "-o", str(tmp_path / "out.mcap")]
    try:
        with pytest.raises(SystemExit) as e:
            cli.main()
    finally:
        sys.argv = argv
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert field in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "out.mcap").exists()
