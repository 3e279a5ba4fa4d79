"""The ArduCopter dialect: streams on request, arming checks, auto-disarm, GUIDED takeoff."""

from __future__ import annotations

import time

import numpy as np
import pytest
from support.sim_station import ML, POSITION_ONLY, Gcs, Sim, indices, mission, near

from groundstation.sim.ardupilot import AC_GUIDED


def test_ardupilot_streams_nothing_but_heartbeat_timesync_home_origin_until_asked():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet, wait_heartbeat=False)  # says nothing: TCP needs no first packet
        deadline = time.monotonic() + 1.2
        while time.monotonic() < deadline:
            gcs.recv(timeout=0.2)
        seen = gcs.seen
        assert set(seen) <= {"HEARTBEAT", "TIMESYNC", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"}, seen
        assert {"HEARTBEAT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"} <= set(seen)

        ack = gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)  # 10 Hz
        assert ack.result == ML.MAV_RESULT_ACCEPTED
        gcs.wait("LOCAL_POSITION_NED", timeout=1.0)
        first = last = gcs.wait("LOCAL_POSITION_NED")
        count = 0
        while last.time_boot_ms - first.time_boot_ms < 1000:
            last = gcs.wait("LOCAL_POSITION_NED")
            count += 1
        assert 9 <= count <= 11  # 10 Hz by the vehicle's own clock (+-1: a tick of send jitter)

        assert gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1).result == 0
        while gcs.recv("LOCAL_POSITION_NED", timeout=0.05) is not None:
            pass
        assert gcs.recv("LOCAL_POSITION_NED", timeout=0.4) is None
        gcs.close()


def test_ardupilot_refuses_to_arm_until_its_position_estimate_is_ready():
    """Like ArduPilot SITL, the vehicle boots when its first TCP client connects, so the
    estimate's delay counts from the connection, not from the start of the sim."""
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=1.0) as fleet:
        time.sleep(1.2)
        gcs = Gcs(fleet)
        booted = fleet.vehicle("uav1").boot_time
        assert booted - fleet.start_time > 1.1
        ack = gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result in (ML.MAV_RESULT_FAILED, ML.MAV_RESULT_DENIED)
        assert "Arm: Need Position Estimate" in gcs.texts
        assert not gcs.armed()
        time.sleep(max(0.0, 1.1 - (time.monotonic() - booted)))
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        assert gcs.armed()
        gcs.close()


def test_ardupilot_disarms_itself_when_armed_and_not_taking_off():
    k = indices()
    with Sim(
        mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0, params={"DISARM_DELAY": 1}
    ) as fleet:
        gcs = Gcs(fleet)
        gcs.conn.mav.param_request_read_send(gcs.target, 1, b"DISARM_DELAY", -1)
        assert gcs.wait("PARAM_VALUE").param_value == 1
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        armed_at = time.monotonic()
        assert gcs.armed()
        gcs.wait("STATUSTEXT", lambda m: "isarm" in m.text, timeout=3.0)
        assert 0.9 < time.monotonic() - armed_at < 1.3
        assert not gcs.armed()
        gcs.close()


def test_ardupilot_repeated_guided_does_not_cut_a_takeoff_short():
    """As Copter::set_mode: a request for the mode it is already in changes nothing (a ground
    station re-sending GUIDED after a lost ack must not stop the climb)."""
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet)
        gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000)
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.2).result == ML.MAV_RESULT_ACCEPTED
        gcs.wait("LOCAL_POSITION_NED", lambda m: m.z < -0.4, timeout=3.0)
        assert (
            gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED).result
            == ML.MAV_RESULT_ACCEPTED
        )
        gcs.wait("LOCAL_POSITION_NED", lambda m: abs(m.z + 1.2) < 0.03 and abs(m.vz) < 0.05, timeout=4.0)
        gcs.close()


def test_ardupilot_takes_off_only_when_armed_in_guided():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet)
        gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000)
        # armed in STABILIZE: no takeoff
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5).result == ML.MAV_RESULT_FAILED
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == ML.MAV_RESULT_ACCEPTED
        # GUIDED but disarmed: no takeoff
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5).result == ML.MAV_RESULT_FAILED
        # a setpoint in GUIDED on the ground does not lift it either
        gcs.setpoint((0, 0, -2), mask=POSITION_ONLY)
        # armed in GUIDED: climbs to 1.2 m above home at about 1 m/s
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        time.sleep(0.3)
        assert gcs.wait("LOCAL_POSITION_NED").z == pytest.approx(0.0, abs=1e-6)
        t0 = time.monotonic()
        assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.2).result == ML.MAV_RESULT_ACCEPTED
        m = gcs.wait("LOCAL_POSITION_NED", lambda m: m.z < -0.6, timeout=3.0)
        assert 0.6 < time.monotonic() - t0 < 1.5 and m.vz == pytest.approx(-1.0, abs=0.15)
        gcs.wait("LOCAL_POSITION_NED", lambda m: abs(m.z + 1.2) < 0.03 and abs(m.vz) < 0.05, timeout=3.0)
        assert gcs.armed() and gcs.heartbeat.custom_mode == AC_GUIDED
        # in the air, GUIDED takes the position target (and keeps it: no stream needed)
        gcs.setpoint((0.6, 0.3, -1.5), mask=POSITION_ONLY)
        gcs.wait("LOCAL_POSITION_NED", lambda m: near(m, (0.6, 0.3, -1.5), 0.03), timeout=6.0)
        np.testing.assert_allclose(fleet.snapshot()[0].position_enu_m, [0.3, 0.6, 1.5], atol=0.05)
        gcs.close()
