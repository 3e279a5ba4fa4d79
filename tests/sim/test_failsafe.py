"""The ground-station-loss failsafe in the simulator, per dialect: parameters set over the
parameter protocol choose the action, taken that long after the ground station's last
HEARTBEAT (ArduPilot FS_GCS_ENABLE / FS_GCS_TIMEOUT, PX4 NAV_DLL_ACT / COM_DL_LOSS_T, after
COM_FAIL_ACT_T in Hold as PX4's failsafes do); with nothing set, PX4's datalink-loss failsafe
stays off, as in PX4."""

from __future__ import annotations

import struct
import time

import pytest
from support.sim_station import ML, Gcs, Sim, indices, mission, px4_mode

from groundstation.sim.ardupilot import AC_GUIDED, AC_RTL
from groundstation.sim.px4 import PX4_AUTO, PX4_AUTO_LOITER, PX4_AUTO_RTL


def _set(gcs: Gcs, name: str, value: float, int32: bool, bytewise: bool) -> float:
    wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if int32 and bytewise else float(value)
    gcs.conn.mav.param_set_send(
        gcs.target, 1, name.encode(), wire, ML.MAV_PARAM_TYPE_INT32 if int32 else ML.MAV_PARAM_TYPE_REAL32
    )
    m = gcs.wait("PARAM_VALUE", lambda m: m.param_id == name)
    gcs.conn.mav.param_request_read_send(gcs.target, 1, name.encode(), -1)  # and read it again
    m = gcs.wait("PARAM_VALUE", lambda m: m.param_id == name)
    return float(struct.unpack("<i", struct.pack("<f", m.param_value))[0]) if int32 and bytewise else m.param_value


def _fly_with_heartbeats(gcs: Gcs, px4: bool) -> None:
    gcs.send_heartbeat()
    if not px4:
        gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000)
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
    assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
    alt = float("nan") if px4 else 1.5  # PX4: NaN = MIS_TAKEOFF_ALT above home
    assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt).result == ML.MAV_RESULT_ACCEPTED
    beat = [0.0]

    def during():
        if time.monotonic() - beat[0] >= 1.0:
            gcs.send_heartbeat()
            beat[0] = time.monotonic()

    gcs.wait("LOCAL_POSITION_NED", lambda m: m.z < -1.3, timeout=8.0, during=during)
    for _ in range(2):  # a little longer in the air, heard
        time.sleep(0.5)
        during()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_gcs_heartbeats_stop_and_the_vehicle_returns_after_the_timeout(autopilot):
    k = indices()
    px4 = autopilot == "px4"
    with Sim(mission([0, 0, 1]), autopilot=autopilot, instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet)
        if px4:
            assert _set(gcs, "NAV_DLL_ACT", 2, int32=True, bytewise=True) == 2  # return
            assert _set(gcs, "COM_DL_LOSS_T", 2.0, int32=False, bytewise=True) == 2.0
            assert _set(gcs, "COM_FAIL_ACT_T", 1.0, int32=False, bytewise=True) == 1.0  # Hold this long first
        else:
            assert _set(gcs, "FS_GCS_ENABLE", 1, int32=True, bytewise=False) == 1  # RTL
            assert _set(gcs, "FS_GCS_TIMEOUT", 2.0, int32=False, bytewise=False) == 2.0
        _fly_with_heartbeats(gcs, px4)
        last_beat = time.monotonic()
        gcs.send_heartbeat()
        if px4:  # a failsafe proper: Hold for COM_FAIL_ACT_T, then the action
            text = gcs.wait("STATUSTEXT", lambda m: "entering Hold" in m.text, timeout=4.0).text
            assert 1.9 < time.monotonic() - last_beat < 2.4, text
            assert px4_mode(gcs.fresh_heartbeat()) == (PX4_AUTO, PX4_AUTO_LOITER)
        text = gcs.wait("STATUSTEXT", lambda m: "GCS" in m.text or "ground station" in m.text, timeout=4.0).text
        assert (2.9 < time.monotonic() - last_beat < 3.4) if px4 else (1.9 < time.monotonic() - last_beat < 2.4), text
        hb = gcs.fresh_heartbeat()
        assert (px4_mode(hb) == (PX4_AUTO, PX4_AUTO_RTL)) if px4 else hb.custom_mode == AC_RTL
        assert hb.system_status == ML.MAV_STATE_CRITICAL
        gcs.close()


def test_px4_without_nav_dll_act_keeps_holding_when_heartbeats_stop():
    """The simulator's old behaviour, with nothing set: PX4's NAV_DLL_ACT defaults to 0."""
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, params={"COM_DL_LOSS_T": 1.0}) as fleet:
        gcs = Gcs(fleet)
        _fly_with_heartbeats(gcs, True)
        time.sleep(2.0)
        hb = gcs.fresh_heartbeat()
        assert px4_mode(hb) == (PX4_AUTO, PX4_AUTO_LOITER) and hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED
        gcs.close()
