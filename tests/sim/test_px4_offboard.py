"""The PX4 dialect's offboard rules: OFFBOARD only after a setpoint stream, and the offboard-loss failsafe."""

from __future__ import annotations

import time

import pytest
from support.sim_station import ML, POSITION_ONLY, Gcs, Sim, indices, mission, px4_mode

from groundstation.sim.px4 import PX4_AUTO, PX4_AUTO_LAND, PX4_OFFBOARD


def test_px4_offboard_is_refused_without_a_setpoint_stream_and_accepted_after_one_second_of_it():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k) as fleet:
        gcs = Gcs(fleet)
        ack = gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD)
        assert ack.result in (ML.MAV_RESULT_TEMPORARILY_REJECTED, ML.MAV_RESULT_DENIED)
        assert any("Offboard" in t for t in gcs.texts), gcs.texts
        send = lambda: gcs.setpoint((0, 0, -1), mask=POSITION_ONLY)  # noqa: E731
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.4:
            send()
            time.sleep(0.1)
        assert gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD).result == ML.MAV_RESULT_TEMPORARILY_REJECTED
        while time.monotonic() - t0 < 1.2:
            send()
            time.sleep(0.1)
        assert gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD).result == ML.MAV_RESULT_ACCEPTED
        send()
        assert px4_mode(gcs.fresh_heartbeat()) == (PX4_OFFBOARD, 0)
        gcs.close()


def test_px4_offboard_loss_lands_at_once_and_disarms():
    """As PX4 SITL does (docs/sitl.md): COM_OF_LOSS_T after the last setpoint, Commander's mode
    fallback takes COM_OBL_RC_ACT (4: Land) at once; COM_FAIL_ACT_T's Hold is not applied."""
    k = indices()
    with Sim(
        mission([0, 0, 1]), autopilot="px4", instance_base=k, params={"COM_OBL_RC_ACT": 4, "COM_DISARM_LAND": 0.3}
    ) as fleet:
        gcs = Gcs(fleet)
        last_sent = [0.0]

        def send():
            gcs.setpoint((0, 0, -0.5), mask=POSITION_ONLY)
            last_sent[0] = time.monotonic()

        for _ in range(11):
            send()
            time.sleep(0.1)
        gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD)
        gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.wait("LOCAL_POSITION_NED", lambda m: m.z < -0.3, timeout=4.0, during=send)
        # the ground station stops streaming (COM_OF_LOSS_T = 1 s): the loss counts from the last
        # setpoint sent, which can be up to one send interval before the wait above returned
        t_lost = last_sent[0]
        gcs.wait("STATUSTEXT", lambda m: "Failsafe activated" in m.text and "offboard" in m.text, timeout=2.0)
        assert 0.95 < time.monotonic() - t_lost < 1.2
        gcs.wait("STATUSTEXT", lambda m: "landing" in m.text, timeout=0.5)
        hb = gcs.fresh_heartbeat()
        assert px4_mode(hb) == (PX4_AUTO, PX4_AUTO_LAND) and hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == ML.MAV_STATE_CRITICAL
        assert time.monotonic() - t_lost < 1.4  # no Hold first
        gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == ML.MAV_LANDED_STATE_LANDING, timeout=1.0)
        gcs.wait("STATUSTEXT", lambda m: "Disarmed" in m.text, timeout=3.0)
        assert not gcs.armed()
        assert fleet.snapshot()[0].position_enu_m[2] == pytest.approx(0.0, abs=1e-6)
        gcs.close()
