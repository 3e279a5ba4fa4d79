"""The MAVLink protocol rules both dialects keep: one COMMAND_ACK per command, and MAVLink 2 signing."""

from __future__ import annotations

import time

import pytest
from support.sim_station import ML, Gcs, Sim, indices, mission

from groundstation.signing_key import load_signing_key
from groundstation.sim.ardupilot import AC_GUIDED
from groundstation.sim.px4 import PX4_AUTO, PX4_AUTO_LOITER, px4_custom_mode


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_every_command_long_gets_exactly_one_ack(autopilot):
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot=autopilot, instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet)
        commands = [
            (ML.MAV_CMD_DO_DIGICAM_CONTROL, (), {ML.MAV_RESULT_UNSUPPORTED}),
            (31000, (1, 2, 3), {ML.MAV_RESULT_UNSUPPORTED}),  # MAV_CMD_USER_1
            (ML.MAV_CMD_REQUEST_MESSAGE, (ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION,), {ML.MAV_RESULT_ACCEPTED}),
            (ML.MAV_CMD_REQUEST_MESSAGE, (395,), {ML.MAV_RESULT_DENIED, ML.MAV_RESULT_FAILED}),  # COMPONENT_INFORMATION
            (ML.MAV_CMD_SET_MESSAGE_INTERVAL, (99999, 1000), {ML.MAV_RESULT_DENIED, ML.MAV_RESULT_FAILED}),
            (ML.MAV_CMD_SET_MESSAGE_INTERVAL, (ML.MAVLINK_MSG_ID_ATTITUDE, 200_000), {ML.MAV_RESULT_ACCEPTED}),
            (ML.MAV_CMD_COMPONENT_ARM_DISARM, (0,), {ML.MAV_RESULT_ACCEPTED}),
            (ML.MAV_CMD_NAV_LAND, (), {ML.MAV_RESULT_ACCEPTED}),
            (ML.MAV_CMD_DO_SET_MODE, (0, 0), {ML.MAV_RESULT_DENIED, ML.MAV_RESULT_FAILED}),
        ]
        for command, params, _expected in commands:
            p = list(params) + [0.0] * (7 - len(params))
            gcs.conn.mav.command_long_send(gcs.target, 1, command, 0, *p)
        acks = []
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline and len(acks) < len(commands):
            m = gcs.recv("COMMAND_ACK", timeout=0.1)
            if m is not None:
                acks.append(m)
        extra = gcs.recv("COMMAND_ACK", timeout=0.3)  # and no second ACK for any of them
        acks += [extra] if extra is not None else []
        assert [a.command for a in acks] == [c for c, _, _ in commands]
        for ack, (command, _, expected) in zip(acks, commands):
            assert ack.result in expected, (command, ack.result)
            assert (ack.target_system, ack.target_component) == (255, 190)
        assert gcs.last["AUTOPILOT_VERSION"].capabilities & ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        # COMMAND_INT too, and the SET_MODE message (acknowledged as each autopilot does)
        gcs.conn.mav.command_int_send(gcs.target, 1, ML.MAV_FRAME_GLOBAL, 31001, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert gcs.wait("COMMAND_ACK", lambda m: m.command == 31001).result == ML.MAV_RESULT_UNSUPPORTED
        hold = px4_custom_mode(PX4_AUTO, PX4_AUTO_LOITER) if autopilot == "px4" else AC_GUIDED
        gcs.conn.mav.set_mode_send(gcs.target, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, hold)
        ack_for = ML.MAV_CMD_DO_SET_MODE if autopilot == "px4" else ML.MAVLINK_MSG_ID_SET_MODE
        assert gcs.wait("COMMAND_ACK", lambda m: m.command == ack_for).result == ML.MAV_RESULT_ACCEPTED
        assert gcs.fresh_heartbeat().custom_mode == hold
        gcs.close()


def test_signing_ignores_unsigned_commands_and_obeys_signed_ones(tmp_path):
    key_file = tmp_path / "key.txt"
    key_file.write_text("correct horse battery staple\n")
    key = load_signing_key(key_file)
    assert (
        len(key) == 32 and load_signing_key(tmp_path.joinpath("hex").write_text(key.hex()) and tmp_path / "hex") == key
    )
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, signing_key=key) as fleet:
        plain = Gcs(fleet, wait_heartbeat=False)
        plain.heartbeat = plain.wait("HEARTBEAT")
        assert plain.heartbeat.get_header().incompat_flags & ML.MAVLINK_IFLAG_SIGNED  # it signs what it sends
        plain.conn.mav.command_long_send(plain.target, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert plain.recv("COMMAND_ACK", timeout=1.0) is None
        assert not fleet.snapshot()[0].armed and fleet.stats.bad_messages_in >= 1
        plain.close()

        wrong = Gcs(fleet, key=bytes(32), wait_heartbeat=False)  # cannot verify the vehicle's messages either
        got = wrong.recv(timeout=0.5)  # the vehicle's signed bytes do not verify with this key
        assert got is not None and got.get_type() == "BAD_DATA" and "signature" in got.reason
        wrong.conn.mav.command_long_send(wrong.target, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        time.sleep(0.5)
        assert not fleet.snapshot()[0].armed
        wrong.close()

        signed = Gcs(fleet, key=key)
        assert signed.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        assert signed.armed()
        signed.close()
