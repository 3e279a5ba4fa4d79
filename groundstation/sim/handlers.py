"""What a simulated vehicle does with each MAVLink message it receives.

``handle(vehicle, msg, now)`` is called by the fleet for every message that reaches the vehicle
(after the link faults), and dispatches on the message id:

- HEARTBEAT: a ground station's (MAV_TYPE_GCS or MAV_AUTOPILOT_INVALID) is remembered per
  system id, for the datalink / GCS failsafes;
- COMMAND_LONG, COMMAND_INT: ``commands.run_command`` (exactly one COMMAND_ACK);
- SET_MODE: the dialect's mode switch, acknowledged as that autopilot does;
- SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT: decoded into a ``types.Setpoint`` in the
  vehicle's local NED frame (``type_mask`` as the dialect reads it, body and offset frames
  rotated and shifted, global positions converted through WGS-84 in one batch per receive
  pass) and handed to the dialect, which decides whether it is flown;
- TIMESYNC, the parameter protocol (https://mavlink.io/en/services/parameter.html), and the
  mission protocol (https://mavlink.io/en/services/mission.html) for the geofence
  (MAV_MISSION_TYPE_FENCE: uploaded, downloaded, cleared, as PX4 and ArduPilot keep it); a
  mission or rally points are refused as before ("no mission here").

A message addressed to another system (or component) is ignored, as is every message type not
listed here. Everything autopilot-specific is asked of the vehicle's dialect (``vehicle.fw``).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from groundstation.sim.commands import run_command
from groundstation.sim.types import Command, FenceUpload, Setpoint
from groundstation.wire import mavutil

if TYPE_CHECKING:
    from groundstation.sim.vehicle import SimVehicle

ML = mavutil.mavlink

Handler = Callable[["SimVehicle", Any, float], None]

_GLOBAL_FRAMES = frozenset(
    {
        ML.MAV_FRAME_GLOBAL_INT,
        ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ML.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
        ML.MAV_FRAME_GLOBAL,
        ML.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        ML.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    }
)
_AMSL_FRAMES = frozenset({ML.MAV_FRAME_GLOBAL_INT, ML.MAV_FRAME_GLOBAL})


def handle(v: SimVehicle, msg: Any, now: float) -> None:
    """React to one incoming message (a pymavlink message) at time ``now``."""
    handler = _HANDLERS.get(msg.get_msgId())
    v.stats["rx"] += 1
    if handler is not None:
        handler(v, msg, now)


def _for_me(v: SimVehicle, target_system: int, target_component: int | None = None) -> bool:
    """Addressed to this vehicle: target system 0 (broadcast) or its own, component 0 or its own."""
    if target_system not in (0, v.sysid):
        return False
    return target_component is None or target_component in (0, v.compid)


def _on_heartbeat(v: SimVehicle, m: Any, now: float) -> None:
    if m.type == ML.MAV_TYPE_GCS or m.autopilot == ML.MAV_AUTOPILOT_INVALID:
        v.gcs_heartbeat_time[m.get_srcSystem()] = now


# commands and modes -----------------------------------------------------------------------------
def _on_command_long(v: SimVehicle, m: Any, now: float) -> None:
    if not _for_me(v, m.target_system, m.target_component):
        return
    cmd = Command(
        m.command,
        (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7),
        m.get_srcSystem(),
        m.get_srcComponent(),
    )
    run_command(v, cmd, now)


def _on_command_int(v: SimVehicle, m: Any, now: float) -> None:
    if not _for_me(v, m.target_system, m.target_component):
        return
    cmd = Command(
        m.command,
        (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z),
        m.get_srcSystem(),
        m.get_srcComponent(),
        frame=m.frame,
    )
    run_command(v, cmd, now)


def _on_set_mode(v: SimVehicle, m: Any, now: float) -> None:
    if not _for_me(v, m.target_system):
        return
    result = v.fw.set_mode(m.base_mode, m.custom_mode, now)
    v.send(
        ML.MAVLink_command_ack_message(v.fw.SET_MODE_ACK_COMMAND, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())
    )


# setpoints ---------------------------------------------------------------------------------------
def _masked(v: SimVehicle, mask: int, m: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """(p, v, a, yaw, yaw_rate) of a SET_POSITION_TARGET_* by its ``type_mask``; ignored -> NaN.

    POSITION_TARGET_TYPEMASK bits 0-2 ignore x/y/z, 3-5 vx/vy/vz, 6-8 afx/afy/afz. PX4 reads each
    bit on its own; ArduPilot ignores a whole group when any of its bits is set.
    """
    nan = math.nan
    raw_p = (m.x, m.y, m.z) if hasattr(m, "x") else (0.0, 0.0, m.alt)
    if v.fw.PER_AXIS_TYPE_MASK:
        p = np.array([nan if mask & (1 << k) else raw_p[k] for k in range(3)], dtype=float)
        vel = np.array([nan if mask & (8 << k) else (m.vx, m.vy, m.vz)[k] for k in range(3)], dtype=float)
        a = np.array([nan if mask & (64 << k) else (m.afx, m.afy, m.afz)[k] for k in range(3)], dtype=float)
    else:
        p = np.full(3, nan) if mask & 0x7 else np.array(raw_p, dtype=float)
        vel = np.full(3, nan) if mask & 0x38 else np.array((m.vx, m.vy, m.vz), dtype=float)
        a = np.full(3, nan) if mask & 0x1C0 else np.array((m.afx, m.afy, m.afz), dtype=float)
    yaw = nan if mask & ML.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(m.yaw)
    yaw_rate = nan if mask & ML.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else float(m.yaw_rate)
    return p, vel, a, yaw, yaw_rate


def _on_setpoint_local(v: SimVehicle, m: Any, now: float) -> None:
    if not _for_me(v, m.target_system, m.target_component):
        return
    p, vel, a, yaw, yaw_rate = _masked(v, m.type_mask, m)
    frame = m.coordinate_frame
    if frame not in v.fw.LOCAL_FRAMES:
        return
    cur = v.p_ned
    if frame in (ML.MAV_FRAME_BODY_NED, ML.MAV_FRAME_BODY_OFFSET_NED):
        yaw0 = float(v.dyn.yaw[v.row])
        vel, a = _rotate_yaw(vel, yaw0), _rotate_yaw(a, yaw0)
        if frame == ML.MAV_FRAME_BODY_OFFSET_NED:
            p = cur + _rotate_yaw(p, yaw0)
    elif frame == ML.MAV_FRAME_LOCAL_OFFSET_NED:
        p = cur + p
    v.fw.on_setpoint(Setpoint(p, vel, a, yaw, yaw_rate, now), now)


def _on_setpoint_global(v: SimVehicle, m: Any, now: float) -> None:
    if not _for_me(v, m.target_system, m.target_component):
        return
    frame = m.coordinate_frame
    if frame not in _GLOBAL_FRAMES:
        return
    p, vel, a, yaw, yaw_rate = _masked(v, m.type_mask, m)
    sp = Setpoint(p, vel, a, yaw, yaw_rate, now)
    if bool(np.isnan(p).all()):
        v.fw.on_setpoint(sp, now)
        return
    alt_m = float(m.alt)
    if frame not in _AMSL_FRAMES:
        alt_m += v.home_geodetic[2]  # relative (terrain: flat ground at home altitude)
    mask_p = np.isnan(p)

    def resolved(ned: np.ndarray) -> None:
        ned = np.array(ned, dtype=float)
        ned[mask_p] = np.nan
        sp.p = ned
        v.fw.on_setpoint(sp, now)

    v.fleet.geodetic_to_local_later(v, m.lat_int / 1e7, m.lon_int / 1e7, alt_m, resolved)


def _rotate_yaw(vec: np.ndarray, yaw: float) -> np.ndarray:
    """Body (forward, right, down) -> NED for a vehicle heading ``yaw`` rad; NaN stays NaN."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * vec[0] - s * vec[1], s * vec[0] + c * vec[1], vec[2]], dtype=float)


# small protocols ---------------------------------------------------------------------------------
def _on_timesync(v: SimVehicle, m: Any, now: float) -> None:
    if m.tc1 == 0:  # a request: answer with our boot-relative time in ns
        v.send(ML.MAVLink_timesync_message(int((now - v.boot_time) * 1e9), m.ts1))


def _param_value_msg(v: SimVehicle, name: str) -> Any:
    """PARAM_VALUE of ``name``; an INT32 travels as its bit pattern (PX4) or cast to float (ArduPilot)."""
    names = list(v.fw.PARAMS)
    d = v.fw.PARAMS[name]
    value = v.params[name]
    if d.type == ML.MAV_PARAM_TYPE_INT32 and v.fw.PARAM_BYTEWISE:
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
    else:
        wire = float(value)
    return ML.MAVLink_param_value_message(name.encode(), wire, d.type, len(names), names.index(name))


def _on_param_request_list(v: SimVehicle, m: Any, now: float) -> None:
    if _for_me(v, m.target_system):
        for name in v.fw.PARAMS:
            v.send(_param_value_msg(v, name))


def _on_param_request_read(v: SimVehicle, m: Any, now: float) -> None:
    if not _for_me(v, m.target_system):
        return
    names = list(v.fw.PARAMS)
    if m.param_index >= 0:
        if m.param_index < len(names):
            v.send(_param_value_msg(v, names[m.param_index]))
        return
    name = _param_name(m.param_id)
    if name in v.fw.PARAMS:
        v.send(_param_value_msg(v, name))


def _on_param_set(v: SimVehicle, m: Any, now: float) -> None:
    if not _for_me(v, m.target_system):
        return
    name = _param_name(m.param_id)
    d = v.fw.PARAMS.get(name)
    if d is None:
        return
    value = float(m.param_value)
    if d.type == ML.MAV_PARAM_TYPE_INT32:
        if v.fw.PARAM_BYTEWISE and m.param_type == ML.MAV_PARAM_TYPE_INT32:
            value = float(struct.unpack("<i", struct.pack("<f", value))[0])
        else:
            value = float(round(value))
    if math.isfinite(value):
        v.params[name] = value
    v.send(_param_value_msg(v, name))  # the answer to a PARAM_SET, whether it took or not


def _param_name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return raw.split("\x00", 1)[0]


def _on_request_data_stream(v: SimVehicle, m: Any, now: float) -> None:
    if _for_me(v, m.target_system):
        v.fw.request_data_stream(m.req_stream_id, m.req_message_rate, bool(m.start_stop))


# the mission protocol (https://mavlink.io/en/services/mission.html): only the geofence is kept
#: MAV_CMD_NAV_FENCE_* items a fence (MAV_MISSION_TYPE_FENCE) may hold (https://mavlink.io/en/services/geofence.html)
FENCE_COMMANDS = frozenset(
    {
        ML.MAV_CMD_NAV_FENCE_RETURN_POINT,
        ML.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        ML.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        ML.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        ML.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    }
)
_FENCE = ML.MAV_MISSION_TYPE_FENCE


def _mission_type(m: Any) -> int:
    return int(getattr(m, "mission_type", 0))


def _mission_ack(v: SimVehicle, m: Any, result: int) -> None:
    v.send(ML.MAVLink_mission_ack_message(m.get_srcSystem(), m.get_srcComponent(), result, _mission_type(m)))


def _request_item(v: SimVehicle, sysid: int, compid: int, seq: int) -> None:
    v.send(ML.MAVLink_mission_request_int_message(sysid, compid, seq, _FENCE))


def _on_mission_request_list(v: SimVehicle, m: Any, now: float) -> None:
    """A download: MISSION_COUNT (0 for a mission or rally points: none are kept)."""
    if _for_me(v, m.target_system):
        n = len(v.fence_items) if _mission_type(m) == _FENCE else 0
        v.download_next = 0 if _mission_type(m) == _FENCE else None
        v.send(ML.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(), n, _mission_type(m)))


def _on_mission_request_int(v: SimVehicle, m: Any, now: float) -> None:
    """The ground station downloads item ``seq`` of the fence: MISSION_ITEM_INT as it was uploaded.
    PX4 (``STRICT_MISSION_DOWNLOAD``) serves only the next item or the last one again, and ends the
    transfer with MAV_MISSION_ERROR on any other (as PX4 SITL did); ArduPilot serves any."""
    if not _for_me(v, m.target_system):
        return
    if _mission_type(m) != _FENCE or not 0 <= m.seq < len(v.fence_items):
        _mission_ack(v, m, ML.MAV_MISSION_INVALID_SEQUENCE if _mission_type(m) == _FENCE else ML.MAV_MISSION_ERROR)
        return
    if v.fw.STRICT_MISSION_DOWNLOAD:
        nxt = v.download_next
        if nxt is None or m.seq not in (nxt, nxt - 1):
            v.download_next = None
            _mission_ack(v, m, ML.MAV_MISSION_ERROR)
            return
        v.download_next = max(nxt, m.seq + 1)
    item = v.fence_items[m.seq]
    item.target_system, item.target_component = m.get_srcSystem(), m.get_srcComponent()
    v.send(item)


def _on_mission_clear_all(v: SimVehicle, m: Any, now: float) -> None:
    if _for_me(v, m.target_system):
        if _mission_type(m) in (_FENCE, ML.MAV_MISSION_TYPE_ALL):
            v.fence_items = []
        _mission_ack(v, m, ML.MAV_MISSION_ACCEPTED)


def _on_mission_count(v: SimVehicle, m: Any, now: float) -> None:
    """An upload starts: a fence is requested item by item (MISSION_REQUEST_INT); a mission or
    rally points are refused (MAV_MISSION_UNSUPPORTED: not simulated)."""
    if not _for_me(v, m.target_system):
        return
    if _mission_type(m) != _FENCE:
        _mission_ack(v, m, ML.MAV_MISSION_UNSUPPORTED)
        return
    if m.count == 0:
        v.fence_items, v.fence_upload = [], None
        _mission_ack(v, m, ML.MAV_MISSION_ACCEPTED)
        return
    v.fence_upload = FenceUpload(int(m.count), m.get_srcSystem(), m.get_srcComponent(), [], now)
    _request_item(v, m.get_srcSystem(), m.get_srcComponent(), 0)


def _on_mission_item_int(v: SimVehicle, m: Any, now: float) -> None:
    """One fence item of an upload: the next is requested, a repeated or early one makes the
    vehicle ask again for the one it expects; after the last, MISSION_ACK and the fence is live."""
    up = v.fence_upload
    if not _for_me(v, m.target_system) or _mission_type(m) != _FENCE:
        return
    if up is None:
        _mission_ack(v, m, ML.MAV_MISSION_ACCEPTED if m.seq < len(v.fence_items) else ML.MAV_MISSION_DENIED)
        return
    count, sysid, compid, items = up.count, up.gcs_system, up.gcs_component, up.items
    up.asked_s, up.tries = now, 1
    if m.seq != len(items):
        _request_item(v, sysid, compid, len(items))
        return
    if m.command not in FENCE_COMMANDS or m.frame not in (ML.MAV_FRAME_GLOBAL, ML.MAV_FRAME_GLOBAL_INT):
        v.fence_upload = None
        bad_frame = m.command in FENCE_COMMANDS
        _mission_ack(v, m, ML.MAV_MISSION_UNSUPPORTED_FRAME if bad_frame else ML.MAV_MISSION_UNSUPPORTED)
        return
    items.append(m)
    if len(items) < count:
        _request_item(v, sysid, compid, len(items))
        return
    v.fence_items, v.fence_upload = items, None
    v.statustext(ML.MAV_SEVERITY_INFO, f"Geofence: {count} fence item(s) received")
    _mission_ack(v, m, ML.MAV_MISSION_ACCEPTED)


_HANDLERS: dict[int, Handler] = {
    ML.MAVLINK_MSG_ID_HEARTBEAT: _on_heartbeat,
    ML.MAVLINK_MSG_ID_COMMAND_LONG: _on_command_long,
    ML.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int,
    ML.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
    ML.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: _on_setpoint_local,
    ML.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: _on_setpoint_global,
    ML.MAVLINK_MSG_ID_TIMESYNC: _on_timesync,
    ML.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
    ML.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
    ML.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
    ML.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: _on_request_data_stream,
    ML.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: _on_mission_request_list,
    ML.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: _on_mission_clear_all,
    ML.MAVLINK_MSG_ID_MISSION_COUNT: _on_mission_count,
    ML.MAVLINK_MSG_ID_MISSION_ITEM_INT: _on_mission_item_int,
    ML.MAVLINK_MSG_ID_MISSION_REQUEST_INT: _on_mission_request_int,
    ML.MAVLINK_MSG_ID_MISSION_REQUEST: _on_mission_request_int,
}
