"""``gs plan`` and ``gs check`` end to end, in a fresh interpreter: every shipped mission plans and
checks, an infeasible mission exits 3 with the reason, a tampered plan file fails the check."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.mission import load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.mark.parametrize("name", sorted(p.stem for p in MISSIONS.glob("*.yaml") if not p.name.startswith("show_")))
def test_every_shipped_mission_plans_and_checks(name, tmp_path):
    out = tmp_path / f"{name}.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "groundstation", "plan", str(MISSIONS / f"{name}.yaml"), "-o", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    c = subprocess.run(
        [sys.executable, "-m", "groundstation", "check", str(out)], capture_output=True, text=True, timeout=120
    )
    assert c.returncode == 0, c.stdout + c.stderr
    assert c.stdout.startswith("OK")
    m = load_mission(MISSIONS / f"{name}.yaml")
    import json

    totals = json.loads(r.stdout)["totals"]
    if len(m.vehicles) > 1 and totals["min_separation_m"] is not None:
        assert totals["min_separation_m"] >= m.radius_m - 1e-9


def test_gs_plan_exit_3_on_infeasible_mission(tmp_path):
    f = tmp_path / "short.yaml"
    f.write_text(
        "name: short\nduration_s: 1.0\nstep_s: 0.1\navoidance: {radius_m: 0.5}\n"
        "limits: {velocity_max_mps: 2.0, acceleration_max_mps2: 2.0}\n"
        "vehicles:\n  - {id: a, start_m: [0, 0, 1], goal_m: [10, 0, 1]}\n"
    )
    r = subprocess.run(
        [sys.executable, "-m", "groundstation", "plan", str(f), "-o", str(tmp_path / "x.mcap")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 3
    assert "vehicle a" in r.stderr and "10.0 m" in r.stderr
    assert "Traceback" not in r.stderr


def test_gs_check_finds_a_tampered_plan(tmp_path):
    from groundstation.recording import read_plan_mcap, write_plan_mcap

    src = tmp_path / "ok.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "groundstation", "plan", str(MISSIONS / "exp1_perpendicular_3.yaml"), "-o", str(src)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    plan = read_plan_mcap(src)
    # move uav2 onto uav1 for the whole flight: a collision the checker must report
    plan.trajectories[1].position_m = plan.trajectories[0].position_m.copy() + [0.1, 0, 0]
    bad = tmp_path / "bad.mcap"
    write_plan_mcap(bad, plan)
    c = subprocess.run(
        [sys.executable, "-m", "groundstation", "check", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert c.returncode == 1
    assert "FAILED" in c.stdout and "apart" in c.stdout


def test_the_summary_counts_sweeps_and_scp_iterations_apart():
    """The summary line names what the planner did: a sweep plan's passes are sweeps (its history
    has no SCP start entry), sweep-scp's are sweeps then SCP iterations (each SCP's iteration 0 is
    its start, not an iteration), and a show's legs add up."""
    from groundstation.commands import iteration_phrase

    sweeps = {"iterations": [{"iteration": k, "stage": "sweep"} for k in (1, 2, 3)]}
    assert iteration_phrase(sweeps) == "3 sweeps"
    scp = [{"iteration": k} for k in range(5)]
    assert iteration_phrase({"iterations": sweeps["iterations"][:2] + scp}) == "2 sweeps, 4 SCP iterations"
    assert iteration_phrase({"iterations": [{"iteration": 0}]}) == "0 SCP iterations"
    blocks = [{"iteration": 0, "stage": "priority"}, {"iteration": 1, "stage": "blocks"}]
    assert iteration_phrase({"iterations": blocks}) == "1 priority pass, 1 block round"
    legs = {"legs": [{"iterations": scp[:2]}, {"iterations": scp}]}
    assert iteration_phrase(legs) == "5 SCP iterations"
