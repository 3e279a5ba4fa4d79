"""Preflight: ``--dry-run`` names a vehicle not below its start, a missing vehicle is named and
``gs upload`` exits 4, and a plan that could only land one vehicle on top of another is refused
before take-off."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from support.flying import FAST, HOST, ORIGIN, RADIUS_M, REPO, env, free_base, gs, lanes_plan, rest_to_rest

from groundstation.errors import FlightAborted
from groundstation.mavlink.flight import FlightOptions, fly, resolve_links
from groundstation.mission import Mission, Vehicle
from groundstation.recording import write_plan_mcap
from groundstation.sim.fleet import SimFleet
from groundstation.trajectory import Plan


def test_dry_run_fails_when_a_vehicle_is_not_below_its_start(tmp_path):
    base = free_base(180, "px4")
    plan = lanes_plan()
    moved = Mission(
        "moved",
        plan.mission.duration_s,
        RADIUS_M,
        (Vehicle("uav1", np.array([0.0, -1.2, 1.5]), plan.mission.vehicles[0].goal_m), *plan.mission.vehicles[1:]),
        step_s=0.1,
        origin=ORIGIN,
    )
    with SimFleet(moved, autopilot="px4", instance_base=base, host=HOST):  # uav1 stands 2 m from below its start
        with pytest.raises(FlightAborted) as e:
            fly(
                plan,
                resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                FlightOptions(dry_run=True, status="off"),
            )
    assert "uav1: below start" in str(e.value)
    assert "uav2" not in str(e.value)
    failed = [c for c in e.value.report.checks if not c.ok]
    assert [(c.vehicle_id, c.name) for c in failed] == [("uav1", "below start")]


def test_missing_vehicle_is_named_and_exits_4(tmp_path):
    base = free_base(185, "px4")
    plan = lanes_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, vehicles=3):  # no uav4
        r = subprocess.run(
            gs(
                "upload",
                tmp_path / "plan.mcap",
                "--autopilot-ports",
                "px4",
                "--instance-base",
                base,
                "--host",
                HOST,
                "--heartbeat-timeout",
                2,
                "--status",
                "off",
            ),
            capture_output=True,
            text=True,
            env=env(),
            cwd=REPO,
            timeout=60,
        )
    assert r.returncode == 4
    last = r.stderr.strip().splitlines()[-1]
    assert "no heartbeat from uav4" in last and "uav1" not in last.split(":")[1]


def test_preflight_refuses_to_land_a_vehicle_on_top_of_another():
    """A plan that ends with uav2 0.8 m above uav1 cannot land in place: refused before take-off,
    naming both (with --on-finish hold the same plan passes)."""
    starts = [np.array([0.0, 0.0, 1.0]), np.array([1.5, 0.0, 1.0])]
    goals = [np.array([0.5, 0.0, 1.2]), np.array([0.5, 0.1, 2.0])]
    mission = Mission(
        "stacked",
        3.0,
        0.6,
        tuple(Vehicle(f"uav{i + 1}", s, g) for i, (s, g) in enumerate(zip(starts, goals))),
        step_s=0.1,
        origin=ORIGIN,
    )
    plan = Plan(mission, [rest_to_rest(v.id, v.start_m, v.goal_m, 3.0) for v in mission.vehicles])
    base = free_base(176, "px4", count=2)
    with SimFleet(mission, autopilot="px4", instance_base=base, host=HOST):
        links = resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST)
        with pytest.raises(FlightAborted) as e:
            fly(plan, links, FlightOptions(dry_run=True, status="off"))
        assert "land in place" in str(e.value) and "uav2 above uav1 (0.10 m)" in str(e.value)
        report = fly(plan, links, FlightOptions(dry_run=True, status="off", on_finish="hold"))
        assert all(c.ok for c in report.checks)


def test_an_unhealthy_flight_sensor_is_named_with_what_the_vehicle_said():
    """SYS_STATUS: present and enabled but not healthy -> readiness names the sensor and the
    vehicle's last warning (PX4 SIH under load: "No valid data from Baro 0"); a climb that can no
    longer come right fails at once (``climb_failure``), not after the 60 s take-off timeout."""
    from groundstation.mavlink.flight import GROUND_AFTER_TAKEOFF_S, climb_failure
    from groundstation.mavlink.preflight import readiness, unhealthy_sensors
    from groundstation.mavlink.telemetry import VehicleState
    from groundstation.wire import mavlink2 as M

    v = VehicleState(0, "uav1", 1, "udpin:127.0.0.1:14540")
    baro, gyro = M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    rc = M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    v.sys_status_seen, v.sensors_present, v.sensors_enabled = True, baro | gyro | rc, baro | gyro | rc
    v.sensors_health = gyro  # the RC receiver is unhealthy too (SITL has none): not a flight sensor
    v.last_warning = "No valid data from Baro 0"
    assert unhealthy_sensors(v) == ["barometer"]
    assert any(
        p == "barometer unhealthy (SYS_STATUS); it said 'No valid data from Baro 0'" for p in readiness(v, False)
    )
    v.sensors_enabled = gyro | rc  # a disabled sensor is not asked for
    assert unhealthy_sensors(v) == []
    v.armed, v.landed_state = True, M.MAV_LANDED_STATE_ON_GROUND
    assert climb_failure(v, accepted=100.0, now=100.0 + GROUND_AFTER_TAKEOFF_S - 1) == ""  # may still lift off
    assert climb_failure(v, accepted=100.0, now=100.0 + GROUND_AFTER_TAKEOFF_S + 1).startswith(
        "still on the ground 16 s"
    )
    v.sensors_enabled |= baro
    assert "barometer unhealthy (SYS_STATUS) during the take-off" in climb_failure(v, 100.0, now=101.0)
    v.armed = False
    assert (
        climb_failure(v, 100.0, now=101.0)
        == "disarmed before reaching its start altitude; it said 'No valid data from Baro 0'"
    )


@pytest.mark.parametrize("autopilot, base", [("px4", 185), ("ardupilot", 187)])
def test_a_barometer_lost_at_arming_fails_the_take_off_at_once_naming_the_vehicle(autopilot, base):
    """PX4 SIH on a loaded machine: "No valid data from Baro 0", and the take-off never leaves the
    ground. The flight must say which vehicle and why within seconds, not after the 60 s take-off
    timeout, and bring the others down."""
    import time

    base = free_base(base, autopilot)
    plan = lanes_plan()
    with SimFleet(
        plan.mission, autopilot=autopilot, instance_base=base, host=HOST, ekf_delay_s=0.5, baro_fails_on_arm=["uav2"]
    ) as sim:
        links = resolve_links(plan, autopilot_ports=autopilot, instance_base=base, host=HOST)
        t0 = time.monotonic()
        with pytest.raises(FlightAborted) as e:
            fly(plan, links, FlightOptions(heartbeat_timeout_s=10.0, ready_timeout_s=20.0, **FAST))
        elapsed = time.monotonic() - t0
        deadline = time.monotonic() + 20.0
        while any(s.armed for s in sim.snapshot()) and time.monotonic() < deadline:
            time.sleep(0.1)
        armed = [s.vehicle_id for s in sim.snapshot() if s.armed]
    message = str(e.value)
    assert "climb to the start altitude: uav2: barometer unhealthy (SYS_STATUS) during the take-off" in message
    assert "No valid data from Baro 0" in message
    assert "uav1" not in message.split("; then")[0]  # only the vehicle that failed is named
    assert elapsed < 30.0, elapsed  # readiness, arming and seconds of climb: not the 60 s timeout
    assert armed == []  # the others were brought down by the abort policy
