"""How a simulated vehicle executes a COMMAND_LONG or COMMAND_INT and acknowledges it.

The MAVLink command protocol (https://mavlink.io/en/services/command.html): every command
addressed to the vehicle gets exactly one COMMAND_ACK, addressed back to the sender's system and
component, and a command the autopilot does not know is answered MAV_RESULT_UNSUPPORTED.
``run_command`` keeps that rule. It first tries the commands both dialects execute alike (message
intervals and requests, home, reboot), then the vehicle's dialect (``vehicle.fw.command``: arming,
modes, takeoff, land, return). A reply a command asks for (MESSAGE_INTERVAL, the requested
message) follows its ACK, as PX4 and ArduPilot send them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from groundstation import geo
from groundstation.sim import telemetry
from groundstation.sim.types import Command
from groundstation.wire import mavutil

if TYPE_CHECKING:
    from groundstation.sim.vehicle import SimVehicle

ML = mavutil.mavlink


def run_command(v: SimVehicle, cmd: Command, now: float) -> int:
    """Execute ``cmd`` and answer it with exactly one COMMAND_ACK; returns the MAV_RESULT."""
    v.stats["commands"] += 1
    follow_up: list[Callable[[], object]] = []
    result = _common_command(v, cmd, now, follow_up)
    if result is None:
        result = v.fw.command(cmd, now)
    if result is None:
        result = ML.MAV_RESULT_UNSUPPORTED
    v.send(ML.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.src_system, cmd.src_component))
    for fn in follow_up:
        fn()
    return result


def _common_command(v: SimVehicle, cmd: Command, now: float, follow_up: list[Callable[[], object]]) -> int | None:
    """The MAV_RESULT of a command both dialects execute alike, or None if it is not one of them."""
    c = cmd.command
    if c == ML.MAV_CMD_SET_MESSAGE_INTERVAL:  # param1 message id, param2 interval us (0 default, -1 off)
        msgid, us = int(cmd.p(1)), cmd.p(2)
        if msgid not in v.fw.streams():
            return v.fw.UNKNOWN_MESSAGE_RESULT
        if us == -1:
            v.set_interval(msgid, None)
        elif us == 0:
            v.set_interval(msgid, v.fw.default_intervals().get(msgid))
        elif us > 0:
            v.set_interval(msgid, us / 1e6)
        else:
            return ML.MAV_RESULT_DENIED
        return ML.MAV_RESULT_ACCEPTED
    if c == ML.MAV_CMD_GET_MESSAGE_INTERVAL:  # answered with MESSAGE_INTERVAL (0: not available)
        msgid = int(cmd.p(1))
        if msgid not in v.fw.streams():
            us = 0
        else:
            interval_s = v.intervals.get(msgid)
            us = -1 if interval_s is None else int(interval_s * 1e6)
        follow_up.append(lambda: v.send(ML.MAVLink_message_interval_message(msgid, us)))
        return ML.MAV_RESULT_ACCEPTED
    if c == ML.MAV_CMD_REQUEST_MESSAGE:
        msgid = int(cmd.p(1))
        if msgid not in telemetry.REQUESTABLE:
            return v.fw.UNKNOWN_MESSAGE_RESULT
        msg = telemetry.encode(v, msgid, now)
        if msg is None:
            return ML.MAV_RESULT_FAILED
        follow_up.append(lambda: v.send(msg))
        return ML.MAV_RESULT_ACCEPTED
    if c == ML.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        follow_up.append(lambda: telemetry.emit(v, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now))
        return ML.MAV_RESULT_ACCEPTED
    if c == ML.MAV_CMD_DO_SET_HOME:
        return _set_home(v, cmd)
    if c == ML.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:  # param1: 0 nothing, 1 reboot the autopilot
        what = int(cmd.p(1))
        if what == 0:
            return ML.MAV_RESULT_ACCEPTED
        if what != 1:
            return ML.MAV_RESULT_UNSUPPORTED
        if v.armed:
            return v.fw.DENIED_RESULT
        follow_up.append(lambda: v.boot(v.fleet.now()))
        return ML.MAV_RESULT_ACCEPTED
    return None


def _set_home(v: SimVehicle, cmd: Command) -> int:
    """MAV_CMD_DO_SET_HOME: param1 = 1 the current position, else lat/lon/alt in params 5-7."""
    if cmd.p(1) == 1:
        lat, lon, alt = v.fleet.geodetic(v.row)
    else:
        lat, lon, alt = cmd.p(5), cmd.p(6), cmd.p(7)
        if cmd.frame is not None:  # COMMAND_INT: degE7
            lat, lon = lat / 1e7, lon / 1e7
        if not all(map(math.isfinite, (lat, lon, alt))):
            return ML.MAV_RESULT_DENIED
    v.home_geodetic = (float(lat), float(lon), float(alt))
    v.home_ned = geo.geodetic_to_ned(lat, lon, alt, v.ekf_origin)
    return ML.MAV_RESULT_ACCEPTED
