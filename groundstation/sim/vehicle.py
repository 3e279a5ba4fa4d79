"""One simulated vehicle: its state, its guidance behaviours and what it does with incoming MAVLink.

A ``SimVehicle`` owns row ``row`` of the fleet's ``FleetDynamics`` (its local NED frame, about
its EKF origin) and delegates every autopilot-specific decision (modes, arming rules, failsafes,
parameter names, default streams) to its ``firmware`` (``sim_firmware.Px4`` or
``sim_firmware.ArduCopter``), so PX4/ArduPilot differences live in one module.

Guidance behaviours, the autopilot-neutral things a vehicle can be doing:

- ``HOLD``: brake to zero velocity within the acceleration limit, then hold that point
  (on the ground: stay there).
- ``SETPOINT``: track the ground station's latest SET_POSITION_TARGET_* (offboard / guided).
- ``TAKEOFF``: climb vertically at the takeoff speed to a target altitude.
- ``LAND``: descend at the firmware's landing speed, hold x/y, touch down.
- ``RTL``: climb to the return altitude, fly above home, land.

Outgoing telemetry is encoded by ``sim_telemetry``; the fleet (``sim.SimFleet``) schedules it,
moves the bytes and injects link faults.
"""

from __future__ import annotations



import math
import struct
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Callable

import numpy as np
from groundstation.wire import mavutil

from groundstation import geo
from groundstation.sim import telemetry as sim_telemetry
from groundstation.sim.dynamics import FleetDynamics

if TYPE_CHECKING:
    from groundstation.sim.firmware import Firmware

ML = mavutil.mavlink

#: m/s^2: how hard a takeoff climb starts and stops
TAKEOFF_ACCEL_MPS2 = 1.0
#: MAVLink 2 signing timestamps count 10 us ticks since 2015-01-01 00:00:00 UTC.
SIGNING_EPOCH_UNIX_S = 1420070400


class Behaviour(Enum):
    HOLD = "hold"
    SETPOINT = "setpoint"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"


@dataclass(frozen=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised: ``params[4:6]`` are x/y (ints for COMMAND_INT)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    src_system: int
    src_component: int
    frame: int | None = None  # COMMAND_INT only

    def p(self, k: int) -> float:
        """Parameter ``k`` (1-based, as in the MAVLink spec)."""
        return float(self.params[k - 1])


@dataclass
class Setpoint:
    """An external setpoint in the vehicle's local NED frame; NaN where a component is unused."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    yaw: float
    yaw_rate: float
    t_s: float

    @property
    def has_position(self) -> bool:
        return not bool(np.isnan(self.p).all())


@dataclass
class Battery:
    """A slowly draining 4S pack: 100 % to 0 % in ``flight_time_s`` of armed time."""

    cells: int = 4
    capacity_mah: float = 5000.0
    flight_time_s: float = 1200.0
    remaining: float = 1.0  # fraction
    consumed_mah: float = 0.0
    current_a: float = 0.3

    def update(self, armed: bool, dt: float) -> None:
        self.current_a = 15.0 if armed else 0.3
        if armed:
            self.remaining = max(0.0, self.remaining - dt / self.flight_time_s)
        self.consumed_mah += self.current_a * dt / 3.6

    @property
    def cell_v(self) -> float:
        return 3.5 + 0.7 * self.remaining

    @property
    def voltage_v(self) -> float:
        return self.cells * self.cell_v


class SimVehicle:
    """State + MAVLink handling of one simulated vehicle (see the module docstring)."""

    def __init__(self, *, fleet, row: int, index: int, sysid: int, vehicle_id: str, dyn: FleetDynamics,
                 ekf_origin, home_geodetic: tuple[float, float, float], home_ned: np.ndarray,
                 firmware_cls: type[Firmware], ekf_delay_s: float, params: dict[str, float],
                 signing_key: bytes | None, now: float):
        self.fleet = fleet
        self.row = row
        self.index = index
        self.sysid = sysid
        self.compid = ML.MAV_COMP_ID_AUTOPILOT1
        self.vehicle_id = vehicle_id
        self.dyn = dyn
        self.ekf_origin = ekf_origin
        self.home_geodetic = home_geodetic
        self.home_ned = np.array(home_ned, dtype=float)
        self.signing_key = signing_key
        self.ekf_delay_s = float(ekf_delay_s)
        self.link_down = False  # set by the fleet (--silence): nothing goes out, nothing comes in
        self.has_peer: Callable[[], bool] = lambda: True  # set by the fleet from the transport
        self.mav = ML.MAVLink(None, sysid, self.compid)
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = int((_wall_time() - SIGNING_EPOCH_UNIX_S) * 1e5)
        self.fw: Firmware = firmware_cls(self)
        self.params: dict[str, float] = {name: d.default for name, d in self.fw.PARAMS.items()}
        for name, value in params.items():
            if name in self.params:
                self.params[name] = float(value)
        self.intervals: dict[int, float | None] = {}
        self.stream_gen: dict[int, int] = {}
        self.stats = {"rx": 0, "tx": 0, "commands": 0}
        self._handlers = {
            ML.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            ML.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            ML.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            ML.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            ML.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_setpoint_local,
            ML.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: self._on_setpoint_global,
            ML.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            ML.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            ML.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            ML.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            ML.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._on_request_data_stream,
            ML.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_mission_request_list,
            ML.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_mission_clear_all,
            ML.MAVLINK_MSG_ID_MISSION_COUNT: self._on_mission_count,
        }
        self.boot(now)

    # ------------------------------------------------------------------ lifecycle and state
    def boot(self, now: float) -> None:
        """Power-on state (also after MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN)."""
        self.boot_time = now
        self.ekf_ready_at = now + self.ekf_delay_s
        self.armed = False
        self.dyn.armed[self.row] = False
        self.armed_at: float | None = None
        self.first_armed_at: float | None = getattr(self, "first_armed_at", None)
        self.taken_off = False
        self.landed_since: float | None = now
        self.ext_sp: Setpoint | None = None
        self.last_sp_time: float | None = None
        self.gcs_heartbeat_time: dict[int, float] = {}
        self.behaviour = Behaviour.HOLD
        self._bkw: dict = {}
        self._tick_count = 0
        self.battery = getattr(self, "battery", None) or Battery()
        for msgid in list(self.intervals):
            self.set_interval(msgid, None)
        for msgid, interval in self.fw.default_intervals().items():
            self.set_interval(msgid, interval)
        self.fw.boot(now)
        self.set_behaviour(Behaviour.HOLD)

    @property
    def p_ned(self) -> np.ndarray:
        return self.dyn.p[self.row]

    @property
    def v_ned(self) -> np.ndarray:
        return self.dyn.v[self.row]

    @property
    def on_ground(self) -> bool:
        return bool(self.dyn.on_ground[self.row])

    @property
    def ground_down_m(self) -> float:
        return float(self.dyn.ground_down_m[self.row])

    @property
    def height_m(self) -> float:
        """Height above the ground below the vehicle (positive up)."""
        return self.ground_down_m - float(self.dyn.p[self.row, 2])

    def ekf_ready(self, now: float) -> bool:
        return now >= self.ekf_ready_at

    def param(self, name: str) -> float:
        return self.params[name]

    def time_boot_ms(self, now: float) -> int:
        return int((now - self.boot_time) * 1000.0) & 0xFFFFFFFF

    @property
    def landed_state(self) -> int:
        if not self.armed or self.on_ground:
            return ML.MAV_LANDED_STATE_ON_GROUND
        if self.behaviour is Behaviour.TAKEOFF:
            return ML.MAV_LANDED_STATE_TAKEOFF
        if self.behaviour is Behaviour.LAND:
            return ML.MAV_LANDED_STATE_LANDING
        return ML.MAV_LANDED_STATE_IN_AIR

    def last_gcs_heartbeat(self, sysid: int | None = None) -> float | None:
        if sysid is None:
            return max(self.gcs_heartbeat_time.values(), default=None)
        return self.gcs_heartbeat_time.get(sysid)

    # ------------------------------------------------------------------ arming
    def arm(self, now: float) -> None:
        self.armed = True
        self.dyn.armed[self.row] = True
        self.armed_at = now
        if self.first_armed_at is None:
            self.first_armed_at = now
        self.taken_off = False
        self.landed_since = now if self.on_ground else None
        if self.behaviour is Behaviour.HOLD:
            self.set_behaviour(Behaviour.HOLD)  # re-latch where it stands

    def disarm(self, now: float) -> None:
        self.armed = False
        self.dyn.armed[self.row] = False
        self.armed_at = None
        self.landed_since = now

    # ------------------------------------------------------------------ guidance
    def set_behaviour(self, behaviour: Behaviour, **kw) -> None:
        """Switch guidance; ``kw``: HOLD ``at`` (a point, else where it stops); TAKEOFF
        ``target_down``; RTL ``return_down``."""
        d, i = self.dyn, self.row
        p = d.p[i]
        self.behaviour = behaviour
        self._bkw = kw
        d.clear_setpoint(i)
        if behaviour is Behaviour.HOLD:
            at = kw.pop("at", None)
            if at is not None:  # hold a given point (e.g. the takeoff target)
                d.p_sp[i] = at
                kw["latched"] = True
            else:
                kw["latched"] = False
                d.v_sp[i] = 0.0
                self._maybe_latch_hold()
        elif behaviour is Behaviour.SETPOINT:
            if self.ext_sp is not None:
                self._write_setpoint(self.ext_sp)
            else:
                d.v_sp[i] = 0.0
        elif behaviour is Behaviour.TAKEOFF:
            kw["xy"] = p[:2].copy()
            kw["ramp_down"], kw["ramp_v"] = float(p[2]), 0.0
            d.p_sp[i] = (p[0], p[1], p[2])
        elif behaviour is Behaviour.LAND:
            kw["xy"] = p[:2].copy()
            d.p_sp[i, :2] = p[:2]
        elif behaviour is Behaviour.RTL:
            kw["phase"] = "climb"
            kw["xy"] = p[:2].copy()
            kw["return_down"] = min(float(p[2]), float(kw.get("return_down", p[2])))

    def _maybe_latch_hold(self) -> None:
        d, i = self.dyn, self.row
        speed = float(np.abs(d.v[i]).max())
        if speed < 0.3 or self.on_ground or not self.armed:
            p = d.p[i]
            d.p_sp[i] = p
            if self.on_ground:
                d.p_sp[i, 2] = self.ground_down_m
            d.v_sp[i] = np.nan
            self._bkw["latched"] = True

    def _write_setpoint(self, sp: Setpoint) -> None:
        d, i = self.dyn, self.row
        d.p_sp[i] = sp.p
        d.v_sp[i] = sp.v
        d.a_sp[i] = sp.a
        d.yaw_sp[i] = sp.yaw
        d.yaw_rate_sp[i] = sp.yaw_rate

    def accept_setpoint(self, sp: Setpoint) -> None:
        """Make ``sp`` the tracked setpoint (firmware decides when to call this)."""
        self.ext_sp = sp
        if self.behaviour is Behaviour.SETPOINT:
            self._write_setpoint(sp)

    def update(self, now: float, dt: float) -> None:
        """Per physics step: advance the current behaviour, landed bookkeeping, firmware timers."""
        b = self.behaviour
        if b is not Behaviour.SETPOINT:
            if b is Behaviour.HOLD:
                if not self._bkw.get("latched"):
                    self._maybe_latch_hold()
            elif b is Behaviour.TAKEOFF:
                self._update_takeoff(dt)
            elif b is Behaviour.LAND:
                self._update_land()
            elif b is Behaviour.RTL:
                self._update_rtl()
        if self.armed:
            on_ground = self.on_ground
            if on_ground:
                if self.landed_since is None:
                    self.landed_since = now
                    if self.taken_off:
                        self.fw.on_touchdown(now)
            else:
                self.landed_since = None
                if not self.taken_off and self.height_m > 0.3:
                    self.taken_off = True
        self.battery.update(self.armed, dt)
        self._tick_count += 1
        if self._tick_count % 5 == 0:
            self.fw.tick(now)

    def _update_takeoff(self, dt: float) -> None:
        d, i, kw = self.dyn, self.row, self._bkw
        if not self.armed:
            d.p_sp[i] = d.p[i]
            kw["ramp_down"], kw["ramp_v"] = float(d.p[i, 2]), 0.0
            return
        target = kw["target_down"]
        accel = min(TAKEOFF_ACCEL_MPS2, float(d.a_max[i, 2]))
        pos, vel, acc = trapezoid_step(kw["ramp_down"], kw.get("ramp_v", 0.0), target,
                                       self.fw.takeoff_speed_mps(), accel, dt)
        kw["ramp_down"], kw["ramp_v"] = pos, vel
        d.p_sp[i] = (kw["xy"][0], kw["xy"][1], pos)
        d.v_sp[i, 2] = vel
        d.a_sp[i, 2] = acc
        if pos == target and abs(float(d.p[i, 2]) - target) < 0.05 and abs(float(d.v[i, 2])) < 0.2:
            self.fw.on_takeoff_complete(np.array([kw["xy"][0], kw["xy"][1], target]))

    def _update_land(self) -> None:
        d, i = self.dyn, self.row
        if self.on_ground:
            d.p_sp[i] = (d.p[i, 0], d.p[i, 1], self.ground_down_m)
            d.v_sp[i] = np.nan
        else:
            d.p_sp[i, :2] = self._bkw["xy"]
            d.p_sp[i, 2] = np.nan
            d.v_sp[i] = (np.nan, np.nan, self.fw.land_speed_mps(self.height_m))

    def _update_rtl(self) -> None:
        d, i, kw = self.dyn, self.row, self._bkw
        rd = kw["return_down"]
        if kw["phase"] == "climb":
            d.p_sp[i] = (kw["xy"][0], kw["xy"][1], rd)
            if abs(float(d.p[i, 2]) - rd) < 0.3:
                kw["phase"] = "return"
        if kw["phase"] == "return":
            d.p_sp[i] = (self.home_ned[0], self.home_ned[1], rd)
            horiz = math.hypot(float(d.p[i, 0]) - self.home_ned[0], float(d.p[i, 1]) - self.home_ned[1])
            if horiz < 0.3 and float(np.abs(d.v[i]).max()) < 0.3:
                self.set_behaviour(Behaviour.LAND)

    # ------------------------------------------------------------------ sending
    def send(self, msg) -> None:
        if self.link_down or not self.has_peer():
            return
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.stats["tx"] += 1
        self.fleet.outbound(self, buf)

    def statustext(self, severity: int, text: str) -> None:
        self.fleet.log_event(self, text)
        self.send(ML.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0))

    def emit(self, msgid: int, now: float) -> bool:
        """Encode and send one message of type ``msgid`` now; False if it is not available."""
        if self.link_down or not self.has_peer():
            return False
        msg = sim_telemetry.encode(self, msgid, now)
        if msg is None:
            return False
        self.send(msg)
        return True

    def set_interval(self, msgid: int, interval_s: float | None) -> None:
        self.intervals[msgid] = interval_s
        self.stream_gen[msgid] = self.stream_gen.get(msgid, 0) + 1
        self.fleet.reschedule(self, msgid)

    def new_parser(self):
        """A MAVLink parser for one incoming connection (signing enforced when a key is set)."""
        parser = ML.MAVLink(None, self.sysid, self.compid)
        parser.robust_parsing = True
        if self.signing_key is not None:
            parser.signing.secret_key = self.signing_key
            parser.signing.timestamp = int((_wall_time() - SIGNING_EPOCH_UNIX_S) * 1e5)
            parser.signing.allow_unsigned_callback = _reject_unsigned
        return parser

    # ------------------------------------------------------------------ receiving
    def handle(self, msg, now: float) -> None:
        handler = self._handlers.get(msg.get_msgId())
        self.stats["rx"] += 1
        if handler is not None:
            handler(msg, now)

    def _for_me(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.sysid):
            return False
        return target_component is None or target_component in (0, self.compid)

    def _on_heartbeat(self, m, now: float) -> None:
        if m.type == ML.MAV_TYPE_GCS or m.autopilot == ML.MAV_AUTOPILOT_INVALID:
            self.gcs_heartbeat_time[m.get_srcSystem()] = now

    def _on_command_long(self, m, now: float) -> None:
        if not self._for_me(m.target_system, m.target_component):
            return
        cmd = Command(m.command, (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7),
                      m.get_srcSystem(), m.get_srcComponent())
        self.run_command(cmd, now)

    def _on_command_int(self, m, now: float) -> None:
        if not self._for_me(m.target_system, m.target_component):
            return
        cmd = Command(m.command, (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z),
                      m.get_srcSystem(), m.get_srcComponent(), frame=m.frame)
        self.run_command(cmd, now)

    def run_command(self, cmd: Command, now: float) -> int:
        """Execute ``cmd`` and answer it with exactly one COMMAND_ACK; returns the MAV_RESULT."""
        self.stats["commands"] += 1
        follow_up: list = []
        result = self._common_command(cmd, now, follow_up)
        if result is None:
            result = self.fw.command(cmd, now)
        if result is None:
            result = ML.MAV_RESULT_UNSUPPORTED
        self.send(ML.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.src_system, cmd.src_component))
        for fn in follow_up:
            fn()
        return result

    def _common_command(self, cmd: Command, now: float, follow_up: list) -> int | None:
        c = cmd.command
        if c == ML.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid, us = int(cmd.p(1)), cmd.p(2)
            if msgid not in self.fw.streams():
                return self.fw.UNKNOWN_MESSAGE_RESULT
            if us == -1:
                self.set_interval(msgid, None)
            elif us == 0:
                self.set_interval(msgid, self.fw.default_intervals().get(msgid))
            elif us > 0:
                self.set_interval(msgid, us / 1e6)
            else:
                return ML.MAV_RESULT_DENIED
            return ML.MAV_RESULT_ACCEPTED
        if c == ML.MAV_CMD_GET_MESSAGE_INTERVAL:
            msgid = int(cmd.p(1))
            if msgid not in self.fw.streams():
                us = 0
            else:
                iv = self.intervals.get(msgid)
                us = -1 if iv is None else int(iv * 1e6)
            follow_up.append(lambda: self.send(ML.MAVLink_message_interval_message(msgid, us)))
            return ML.MAV_RESULT_ACCEPTED
        if c == ML.MAV_CMD_REQUEST_MESSAGE:
            msgid = int(cmd.p(1))
            if msgid not in sim_telemetry.REQUESTABLE:
                return self.fw.UNKNOWN_MESSAGE_RESULT
            msg = sim_telemetry.encode(self, msgid, now)
            if msg is None:
                return ML.MAV_RESULT_FAILED
            follow_up.append(lambda: self.send(msg))
            return ML.MAV_RESULT_ACCEPTED
        if c == ML.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            follow_up.append(lambda: self.emit(ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now))
            return ML.MAV_RESULT_ACCEPTED
        if c == ML.MAV_CMD_DO_SET_HOME:
            return self._set_home(cmd)
        if c == ML.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            what = int(cmd.p(1))
            if what == 0:
                return ML.MAV_RESULT_ACCEPTED
            if what != 1:
                return ML.MAV_RESULT_UNSUPPORTED
            if self.armed:
                return self.fw.DENIED_RESULT
            follow_up.append(lambda: self.boot(self.fleet.now()))
            return ML.MAV_RESULT_ACCEPTED
        return None

    def _set_home(self, cmd: Command) -> int:
        if cmd.p(1) == 1:
            lat, lon, alt = self.fleet.geodetic(self.row)
        else:
            lat, lon, alt = cmd.p(5), cmd.p(6), cmd.p(7)
            if cmd.frame is not None:  # COMMAND_INT: degE7
                lat, lon = lat / 1e7, lon / 1e7
            if not all(map(math.isfinite, (lat, lon, alt))):
                return ML.MAV_RESULT_DENIED
        self.home_geodetic = (float(lat), float(lon), float(alt))
        self.home_ned = geo.geodetic_to_ned(lat, lon, alt, self.ekf_origin)
        return ML.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, m, now: float) -> None:
        if not self._for_me(m.target_system):
            return
        result = self.fw.set_mode(m.base_mode, m.custom_mode, now)
        self.send(ML.MAVLink_command_ack_message(self.fw.SET_MODE_ACK_COMMAND, result, 0, 0,
                                                 m.get_srcSystem(), m.get_srcComponent()))

    # setpoints ----------------------------------------------------------
    def _masked(self, mask: int, m) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """(p, v, a, yaw, yaw_rate) from a SET_POSITION_TARGET_* ``type_mask``; ignored -> NaN."""
        nan = math.nan
        raw_p = (m.x, m.y, m.z) if hasattr(m, "x") else (0.0, 0.0, m.alt)
        if self.fw.PER_AXIS_TYPE_MASK:  # PX4: each axis on its own bit
            p = np.array([nan if mask & (1 << k) else raw_p[k] for k in range(3)], dtype=float)
            v = np.array([nan if mask & (8 << k) else (m.vx, m.vy, m.vz)[k] for k in range(3)], dtype=float)
            a = np.array([nan if mask & (64 << k) else (m.afx, m.afy, m.afz)[k] for k in range(3)], dtype=float)
        else:  # ArduPilot: any bit of a group ignores the whole group
            p = np.full(3, nan) if mask & 0x7 else np.array(raw_p, dtype=float)
            v = np.full(3, nan) if mask & 0x38 else np.array((m.vx, m.vy, m.vz), dtype=float)
            a = np.full(3, nan) if mask & 0x1C0 else np.array((m.afx, m.afy, m.afz), dtype=float)
        yaw = nan if mask & ML.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(m.yaw)
        yaw_rate = nan if mask & ML.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else float(m.yaw_rate)
        return p, v, a, yaw, yaw_rate

    def _on_setpoint_local(self, m, now: float) -> None:
        if not self._for_me(m.target_system, m.target_component):
            return
        p, v, a, yaw, yaw_rate = self._masked(m.type_mask, m)
        frame = m.coordinate_frame
        if frame not in self.fw.LOCAL_FRAMES:
            return
        cur = self.p_ned
        if frame in (ML.MAV_FRAME_BODY_NED, ML.MAV_FRAME_BODY_OFFSET_NED):
            yaw0 = float(self.dyn.yaw[self.row])
            v, a = _rotate_yaw(v, yaw0), _rotate_yaw(a, yaw0)
            if frame == ML.MAV_FRAME_BODY_OFFSET_NED:
                p = cur + _rotate_yaw(p, yaw0)
        elif frame == ML.MAV_FRAME_LOCAL_OFFSET_NED:
            p = cur + p
        self.fw.on_setpoint(Setpoint(p, v, a, yaw, yaw_rate, now), now)

    def _on_setpoint_global(self, m, now: float) -> None:
        if not self._for_me(m.target_system, m.target_component):
            return
        frame = m.coordinate_frame
        if frame not in (ML.MAV_FRAME_GLOBAL_INT, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                         ML.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, ML.MAV_FRAME_GLOBAL,
                         ML.MAV_FRAME_GLOBAL_RELATIVE_ALT, ML.MAV_FRAME_GLOBAL_TERRAIN_ALT):
            return
        p, v, a, yaw, yaw_rate = self._masked(m.type_mask, m)
        sp = Setpoint(p, v, a, yaw, yaw_rate, now)
        if bool(np.isnan(p).all()):
            self.fw.on_setpoint(sp, now)
            return
        alt = float(m.alt)
        if frame not in (ML.MAV_FRAME_GLOBAL_INT, ML.MAV_FRAME_GLOBAL):
            alt += self.home_geodetic[2]  # relative (terrain: flat ground at home altitude)
        mask_p = np.isnan(p)

        def resolved(ned: np.ndarray) -> None:
            ned = np.array(ned, dtype=float)
            ned[mask_p] = np.nan
            sp.p = ned
            self.fw.on_setpoint(sp, now)

        self.fleet.geodetic_to_local_later(self, m.lat_int / 1e7, m.lon_int / 1e7, alt, resolved)

    # small protocols ------------------------------------------------------
    def _on_timesync(self, m, now: float) -> None:
        if m.tc1 == 0:
            self.send(ML.MAVLink_timesync_message(int((now - self.boot_time) * 1e9), m.ts1))

    def _param_value_msg(self, name: str):
        names = list(self.fw.PARAMS)
        d = self.fw.PARAMS[name]
        value = self.params[name]
        if d.type == ML.MAV_PARAM_TYPE_INT32 and self.fw.PARAM_BYTEWISE:
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        else:
            wire = float(value)
        return ML.MAVLink_param_value_message(name.encode(), wire, d.type, len(names), names.index(name))

    def _on_param_request_list(self, m, now: float) -> None:
        if self._for_me(m.target_system):
            for name in self.fw.PARAMS:
                self.send(self._param_value_msg(name))

    def _on_param_request_read(self, m, now: float) -> None:
        if not self._for_me(m.target_system):
            return
        names = list(self.fw.PARAMS)
        if m.param_index >= 0:
            if m.param_index < len(names):
                self.send(self._param_value_msg(names[m.param_index]))
            return
        name = _param_name(m.param_id)
        if name in self.fw.PARAMS:
            self.send(self._param_value_msg(name))

    def _on_param_set(self, m, now: float) -> None:
        if not self._for_me(m.target_system):
            return
        name = _param_name(m.param_id)
        d = self.fw.PARAMS.get(name)
        if d is None:
            return
        value = float(m.param_value)
        if d.type == ML.MAV_PARAM_TYPE_INT32:
            if self.fw.PARAM_BYTEWISE and m.param_type == ML.MAV_PARAM_TYPE_INT32:
                value = float(struct.unpack("<i", struct.pack("<f", value))[0])
            else:
                value = float(round(value))
        if math.isfinite(value):
            self.params[name] = value
        self.send(self._param_value_msg(name))

    def _on_request_data_stream(self, m, now: float) -> None:
        if self._for_me(m.target_system):
            self.fw.request_data_stream(m.req_stream_id, m.req_message_rate, bool(m.start_stop))

    def _on_mission_request_list(self, m, now: float) -> None:
        if self._for_me(m.target_system):
            self.send(ML.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(), 0,
                                                       getattr(m, "mission_type", 0)))

    def _on_mission_clear_all(self, m, now: float) -> None:
        if self._for_me(m.target_system):
            self.send(ML.MAVLink_mission_ack_message(m.get_srcSystem(), m.get_srcComponent(),
                                                     ML.MAV_MISSION_ACCEPTED, getattr(m, "mission_type", 0)))

    def _on_mission_count(self, m, now: float) -> None:
        if self._for_me(m.target_system):
            self.send(ML.MAVLink_mission_ack_message(m.get_srcSystem(), m.get_srcComponent(),
                                                     ML.MAV_MISSION_UNSUPPORTED, getattr(m, "mission_type", 0)))


def trapezoid_step(pos: float, vel: float, target: float, v_max: float, a_max: float,
                   dt: float) -> tuple[float, float, float]:
    """One step of a 1-D reference moving to ``target`` with |v| <= v_max, |a| <= a_max, arriving at rest.

    Returns the new (position, velocity, acceleration): a dynamically consistent setpoint (exact
    for constant acceleration over the step), so a vehicle following it with feed-forward neither
    lags nor overshoots. The braking speed accounts for the distance covered during the step, so
    the profile reaches ``target`` with zero velocity instead of stopping abruptly.
    """
    dist = target - pos
    if abs(dist) < 1e-9 and abs(vel) < 1e-9:
        return target, 0.0, 0.0
    s = 1.0 if dist > 0 else -1.0
    d, u = abs(dist), vel * s  # distance left and speed towards the target
    rhs = d - 0.5 * u * dt
    half = 0.5 * a_max * dt
    v_stop = -half + math.sqrt(half * half + 2.0 * a_max * rhs) if rhs > 0 else 0.0
    acc = max(-a_max, min(a_max, (min(v_max, v_stop) - u) / dt))
    u_new = u + acc * dt
    d_new = d - 0.5 * (u + u_new) * dt
    if d_new <= 1e-6:
        return target, 0.0, 0.0
    return target - s * d_new, s * u_new, s * acc


def _rotate_yaw(vec: np.ndarray, yaw: float) -> np.ndarray:
    """Body (forward, right, down) -> NED for a vehicle heading ``yaw`` rad; NaN stays NaN."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * vec[0] - s * vec[1], s * vec[0] + c * vec[1], vec[2]], dtype=float)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return raw.split("\x00", 1)[0]


def _reject_unsigned(mav, msgid: int) -> bool:
    return False


def _wall_time() -> float:
    import time

    return time.time()
