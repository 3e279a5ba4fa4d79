"""The missions shipped in missions/: every experiment of the seed report is there, loads, is
reachable, and the generated ones are what scripts/make_missions.py writes."""

from __future__ import annotations

import importlib
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from support.missions import assert_same_mission  # noqa: E402

from groundstation.mission import (
    load_mission,
    mission_from_dict,
    mission_to_dict,
)
from groundstation.planning.feasibility import reachability_problems

REPO = Path(__file__).resolve().parents[2]
MISSIONS = sorted(p for p in (REPO / "missions").glob("*.yaml") if not p.name.startswith("show_"))


# ---------------------------------------------------------------------------------------------
# The shipped missions
# ---------------------------------------------------------------------------------------------


def test_the_missions_folder_has_every_experiment():
    names = {p.name for p in MISSIONS}
    expected = {
        "exp1_perpendicular_3.yaml",
        "exp2_perpendicular_diagonal_4.yaml",
        "exp3_plane_crossing_4.yaml",
        "exp4_planar_crossing_4.yaml",
        "exp5_formation.yaml",
        "radius_0.5.yaml",
        "radius_1.5.yaml",
        "radius_2.5.yaml",
        "non_intersecting.yaml",
        "swap_16.yaml",
        "swap_64.yaml",
        "random_32.yaml",
        "demo.yaml",
    }
    assert expected <= names


@pytest.mark.parametrize("path", MISSIONS, ids=[p.name for p in MISSIONS])
def test_every_shipped_mission_loads_and_is_reachable(path):
    m = load_mission(path)
    assert reachability_problems(m) == []
    assert m.limits.has_workspace  # every shipped mission states its box
    round_trip = mission_from_dict(json.loads(json.dumps(mission_to_dict(m))))
    assert_same_mission(round_trip, m)


def test_demo_mission_is_as_documented():
    m = load_mission(REPO / "missions" / "demo.yaml")
    assert len(m.vehicles) == 5 and m.radius_m == 0.6 and m.duration_s == 8.0 and m.step_s == 0.1
    assert all(v.connection is None for v in m.vehicles)
    assert (m.origin.lat_deg, m.origin.lon_deg, m.origin.alt_m) == (47.3977, 8.5456, 488.0)
    margin = 0.5
    pts = np.vstack([m.starts_m, m.goals_m])
    assert np.all(pts >= m.limits.position_min_m + margin) and np.all(pts <= m.limits.position_max_m - margin)


@pytest.mark.parametrize("n,radius", [(16, 4.0), (64, 8.0)])
def test_swaps_are_exact_antipodal_circles(n, radius):
    m = load_mission(REPO / "missions" / f"swap_{n}.yaml")
    assert len(m.vehicles) == n and m.radius_m == 0.5
    np.testing.assert_array_equal(m.goals_m[:, :2], -m.starts_m[:, :2])
    np.testing.assert_allclose(np.linalg.norm(m.starts_m[:, :2], axis=1), radius, atol=1e-5)
    np.testing.assert_array_equal(m.starts_m[:, 2], 2.0)


def test_random_32_keeps_starts_and_goals_1_5_R_apart():
    m = load_mission(REPO / "missions" / "random_32.yaml")
    assert len(m.vehicles) == 32
    for pts in (m.starts_m, m.goals_m):
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(32) * 1e9
        assert d.min() >= 1.5 * m.radius_m


def test_radius_study_differs_only_in_R():
    ms = [load_mission(REPO / "missions" / f"radius_{r}.yaml") for r in ("0.5", "1.5", "2.5")]
    assert [m.radius_m for m in ms] == [0.5, 1.5, 2.5]
    for m in ms[1:]:
        np.testing.assert_array_equal(m.starts_m, ms[0].starts_m)
        np.testing.assert_array_equal(m.goals_m, ms[0].goals_m)


def test_non_intersecting_baselines_stay_R_apart():
    m = load_mission(REPO / "missions" / "non_intersecting.yaml")
    s = np.linspace(0, 1, 401)[:, None]
    lines = [v.start_m + s * (v.goal_m - v.start_m) for v in m.vehicles]
    for i in range(len(lines)):
        for j in range(i + 1, len(lines)):
            gap = np.linalg.norm(lines[i][:, None] - lines[j][None], axis=2).min()
            assert gap > m.radius_m


def test_generator_script_reproduces_the_generated_missions():
    spec = importlib.util.spec_from_file_location("make_missions", REPO / "scripts" / "make_missions.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for filename, text in module.generate().items():
        assert (REPO / "missions" / filename).read_text(encoding="utf-8") == text, filename
