"""Each simulated vehicle is on its DESIGN.md port with its system id and heartbeats like its autopilot."""

from __future__ import annotations

from support.sim_station import HOST, ML, Gcs, Sim, indices, mission

from groundstation.sim.ardupilot import AC_GUIDED, AC_STABILIZE
from groundstation.sim.px4 import PX4_AUTO, PX4_AUTO_LOITER, px4_custom_mode


def test_px4_vehicles_send_px4_heartbeats_on_their_own_ports_with_their_system_ids():
    k = indices(2)
    with Sim(mission([0, 0, 1.5], [2, 0, 1.5]), autopilot="px4", instance_base=k) as fleet:
        assert [e.url for e in fleet.endpoints()] == [f"udpin:{HOST}:{14540 + k}", f"udpin:{HOST}:{14541 + k}"]
        for i in range(2):
            gcs = Gcs(fleet, i)
            hb = gcs.heartbeat
            assert hb.get_srcSystem() == k + i + 1 and hb.get_srcComponent() == 1
            assert hb.autopilot == ML.MAV_AUTOPILOT_PX4 and hb.type == ML.MAV_TYPE_QUADROTOR
            assert hb.base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            assert not hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED
            assert hb.custom_mode == px4_custom_mode(PX4_AUTO, PX4_AUTO_LOITER) == 0x03040000  # Hold
            assert hb.system_status == ML.MAV_STATE_STANDBY
            assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
            hb = gcs.fresh_heartbeat()
            assert hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == ML.MAV_STATE_ACTIVE
            assert gcs.wait("HEARTBEAT", lambda m: m.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED, timeout=1.2)
            gcs.close()


def test_ardupilot_vehicle_serves_tcp_and_boots_in_stabilize():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0) as fleet:
        assert fleet.endpoints()[0].url == f"tcp:{HOST}:{5760 + 10 * k}"
        gcs = Gcs(fleet)
        hb = gcs.heartbeat
        assert hb.get_srcSystem() == k + 1
        assert hb.autopilot == ML.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == ML.MAV_TYPE_QUADROTOR
        assert hb.custom_mode == AC_STABILIZE and hb.base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED).result == 0
        hb = gcs.fresh_heartbeat()
        assert hb.custom_mode == AC_GUIDED and hb.base_mode & ML.MAV_MODE_FLAG_GUIDED_ENABLED
        gcs.close()
