"""Fault injection (loss, latency, silence) and what the vehicles do about a lost ground station."""

from __future__ import annotations

import time

from support.sim_station import ML, Gcs, Sim, indices, mission

from groundstation.sim.ardupilot import AC_GUIDED, AC_LAND


def test_twenty_percent_loss_still_delivers_heartbeats_and_most_telemetry():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, loss=0.2, seed=3) as fleet:
        gcs = Gcs(fleet, wait_heartbeat=False)
        gcs.wait(None)
        for _ in range(10):  # commands and acks are lost too: retry like a ground station would
            gcs.conn.mav.command_long_send(
                gcs.target, 1, ML.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ML.MAVLINK_MSG_ID_HEARTBEAT, 100_000, 0, 0, 0, 0, 0
            )
            if gcs.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2) is not None:
                break
        t0 = time.monotonic()
        gcs.seen.clear()
        while time.monotonic() - t0 < 1.5:
            gcs.recv(timeout=0.1)
        # 1.5 s of 10 Hz heartbeats and 30 Hz positions, 80 % of them arriving
        assert 7 <= gcs.seen.get("HEARTBEAT", 0) <= 15, gcs.seen
        assert 27 <= gcs.seen.get("LOCAL_POSITION_NED", 0) <= 44, gcs.seen
        assert fleet.stats.packets_dropped_out > 0 and fleet.stats.messages_dropped_in >= 0
        gcs.close()


def test_latency_delays_both_directions():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, latency_ms=150) as fleet:
        gcs = Gcs(fleet)
        t0 = time.monotonic()
        gcs.command(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert 0.28 < time.monotonic() - t0 < 0.6
        gcs.close()


def test_silence_after_start_stops_all_output():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, silence=["uav1@start+0.6"]) as fleet:
        gcs = Gcs(fleet)
        assert time.monotonic() - fleet.start_time < 0.6
        time.sleep(max(0.0, 0.65 - (time.monotonic() - fleet.start_time)))
        while gcs.recv(timeout=0.05) is not None:  # what was already on its way
            pass
        assert gcs.recv(timeout=0.8) is None
        assert fleet.snapshot()[0].link_down
        gcs.close()


def test_silence_after_arming_keeps_the_vehicle_flying_on_its_own():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0, silence=["uav1@0.5"]) as fleet:
        gcs = Gcs(fleet)
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
        time.sleep(0.6)
        while gcs.recv(timeout=0.05) is not None:
            pass
        assert gcs.recv(timeout=1.0) is None
        truth = fleet.snapshot()[0]
        assert truth.link_down and truth.armed and truth.position_enu_m[2] > 0.3  # still climbing
        gcs.close()


def test_ardupilot_gcs_failsafe_lands_when_the_ground_station_heartbeat_stops():
    k = indices()
    with Sim(
        mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0, params={"FS_GCS_TIMEOUT": 1.0}
    ) as fleet:
        gcs = Gcs(fleet)
        gcs.send_heartbeat()
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0)
        deadline = time.monotonic() + 2.0
        while fleet.snapshot()[0].position_enu_m[2] < 0.3 and time.monotonic() < deadline:
            gcs.send_heartbeat()  # 20 Hz, a lot more than it needs
            time.sleep(0.05)
        gcs.send_heartbeat()
        t_quiet = time.monotonic()
        gcs.wait("STATUSTEXT", lambda m: m.text == "GCS Failsafe", timeout=2.0)
        assert 0.95 < time.monotonic() - t_quiet < 1.2
        hb = gcs.fresh_heartbeat()
        assert hb.custom_mode == AC_LAND and hb.system_status == ML.MAV_STATE_CRITICAL
        gcs.close()
