"""``gs demo``: plans, flies, records and summarises, as a user would run it."""

from __future__ import annotations

import subprocess

from support.flying import HOST, env, free_base, gs

from groundstation.recording import read_flight


def test_gs_demo_plans_flies_records_and_summarises(tmp_path):
    r = subprocess.run(
        gs("demo", "-o", tmp_path / "out", "--instance-base", free_base(200, "px4", count=5), "--host", HOST),
        capture_output=True,
        text=True,
        env=env(),
        cwd=tmp_path,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "out" / "plan.mcap").stat().st_size > 0
    assert (tmp_path / "out" / "flight.mcap").stat().st_size > 0
    assert "closest approach flown" in r.stdout
    flight = read_flight(tmp_path / "out" / "flight.mcap")
    assert not flight.recovered and len(flight.plan.ids) == 5
