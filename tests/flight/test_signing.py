"""MAVLink 2 signing (``--signing-key``): a signed link works both ways, and with a key unsigned
or wrongly signed telemetry is dropped (the missing heartbeats say so)."""

from __future__ import annotations

import subprocess

import pytest
from support.flying import HOST, REPO, env, free_base, gs, lanes_plan

from groundstation.errors import FlightAborted
from groundstation.mavlink.flight import FlightOptions, fly, resolve_links
from groundstation.recording import write_plan_mcap
from groundstation.sim.fleet import SimFleet

KEY = bytes(range(32))


def test_signed_link_works_both_ways(tmp_path):
    """ArduPilot streams positions only when asked: a ready dry run proves our signed requests
    were accepted, and we accepted its signed telemetry."""
    base = free_base(160, "ardupilot")
    plan = lanes_plan()
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    with SimFleet(plan.mission, autopilot="ardupilot", instance_base=base, host=HOST, signing_key=KEY, ekf_delay_s=0.2):
        write_plan_mcap(tmp_path / "plan.mcap", plan)
        r = subprocess.run(
            gs(
                "upload",
                tmp_path / "plan.mcap",
                "--autopilot-ports",
                "ardupilot",
                "--instance-base",
                base,
                "--host",
                HOST,
                "--signing-key",
                key_file,
                "--dry-run",
                "--json",
            ),
            capture_output=True,
            text=True,
            env=env(),
            cwd=REPO,
            timeout=60,
        )
    assert r.returncode == 0, r.stderr
    assert '"dry_run": true' in r.stdout and '"ok": false' not in r.stdout


@pytest.mark.parametrize("vehicle_key", [None, bytes(32 * [7])], ids=["unsigned", "wrong-key"])
def test_with_signing_unsigned_or_wrongly_signed_telemetry_is_dropped(tmp_path, vehicle_key):
    plan = lanes_plan()
    base = free_base(170 if vehicle_key is None else 175)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, signing_key=vehicle_key):
        with pytest.raises(FlightAborted) as e:
            fly(
                plan,
                resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                FlightOptions(heartbeat_timeout_s=2.0, status="off"),
                signing_key=KEY,
            )
    text = str(e.value)
    assert "no heartbeat from uav1, uav2, uav3, uav4" in text
    assert "unsigned or wrongly signed" in text
