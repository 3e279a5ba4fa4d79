"""``gs plan`` with several files: one plan file per input and a summary row each; an input without a
safe plan leaves the others planned (exit 3), a bad file stops the batch before any is planned
(exit 2)."""

from __future__ import annotations

import json

from support.cli import gs
from support.shows import DEMO_SHOW, REPO


def test_a_batch_writes_one_plan_per_input_and_a_summary_row_each(tmp_path):
    inputs = [DEMO_SHOW, REPO / "missions" / "demo.yaml", REPO / "missions" / "exp1_perpendicular_3.yaml"]
    r = gs("plan", *inputs, "-o", tmp_path / "out", "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)["plans"]
    assert [row["kind"] for row in rows] == ["show", "mission", "mission"] and all(row["ok"] for row in rows)
    for path, row in zip(inputs, rows):
        target = tmp_path / "out" / f"{path.stem}.mcap"
        assert row["plan_file"] == str(target) and target.stat().st_size > 0
        assert gs("check", target).returncode == 0


def test_a_batch_plans_the_others_when_one_has_no_safe_plan_and_exits_3(tmp_path):
    bad = tmp_path / "too_fast.yaml"
    bad.write_text(
        "name: too-fast\nduration_s: 1.0\navoidance: {radius_m: 0.5}\nlimits: {velocity_max_mps: 1.0}\n"
        "vehicles:\n  - {id: a, start_m: [0, 0, 1], goal_m: [10, 0, 1]}\n"
    )
    r = gs("plan", bad, REPO / "missions" / "demo.yaml", "-o", tmp_path / "out")
    assert r.returncode == 3, r.stderr
    assert "NO PLAN: vehicle a must travel 10.0 m" in r.stdout and "1 of 2 planned" in r.stdout
    assert (tmp_path / "out" / "demo.mcap").exists() and not (tmp_path / "out" / "too_fast.mcap").exists()


def test_a_batch_with_a_bad_file_exits_2_naming_it_before_planning_any(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nduration_s: 4.0\navoidance: {radius_m: 0.5}\nvehicles: []\n")
    r = gs("plan", REPO / "missions" / "demo.yaml", bad, "-o", tmp_path / "out")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == f"error: {bad}: vehicles: must list at least one vehicle (line 4)"
    assert not (tmp_path / "out").exists()
