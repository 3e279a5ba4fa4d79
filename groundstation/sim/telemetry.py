"""What a simulated vehicle says: one encoder per MAVLink message it can stream or be asked for.

``encode(vehicle, msgid, now)`` builds the message from the vehicle's state (or returns None when
the real autopilot would not have it yet, e.g. HOME_POSITION before its position estimate is
ready). ``STREAMS`` are the ids MAV_CMD_SET_MESSAGE_INTERVAL accepts; ``REQUESTABLE`` adds the
ones only MAV_CMD_REQUEST_MESSAGE can fetch. Geodetic positions come from the fleet's per-tick
WGS-84 conversion (``fleet.geodetic(row)``, one vectorised pymap3d call for all vehicles).
``emit(vehicle, msgid, now)`` encodes and sends one (the fleet's stream scheduler calls it).
What differs between the dialects (the heartbeat's mode fields, AUTOPILOT_VERSION) comes from
the vehicle's dialect (``vehicle.fw``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from groundstation.wire import mavutil

if TYPE_CHECKING:
    from groundstation.sim.vehicle import SimVehicle

ML = mavutil.mavlink

_SENSORS = (
    ML.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | ML.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | ML.MAV_SYS_STATUS_SENSOR_3D_MAG
    | ML.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | ML.MAV_SYS_STATUS_SENSOR_GPS
    | ML.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | ML.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | ML.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | ML.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | ML.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | ML.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | ML.MAV_SYS_STATUS_AHRS
    | ML.MAV_SYS_STATUS_SENSOR_BATTERY
    | ML.MAV_SYS_STATUS_PREARM_CHECK
)
_NEEDS_ESTIMATE = ML.MAV_SYS_STATUS_SENSOR_GPS | ML.MAV_SYS_STATUS_AHRS | ML.MAV_SYS_STATUS_PREARM_CHECK

# EKF_STATUS_REPORT flags of a healthy ArduPilot EKF, and of one still waiting for GPS
_EKF_GOOD = (
    ML.EKF_ATTITUDE
    | ML.EKF_VELOCITY_HORIZ
    | ML.EKF_VELOCITY_VERT
    | ML.EKF_POS_HORIZ_REL
    | ML.EKF_POS_HORIZ_ABS
    | ML.EKF_POS_VERT_ABS
    | ML.EKF_POS_VERT_AGL
    | ML.EKF_PRED_POS_HORIZ_REL
    | ML.EKF_PRED_POS_HORIZ_ABS
)
_EKF_WAITING = ML.EKF_ATTITUDE | ML.EKF_VELOCITY_VERT | ML.EKF_POS_VERT_ABS | ML.EKF_CONST_POS_MODE


def _usec(v: SimVehicle, now: float) -> int:
    return int((now - v.boot_time) * 1e6)


def _heartbeat(v: SimVehicle, now: float) -> Any:
    fw = v.fw
    return ML.MAVLink_heartbeat_message(
        ML.MAV_TYPE_QUADROTOR, fw.AUTOPILOT, fw.base_mode(), fw.custom_mode(), fw.system_status(), 3
    )


def _sys_status(v: SimVehicle, now: float) -> Any:
    b = v.battery
    health = (_SENSORS if v.ekf_ready(now) else _SENSORS & ~_NEEDS_ESTIMATE) & ~v.failed_sensors
    return ML.MAVLink_sys_status_message(
        _SENSORS,
        _SENSORS,
        health,
        150,
        int(b.voltage_v * 1000),
        int(b.current_a * 100),
        int(round(b.remaining * 100)),
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def _extended_sys_state(v: SimVehicle, now: float) -> Any:
    return ML.MAVLink_extended_sys_state_message(ML.MAV_VTOL_STATE_UNDEFINED, v.landed_state)


def _battery_status(v: SimVehicle, now: float) -> Any:
    b = v.battery
    cells = [int(b.cell_v * 1000)] * b.cells + [0xFFFF] * (10 - b.cells)
    return ML.MAVLink_battery_status_message(
        0,
        ML.MAV_BATTERY_FUNCTION_ALL,
        ML.MAV_BATTERY_TYPE_LIPO,
        0x7FFF,
        cells,
        int(b.current_a * 100),
        int(b.consumed_mah),
        -1,
        int(round(b.remaining * 100)),
        0,
        ML.MAV_BATTERY_CHARGE_STATE_OK,
        [0, 0, 0, 0],
        0,
        0,
    )


def _local_position_ned(v: SimVehicle, now: float) -> Any:
    p, vel = v.p_ned, v.v_ned
    return ML.MAVLink_local_position_ned_message(
        v.time_boot_ms(now), float(p[0]), float(p[1]), float(p[2]), float(vel[0]), float(vel[1]), float(vel[2])
    )


def _heading_cdeg(v: SimVehicle) -> int:
    return int(round(math.degrees(float(v.dyn.yaw[v.row])) * 100)) % 36000


def _global_position_int(v: SimVehicle, now: float) -> Any:
    lat, lon, alt = v.fleet.geodetic(v.row)
    vel = v.v_ned
    return ML.MAVLink_global_position_int_message(
        v.time_boot_ms(now),
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        int(round(alt * 1000)),
        int(round((alt - v.home_geodetic[2]) * 1000)),
        int(round(vel[0] * 100)),
        int(round(vel[1] * 100)),
        int(round(vel[2] * 100)),
        _heading_cdeg(v),
    )


def _attitude(v: SimVehicle, now: float) -> Any:
    roll, pitch = v.dyn.attitude(v.row)
    return ML.MAVLink_attitude_message(
        v.time_boot_ms(now), roll, pitch, float(v.dyn.yaw[v.row]), 0.0, 0.0, float(v.dyn.yaw_rate[v.row])
    )


def _attitude_quaternion(v: SimVehicle, now: float) -> Any:
    roll, pitch = v.dyn.attitude(v.row)
    yaw = float(v.dyn.yaw[v.row])
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
    return ML.MAVLink_attitude_quaternion_message(
        v.time_boot_ms(now), *q, 0.0, 0.0, float(v.dyn.yaw_rate[v.row]), [0.0, 0.0, 0.0, 0.0]
    )


def _home_position(v: SimVehicle, now: float) -> Any:
    if not v.ekf_ready(now):
        return None
    lat, lon, alt = v.home_geodetic
    h = v.home_ned
    return ML.MAVLink_home_position_message(
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        int(round(alt * 1000)),
        float(h[0]),
        float(h[1]),
        float(h[2]),
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        _usec(v, now),
    )


def _gps_global_origin(v: SimVehicle, now: float) -> Any:
    if not v.ekf_ready(now):
        return None
    o = v.ekf_origin
    return ML.MAVLink_gps_global_origin_message(
        int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)), int(round(o.alt_m * 1000)), _usec(v, now)
    )


def _gps_raw_int(v: SimVehicle, now: float) -> Any:
    lat, lon, alt = v.fleet.geodetic(v.row)
    vel = v.v_ned
    ground = math.hypot(vel[0], vel[1])
    cog = int(round(math.degrees(math.atan2(vel[1], vel[0])) * 100)) % 36000 if ground > 0.2 else 0xFFFF
    ready = v.ekf_ready(now)
    return ML.MAVLink_gps_raw_int_message(
        _usec(v, now),
        ML.GPS_FIX_TYPE_3D_FIX if ready else ML.GPS_FIX_TYPE_NO_FIX,
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        int(round(alt * 1000)),
        80,
        120,
        int(round(ground * 100)),
        cog,
        14 if ready else 3,
        int(round(alt * 1000)),
        300,
        500,
        100,
        0,
        0,
    )


def _vfr_hud(v: SimVehicle, now: float) -> Any:
    lat, lon, alt = v.fleet.geodetic(v.row)
    vel = v.v_ned
    ground = float(math.hypot(vel[0], vel[1]))
    return ML.MAVLink_vfr_hud_message(
        ground, ground, _heading_cdeg(v) // 100, 50 if v.armed else 0, float(alt), float(-vel[2])
    )


def _timesync(v: SimVehicle, now: float) -> Any:
    return ML.MAVLink_timesync_message(0, int((now - v.boot_time) * 1e9))


def _type_mask(p: np.ndarray, vel: np.ndarray, a: np.ndarray, yaw: float, yaw_rate: float) -> int:
    mask = 0
    for k in range(3):
        mask |= (1 << k) if math.isnan(p[k]) else 0
        mask |= (8 << k) if math.isnan(vel[k]) else 0
        mask |= (64 << k) if math.isnan(a[k]) else 0
    mask |= ML.POSITION_TARGET_TYPEMASK_YAW_IGNORE if math.isnan(yaw) else 0
    mask |= ML.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE if math.isnan(yaw_rate) else 0
    return mask


def _position_target_local_ned(v: SimVehicle, now: float) -> Any:
    d, i = v.dyn, v.row
    p, vel, a = d.p_sp[i], d.v_sp[i], d.a_sp[i]
    yaw, yaw_rate = float(d.yaw_sp[i]), float(d.yaw_rate_sp[i])
    z = lambda x: 0.0 if math.isnan(x) else float(x)  # noqa: E731
    return ML.MAVLink_position_target_local_ned_message(
        v.time_boot_ms(now),
        ML.MAV_FRAME_LOCAL_NED,
        _type_mask(p, vel, a, yaw, yaw_rate),
        z(p[0]),
        z(p[1]),
        z(p[2]),
        z(vel[0]),
        z(vel[1]),
        z(vel[2]),
        z(a[0]),
        z(a[1]),
        z(a[2]),
        z(yaw),
        z(yaw_rate),
    )


def _ekf_status_report(v: SimVehicle, now: float) -> Any:
    flags = _EKF_GOOD if v.ekf_ready(now) else _EKF_WAITING
    return ML.MAVLink_ekf_status_report_message(flags, 0.02, 0.02, 0.02, 0.01, 0.0, 0.0)


def _autopilot_version(v: SimVehicle, now: float) -> Any:
    return v.fw.autopilot_version()


_ENCODERS: dict[int, Callable[[SimVehicle, float], Any]] = {
    ML.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
    ML.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
    ML.MAVLINK_MSG_ID_BATTERY_STATUS: _battery_status,
    ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position_ned,
    ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position_int,
    ML.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    ML.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
    ML.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
    ML.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: _gps_global_origin,
    ML.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw_int,
    ML.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
    ML.MAVLINK_MSG_ID_TIMESYNC: _timesync,
    ML.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: _position_target_local_ned,
    ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT: _ekf_status_report,
    ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION: _autopilot_version,
}

#: Message ids MAV_CMD_SET_MESSAGE_INTERVAL accepts.
STREAMS = frozenset(_ENCODERS) - {ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
#: Message ids MAV_CMD_REQUEST_MESSAGE accepts.
REQUESTABLE = frozenset(_ENCODERS)


def encode(vehicle: SimVehicle, msgid: int, now: float) -> Any:
    """The message ``msgid`` as ``vehicle`` would send it now, or None if it has none to send."""
    fn = _ENCODERS.get(msgid)
    return None if fn is None else fn(vehicle, now)


def emit(vehicle: SimVehicle, msgid: int, now: float) -> bool:
    """Encode and send one message of type ``msgid`` now; False if it is not available, or
    nobody would hear it (no client yet, link silenced)."""
    if not vehicle.can_send():
        return False
    msg = encode(vehicle, msgid, now)
    if msg is None:
        return False
    vehicle.send(msg)
    return True
