"""``gs export``: the plan.v1 JSON document and its CSV, both parsing back to the same numbers."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
from support.cli import gs
from support.plans import assert_same_bits, crossing_plan, obstacle_plan

from groundstation.recording import write_plan_mcap
from groundstation.trajectory import trajectories_from_json

REPO = Path(__file__).resolve().parents[2]

# ---------------------------------------------------------------------------------------------
# gs export
# ---------------------------------------------------------------------------------------------


def test_gs_export_json_is_the_plan_v1_document_and_rebuilds_the_trajectories_exactly(tmp_path):
    plan = crossing_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    run = gs("export", str(tmp_path / "plan.mcap"), "--format", "json")
    assert run.returncode == 0, run.stderr
    doc = json.loads(run.stdout)
    assert doc == plan.to_json()
    assert list(doc) == ["format", "mission", "frame", "step_s", "duration_s", "vehicles"]
    assert doc["format"] == "groundstation.plan.v1" and doc["frame"] == "ENU"
    assert len(doc["vehicles"][0]["t_s"]) == 41 and doc["vehicles"][0]["t_s"][-1] == 4.0
    for a, b in zip(plan.trajectories, trajectories_from_json(doc)):
        assert b.vehicle_id == a.vehicle_id
        assert_same_bits(a.position_m, b.position_m)
        assert_same_bits(a.velocity_mps, b.velocity_mps)
        assert_same_bits(a.acceleration_mps2, b.acceleration_mps2)


def test_gs_export_csv_parses_back_to_the_same_numbers(tmp_path):
    plan = obstacle_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    run = gs("export", str(tmp_path / "plan.mcap"), "--format", "csv", "-o", str(tmp_path / "plan.csv"))
    assert run.returncode == 0, run.stderr
    assert run.stdout == ""
    rows = list(csv.reader(io.StringIO((tmp_path / "plan.csv").read_text())))
    assert rows[0] == [
        "vehicle_id",
        "t_s",
        "x_m",
        "y_m",
        "z_m",
        "vx_mps",
        "vy_mps",
        "vz_mps",
        "ax_mps2",
        "ay_mps2",
        "az_mps2",
    ]
    body = rows[1:]
    assert len(body) == sum(tr.num_steps + 1 for tr in plan.trajectories)
    for tr in plan.trajectories:
        mine = [r for r in body if r[0] == tr.vehicle_id]
        numbers = np.array([[float(x) for x in r[1:]] for r in mine])
        assert numbers[:, 0].tolist() == pytest.approx(tr.t_s.tolist(), abs=1e-9)
        assert_same_bits(numbers[:, 1:4], tr.position_m)
        assert_same_bits(numbers[:, 4:7], tr.velocity_mps)
        assert_same_bits(numbers[:, 7:10], tr.acceleration_mps2)


def test_gs_export_of_a_missing_file_exits_2_naming_it(tmp_path):
    missing = tmp_path / "missing.mcap"
    run = gs("export", str(missing))
    assert run.returncode == 2
    assert str(missing) in run.stderr
    assert "Traceback" not in run.stderr and run.stdout == ""


def test_gs_export_of_a_truncated_plan_file_exits_2(tmp_path):
    write_plan_mcap(tmp_path / "plan.mcap", crossing_plan())
    data = (tmp_path / "plan.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:200])
    run = gs("export", str(tmp_path / "cut.mcap"))
    assert run.returncode == 2
    assert "cut.mcap" in run.stderr and "Traceback" not in run.stderr
