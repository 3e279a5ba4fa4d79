"""Telemetry into vehicle state: what each vehicle last told us, decoded once, in the I/O thread.

``VehicleState`` is the fleet's view of one plan vehicle: its identity, what it last reported
(mode, armed flag, landed state, positions in its own NED and in the mission's ENU, battery, EKF
origin, home, acknowledgements, last STATUSTEXT), what the flight streams to it and what was
measured of it in flight. Only the I/O thread writes the telemetry fields; the flight thread
reads them.

``Telemetry`` turns MAVLink messages into that state (``handlers``: one method per message id)
and records what the recording keeps of them (mode and arming changes, EKF origins, status
texts, decimated WGS-84 fixes). Its ``position``, ``origin``, ``mode_and_armed`` (or ``mode`` and
``armed``) and ``text`` are what any backend calls with what it decoded: the pymavlink transport
from MAVLink frames, the MAVSDK one from MAVSDK's telemetry callbacks. Every new local position is handed on to
``on_position`` (the watchdog: tracking error, closest approach, recording). A position that is
not finite (NaN or infinite: no estimate, or garbage that passed the CRC by chance) changes
nothing and is counted in ``rejects`` (``frame_filter.RxRejects.bad_values``); so does one whose
``time_boot_ms`` is not newer than the last one taken (a duplicated or reordered datagram: an
old estimate must not move the vehicle back), unless it is more than ``REBOOT_MS`` older (the
vehicle rebooted, and counts from zero again).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from groundstation.mavlink.autopilots import (
    Autopilot,
    autopilot_from_heartbeat,
    is_armed,
    is_vehicle_heartbeat,
    yaw_from_heading_cdeg,
)
from groundstation.mavlink.frame_filter import RxRejects
from groundstation.mavlink.recorder_process import Recorder
from groundstation.mavlink.setpoints import FrameTransform
from groundstation.wire import mavlink2 as M

#: A position this much older than the last one taken means a reboot, not a late datagram.
REBOOT_MS = 10_000


@dataclass
class GeoPoint:
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(eq=False)
class VehicleState:
    """One plan vehicle: how to reach it, what it last told us, what we are streaming to it."""

    index: int
    id: str
    system_id: int
    url: str
    component_id: int = 1
    autopilot: Autopilot | None = None
    # telemetry (written by the I/O thread)
    last_rx: float | None = None  # monotonic s of the last frame from this vehicle
    last_heartbeat: float | None = None
    base_mode: int = 0
    custom_mode: int = 0
    mode: str = "?"
    armed: bool = False
    system_status: int = 0
    landed_state: int | None = None
    position_ned: np.ndarray | None = None
    velocity_ned: np.ndarray | None = None
    position_t: float | None = None  # monotonic s
    position_boot_ms: int | None = None  # the vehicle's time_boot_ms of that position (LOCAL_POSITION_NED)
    position_enu: np.ndarray | None = None  # mission frame
    velocity_enu: np.ndarray | None = None
    global_position: GeoPoint | None = None
    heading_rad: float | None = None
    ekf_origin: GeoPoint | None = None
    home: GeoPoint | None = None
    battery_pct: float | None = None
    battery_v: float | None = None
    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    sys_status_seen: bool = False
    health: Any = None  # MAVSDK's health report (the mavsdk backend only)
    last_text: str = ""
    last_warning: str = ""  # the last STATUSTEXT of severity WARNING or worse (failures quote it)
    acks: dict[int, tuple[int, float]] = field(default_factory=dict)  # command id -> (result, monotonic s)
    transform: FrameTransform | None = None
    # what the fleet does with it
    stream: str | None = None  # None | "plan" | "hold"
    hold_ned: np.ndarray | None = None
    yaw_rad: float | None = None
    lost: bool = False
    land_sent: bool = False
    # flown statistics (plan phase)
    err_max_m: float = 0.0
    err_sum_sq: float = 0.0
    err_n: int = 0
    closest_m: float = math.inf
    closest_to: str | None = None
    goal_error_m: float | None = None
    next_record_t: float = 0.0
    next_fix_t: float = 0.0

    @property
    def landed(self) -> bool:
        if self.landed_state is not None and self.landed_state != M.MAV_LANDED_STATE_UNDEFINED:
            return self.landed_state == M.MAV_LANDED_STATE_ON_GROUND or not self.armed
        return not self.armed

    @property
    def dialect(self) -> Autopilot:
        """Its ``Autopilot``, known from its first heartbeat on (the phases after it use this)."""
        assert self.autopilot is not None, f"{self.id}: no heartbeat yet"
        return self.autopilot

    def label(self) -> str:
        return f"{self.id} (system {self.system_id} on {self.url})"


def battery_text(v: VehicleState) -> str:
    """``87 %`` or ``15.8 V``, or ``?`` before the vehicle has reported."""
    if v.battery_pct is not None:
        return f"{v.battery_pct:.0f} %"
    return f"{v.battery_v:.1f} V" if v.battery_v is not None else "?"


#: What a decoded local position is handed on to: ``on_position(vehicle, now_s, t_ns)``.
PositionSink = Callable[[VehicleState, float, int], None]


class Telemetry:
    """Decodes what the vehicles send into their ``VehicleState`` (I/O thread).

    ``mission_origin``: the mission's ``origin`` (or None), to which each vehicle's EKF origin is
    related (``FrameTransform.between``). ``record_period_s``: at most one WGS-84 fix per vehicle
    this often in the recording.
    """

    def __init__(self, recorder: Recorder, mission_origin: Any, record_period_s: float, on_position: PositionSink):
        self.rec = recorder
        self.mission_origin = mission_origin
        self.record_period_s = record_period_s
        self.on_position = on_position
        self.rejects: RxRejects | None = None  # counts non-finite positions (set by the backend)
        #: MAVLink message id -> ``handler(vehicle, msg, now_s, t_ns)``.
        self.handlers: dict[int, Callable[[VehicleState, Any, float, int], None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._on_local_position,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._on_global_position,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._on_origin,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._on_home,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._on_sys_status,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._on_battery,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._on_extended_state,
            M.MAVLINK_MSG_ID_COMMAND_ACK: self._on_ack,
            M.MAVLINK_MSG_ID_STATUSTEXT: self._on_text,
        }

    # --- what every backend reports -------------------------------------------------------------
    def position(self, v: VehicleState, p_ned: np.ndarray, v_ned: np.ndarray, now: float, t_ns: int) -> None:
        """A new local position estimate of ``v``: its NED, the mission frame, then ``on_position``."""
        v.position_ned = p_ned
        v.velocity_ned = v_ned
        v.position_t = now
        if v.transform is None:
            return
        v.position_enu = v.transform.to_enu(p_ned)
        v.velocity_enu = v.transform.vector_to_enu(v_ned)
        self.on_position(v, now, t_ns)

    def origin(self, v: VehicleState, origin: GeoPoint, t_ns: int) -> None:
        """``v``'s EKF origin: a new one changes its frame transform, and is recorded."""
        if v.ekf_origin != origin:
            v.ekf_origin = origin
            if self.mission_origin is not None:
                v.transform = FrameTransform.between(self.mission_origin, origin)
            self.rec.event(
                t_ns,
                "info",
                v.id,
                f"{v.id}: EKF origin {origin.lat_deg:.7f}, {origin.lon_deg:.7f}, {origin.alt_m:.2f} m",
                lat_deg=origin.lat_deg,
                lon_deg=origin.lon_deg,
                alt_m=origin.alt_m,
            )

    def mode_and_armed(self, v: VehicleState, mode: str, armed: bool, t_ns: int) -> None:
        """``v``'s mode and armed flag; changes are recorded (not the first report)."""
        if mode != v.mode and v.mode != "?":
            self.rec.event(t_ns, "mode", v.id, f"{v.id}: mode {v.mode} -> {mode}", mode=mode)
        if armed != v.armed and v.mode != "?":
            self.rec.event(t_ns, "arm" if armed else "disarm", v.id, f"{v.id}: {'armed' if armed else 'disarmed'}")
        v.mode, v.armed = mode, armed

    def mode(self, v: VehicleState, mode: str, t_ns: int) -> None:
        """``v``'s mode alone (a backend that reports it apart from the armed flag); a change is recorded."""
        if mode != v.mode and v.mode != "?":
            self.rec.event(t_ns, "mode", v.id, f"{v.id}: mode {v.mode} -> {mode}", mode=mode)
        v.mode = mode

    def armed(self, v: VehicleState, armed: bool, t_ns: int) -> None:
        """``v``'s armed flag alone; a change is recorded (once its mode is known)."""
        if armed != v.armed and v.mode != "?":
            self.rec.event(t_ns, "arm" if armed else "disarm", v.id, f"{v.id}: {'armed' if armed else 'disarmed'}")
        v.armed = armed

    def text(self, v: VehicleState, text: str, t_ns: int, **data: Any) -> None:
        """A STATUSTEXT of ``v``: kept (failures quote it) and recorded."""
        v.last_text = text
        if data.get("severity", M.MAV_SEVERITY_WARNING) <= M.MAV_SEVERITY_WARNING:
            v.last_warning = text
        self.rec.event(t_ns, "info", v.id, f"{v.id}: {text}", **data)

    # --- MAVLink messages -----------------------------------------------------------------------
    def _on_heartbeat(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        if not is_vehicle_heartbeat(msg):
            return
        if v.autopilot is None:
            v.autopilot = autopilot_from_heartbeat(msg)
            v.component_id = msg.get_srcComponent()
        v.last_heartbeat = now
        self.mode_and_armed(v, v.autopilot.mode_name(msg.base_mode, msg.custom_mode), is_armed(msg.base_mode), t_ns)
        v.base_mode, v.custom_mode, v.system_status = msg.base_mode, msg.custom_mode, msg.system_status

    def _on_local_position(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        last = v.position_boot_ms
        if not all(map(math.isfinite, (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))):
            reason = "bad_values"
        elif last is not None and last - REBOOT_MS < msg.time_boot_ms <= last:
            reason = "out_of_order"
        else:
            v.position_boot_ms = msg.time_boot_ms
            self.position(v, np.array([msg.x, msg.y, msg.z]), np.array([msg.vx, msg.vy, msg.vz]), now, t_ns)
            return
        if self.rejects is not None:
            self.rejects.count(reason)

    def _on_global_position(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        fix = v.global_position = GeoPoint(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
        v.heading_rad = yaw_from_heading_cdeg(msg.hdg)
        if now >= v.next_fix_t:
            v.next_fix_t = now + self.record_period_s
            self.rec.fix(v.id, t_ns, fix.lat_deg, fix.lon_deg, fix.alt_m)

    def _on_origin(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        self.origin(v, GeoPoint(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3), t_ns)

    def _on_home(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        v.home = GeoPoint(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)

    def _on_sys_status(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        v.sys_status_seen = True
        v.sensors_present = msg.onboard_control_sensors_present
        v.sensors_enabled = msg.onboard_control_sensors_enabled
        v.sensors_health = msg.onboard_control_sensors_health
        if msg.battery_remaining >= 0:
            v.battery_pct = float(msg.battery_remaining)
        if msg.voltage_battery not in (0, 65535):
            v.battery_v = msg.voltage_battery / 1000.0

    def _on_battery(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        if msg.battery_remaining >= 0:
            v.battery_pct = float(msg.battery_remaining)
        cells = [c for c in msg.voltages if c not in (65535, 0)]
        if cells:
            v.battery_v = sum(cells) / 1000.0

    def _on_extended_state(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        v.landed_state = msg.landed_state

    def _on_ack(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        v.acks[msg.command] = (msg.result, now)

    def _on_text(self, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("utf-8", "replace")
        self.text(v, text, t_ns, severity=int(msg.severity))
