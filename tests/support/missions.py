"""Mission files in tests: a valid mission to vary one field at a time, and how to compare two."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from groundstation.errors import MissionError
from groundstation.mission import Cylinder, Limits, Mission, load_mission

# A valid mission; the bad cases below each change one thing in it.
BASE = """\
# a valid mission
name: base
duration_s: 8.0
step_s: 0.1
avoidance:
  radius_m: 0.5
  vertical_scale: 1.0
limits:
  position_min_m: [-5, -5, 0.3]
  position_max_m: [5, 5, 4]
  velocity_max_mps: 3.0
  acceleration_max_mps2: [5, 5, 4]
  jerk_max_mps3: 40.0
obstacles:
  - sphere: {center_m: [0, 3, 2], radius_m: 0.8}
  - cylinder: {center_m: [3, 3], radius_m: 0.5, z_min_m: 0, z_max_m: 3}
origin: {lat_deg: 47.3977, lon_deg: 8.5456, alt_m: 488.0}
assign_goals: false
vehicles:
  - id: uav1
    start_m: [-3, 0, 1.5]
    goal_m: [3, 0, 1.5]
    connection: udpin:127.0.0.1:14540
  - id: uav2
    start_m: [0, -3, 1.5]
    goal_m: [0, -2, 2.5]
"""


def write(tmp_path: Path, text: str, name: str = "mission.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def line_of(text: str, snippet: str, occurrence: int = 1) -> int:
    """1-based line of the ``occurrence``-th line containing ``snippet`` (computed from the text,
    independently of the loader)."""
    hits = [i + 1 for i, line in enumerate(text.splitlines()) if snippet in line]
    assert len(hits) >= occurrence, f"{snippet!r} not in the test YAML"
    return hits[occurrence - 1]


def variant(old: str, new: str, base: str = BASE) -> str:
    assert base.count(old) == 1, f"{old!r} must occur once in the base mission"
    return base.replace(old, new)


def load_error(tmp_path: Path, text: str) -> MissionError:
    with pytest.raises(MissionError) as info:
        load_mission(write(tmp_path, text))
    return info.value


def assert_same_mission(a: Mission, b: Mission) -> None:
    assert (a.name, a.duration_s, a.step_s, a.radius_m, a.vertical_scale, a.assign_goals) == (
        b.name,
        b.duration_s,
        b.step_s,
        b.radius_m,
        b.vertical_scale,
        b.assign_goals,
    )
    for f in ("position_min_m", "position_max_m", "velocity_max_mps", "acceleration_max_mps2", "jerk_max_mps3"):
        np.testing.assert_array_equal(getattr(a.limits, f), getattr(b.limits, f))
    assert a.origin == b.origin
    assert len(a.obstacles) == len(b.obstacles)
    for oa, ob in zip(a.obstacles, b.obstacles):
        assert type(oa) is type(ob) and oa.radius_m == ob.radius_m
        np.testing.assert_array_equal(oa.center_m, ob.center_m)
        if isinstance(oa, Cylinder):
            assert (oa.z_min_m, oa.z_max_m) == (ob.z_min_m, ob.z_max_m)
    assert [(v.id, v.connection) for v in a.vehicles] == [(v.id, v.connection) for v in b.vehicles]
    np.testing.assert_array_equal(a.starts_m, b.starts_m)
    np.testing.assert_array_equal(a.goals_m, b.goals_m)


def limits(box=5.0, velocity=4.0, acceleration=4.0, jerk=40.0) -> Limits:
    """The tests' limits: a box of +-``box`` m by 0-4 m, the same rate limit on every axis."""
    return Limits(
        position_min_m=np.array([-box, -box, 0.0]),
        position_max_m=np.array([box, box, 4.0]),
        velocity_max_mps=np.full(3, velocity),
        acceleration_max_mps2=np.full(3, acceleration),
        jerk_max_mps3=np.full(3, jerk),
    )
