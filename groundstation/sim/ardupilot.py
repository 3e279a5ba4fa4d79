"""The ArduPilot dialect: an ArduCopter SITL (no MAVProxy in front) as a ground station sees it.

What ArduCopter does differently from PX4, all here: the ports (it serves TCP on 5760+10k and
boots when its first client connects), the heartbeat (``custom_mode`` = the Copter mode number),
almost no streams until a ground station asks (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM),
arming checks ("Need Position Estimate", "Mode not armable"), modes that need a position,
takeoff only when armed in GUIDED to an altitude above home, setpoints only in GUIDED with a
whole-group ``type_mask``, the GCS heartbeat failsafe, automatic disarming, and INT32
parameters cast to float. docs/sim.md lists the values and wording.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from groundstation.sim.firmware import CAPABILITIES, FORCE_MAGIC, Firmware, sw_version
from groundstation.sim.transport import Link, ParserFactory, TcpServerLink
from groundstation.sim.types import INT32, Behaviour, Command, ParamDef, Setpoint
from groundstation.wire import mavutil

ML = mavutil.mavlink

#: ArduPilot SITL's SERIAL0: vehicle k listens on TCP 127.0.0.1:(5760+10 k) (DESIGN.md)
TCP_PORT = 5760
#: MAV_CMD_COMPONENT_ARM_DISARM param2 that arms without the checks (ArduPilot's own magic)
FORCE_ARM_MAGIC = 2989

AC_STABILIZE, AC_ACRO, AC_ALT_HOLD, AC_AUTO, AC_GUIDED, AC_LOITER, AC_RTL, AC_CIRCLE = 0, 1, 2, 3, 4, 5, 6, 7
AC_LAND, AC_POSHOLD, AC_BRAKE = 9, 16, 17
ARDUCOPTER_MODE_NAMES = {
    AC_STABILIZE: "STABILIZE",
    AC_ACRO: "ACRO",
    AC_ALT_HOLD: "ALT_HOLD",
    AC_AUTO: "AUTO",
    AC_GUIDED: "GUIDED",
    AC_LOITER: "LOITER",
    AC_RTL: "RTL",
    AC_CIRCLE: "CIRCLE",
    AC_LAND: "LAND",
    AC_POSHOLD: "POSHOLD",
    AC_BRAKE: "BRAKE",
}
_AC_NEEDS_POSITION = {AC_AUTO, AC_GUIDED, AC_LOITER, AC_RTL, AC_CIRCLE, AC_POSHOLD, AC_BRAKE}
_AC_NOT_ARMABLE = {AC_RTL, AC_LAND, AC_CIRCLE, AC_BRAKE, AC_AUTO}
_AC_GUIDED_FLAG_MODES = {AC_AUTO, AC_GUIDED, AC_LOITER, AC_RTL, AC_CIRCLE, AC_POSHOLD, AC_BRAKE}

# REQUEST_DATA_STREAM groups (ArduCopter's SRx_ stream sets, restricted to what the sim encodes)
_AC_DATA_STREAMS = {
    ML.MAV_DATA_STREAM_EXTENDED_STATUS: (
        ML.MAVLINK_MSG_ID_SYS_STATUS,
        ML.MAVLINK_MSG_ID_GPS_RAW_INT,
        ML.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
        ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    ML.MAV_DATA_STREAM_POSITION: (ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    ML.MAV_DATA_STREAM_EXTRA1: (ML.MAVLINK_MSG_ID_ATTITUDE,),
    ML.MAV_DATA_STREAM_EXTRA2: (ML.MAVLINK_MSG_ID_VFR_HUD,),
    ML.MAV_DATA_STREAM_EXTRA3: (ML.MAVLINK_MSG_ID_BATTERY_STATUS, ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
}


class ArduCopter(Firmware):
    """ArduCopter (4.5) mode logic, arming checks and GCS failsafe, as far as the link shows them."""

    AUTOPILOT = ML.MAV_AUTOPILOT_ARDUPILOTMEGA
    NAME = "ardupilot"
    PARAM_BYTEWISE = False
    PER_AXIS_TYPE_MASK = False
    UNKNOWN_MESSAGE_RESULT = ML.MAV_RESULT_FAILED
    DENIED_RESULT = ML.MAV_RESULT_FAILED
    SET_MODE_ACK_COMMAND = ML.MAVLINK_MSG_ID_SET_MODE
    #: the sim's default; a real ArduCopter SITL took about 40 s (docs/sitl.md)
    EKF_DELAY_S = 3.0
    #: s the vehicle stays in LAND on the ground before disarming (land detector + disarm)
    LAND_DISARM_S = 1.0
    PARAMS = {
        "MAV_SYSID": ParamDef(1, INT32),
        "MAV_GCS_SYSID": ParamDef(255, INT32),  # only this system's HEARTBEATs keep the GCS failsafe away
        "FS_GCS_ENABLE": ParamDef(5, INT32),  # 0 off, 1 RTL, 5 LAND (sim default 5; ArduCopter's is 0)
        "FS_GCS_TIMEOUT": ParamDef(5.0),  # s
        "DISARM_DELAY": ParamDef(10, INT32),  # s armed on the ground -> disarm
        "GUID_TIMEOUT": ParamDef(3.0),  # s a velocity/acceleration target stays valid in GUIDED
        "WPNAV_SPEED_UP": ParamDef(100.0),  # cm/s takeoff climb (sim default 100; ArduCopter's is 250)
        "WPNAV_SPEED_DN": ParamDef(150.0),  # cm/s
        "LAND_SPEED": ParamDef(50.0),  # cm/s final descent
        "LAND_SPEED_HIGH": ParamDef(0.0),  # cm/s above LAND_ALT_LOW, 0 = WPNAV_SPEED_DN
        "LAND_ALT_LOW": ParamDef(1000.0),  # cm
        "RTL_ALT": ParamDef(1500.0),  # cm above home
        "FENCE_ENABLE": ParamDef(0, INT32),  # 0 off, 1 on (ArduCopter 4.5 default 0)
        "FENCE_TYPE": ParamDef(7, INT32),  # bitmask: 1 max altitude, 2 circle, 4 polygon, 8 min altitude
        "FENCE_ACTION": ParamDef(
            1, INT32
        ),  # 0 report, 1 RTL or land, 2 land, 3 SmartRTL/RTL/land, 4 brake/land, 5 SmartRTL/land
        "FENCE_ALT_MAX": ParamDef(100.0),  # m above home
        "FENCE_MARGIN": ParamDef(2.0),  # m
    }

    @staticmethod
    def open_link(host: str, index: int, parser_factory: ParserFactory, boot: Callable[[], None]) -> Link:
        link = TcpServerLink(host, TCP_PORT + 10 * index, parser_factory)
        # ArduPilot SITL waits for its first TCP client before it boots: boot time and the
        # position-estimate delay count from that connection
        link.on_first_client = boot
        return link

    @staticmethod
    def endpoint_urls(host: str, index: int) -> tuple[str, str]:
        port = TCP_PORT + 10 * index
        return f"tcp:{host}:{port}", f"tcpout://{host}:{port}"

    @classmethod
    def gcs_failsafe_params(cls, timeout_s: float) -> dict[str, float]:
        return {"FS_GCS_ENABLE": 0} if timeout_s == 0 else {"FS_GCS_TIMEOUT": timeout_s}

    def boot(self, now: float) -> None:
        self.mode = AC_STABILIZE
        self.failsafe = None
        self.fence_breached: str | None = None
        self.v.params["MAV_SYSID"] = self.v.sysid

    @property
    def mode_name(self) -> str:
        return ARDUCOPTER_MODE_NAMES.get(self.mode, str(self.mode))

    def default_intervals(self) -> dict[int, float | None]:
        # without a GCS asking (SRx_ rates 0, no MAVProxy in front): these only
        return {
            ML.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
            ML.MAVLINK_MSG_ID_TIMESYNC: 10.0,
            ML.MAVLINK_MSG_ID_HOME_POSITION: 5.0,
            ML.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 5.0,
        }

    def custom_mode(self) -> int:
        return self.mode

    def base_mode(self) -> int:
        flags = (
            ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | ML.MAV_MODE_FLAG_STABILIZE_ENABLED
            | ML.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        )
        if self.mode in _AC_GUIDED_FLAG_MODES:
            flags |= ML.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.v.armed:
            flags |= ML.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    def autopilot_version(self) -> Any:
        caps = CAPABILITIES | ML.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        return ML.MAVLink_autopilot_version_message(
            caps, sw_version(4, 5, 7), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x41503400 + self.v.sysid, [0] * 18
        )

    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> None:
        groups = list(_AC_DATA_STREAMS) if stream_id == ML.MAV_DATA_STREAM_ALL else [stream_id]
        for g in groups:
            for msgid in _AC_DATA_STREAMS.get(g, ()):
                self.v.set_interval(msgid, 1.0 / rate_hz if start and rate_hz > 0 else None)

    # modes -----------------------------------------------------------------
    def request_mode(self, mode: int, now: float) -> int:
        v = self.v
        name = ARDUCOPTER_MODE_NAMES.get(mode)
        if name is None:
            v.statustext(ML.MAV_SEVERITY_WARNING, f"Mode change failed: unknown mode {mode}")
            return ML.MAV_RESULT_FAILED
        if mode in _AC_NEEDS_POSITION and not v.ekf_ready(now):
            v.statustext(ML.MAV_SEVERITY_WARNING, f"Mode change failed: {name} requires position")
            return ML.MAV_RESULT_FAILED
        if mode in (AC_AUTO, AC_CIRCLE, AC_ACRO):
            v.statustext(ML.MAV_SEVERITY_WARNING, f"Mode change failed: {name} is not simulated")
            return ML.MAV_RESULT_FAILED
        if mode == self.mode:
            # Copter::set_mode returns at once when already in the mode: a repeated GUIDED (a
            # ground station re-sending after a lost ack) must not cut a takeoff short by
            # re-entering GUIDED's hold (it did here, and the takeoff then failed for 60 s)
            return ML.MAV_RESULT_ACCEPTED
        self._enter(mode)
        return ML.MAV_RESULT_ACCEPTED

    def _enter(self, mode: int) -> None:
        v = self.v
        self.mode = mode
        if mode == AC_LAND:
            v.set_behaviour(Behaviour.LAND)
        elif mode == AC_RTL:
            v.set_behaviour(Behaviour.RTL, return_down=float(v.home_ned[2]) - v.param("RTL_ALT") / 100.0)
        else:  # GUIDED starts by holding its stopping point; the others hold with the sticks centred
            v.ext_sp = None
            v.set_behaviour(Behaviour.HOLD)

    def set_mode(self, base_mode: int, custom_mode: int, now: float) -> int:
        if not base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return ML.MAV_RESULT_FAILED
        return self.request_mode(int(custom_mode), now)

    # commands ----------------------------------------------------------------
    def command(self, cmd: Command, now: float) -> int | None:
        v = self.v
        c = cmd.command
        if c == ML.MAV_CMD_COMPONENT_ARM_DISARM:
            p2 = int(round(cmd.p(2))) if math.isfinite(cmd.p(2)) else 0
            if cmd.p(1) == 1:
                if v.armed:
                    return ML.MAV_RESULT_ACCEPTED
                if p2 not in (FORCE_ARM_MAGIC, FORCE_MAGIC):
                    if not v.ekf_ready(now):
                        v.statustext(ML.MAV_SEVERITY_CRITICAL, "Arm: Need Position Estimate")
                        return ML.MAV_RESULT_FAILED
                    if self.mode in _AC_NOT_ARMABLE:
                        v.statustext(ML.MAV_SEVERITY_CRITICAL, "Arm: Mode not armable")
                        return ML.MAV_RESULT_FAILED
                v.arm(now)
                return ML.MAV_RESULT_ACCEPTED
            if cmd.p(1) == 0:
                if not v.armed:
                    return ML.MAV_RESULT_ACCEPTED
                if not v.on_ground and p2 != FORCE_MAGIC:
                    v.statustext(ML.MAV_SEVERITY_CRITICAL, "Disarm: vehicle is flying")
                    return ML.MAV_RESULT_FAILED
                v.disarm(now)
                return ML.MAV_RESULT_ACCEPTED
            return ML.MAV_RESULT_FAILED
        if c == ML.MAV_CMD_DO_SET_MODE:
            if not int(cmd.p(1)) & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return ML.MAV_RESULT_FAILED
            return self.request_mode(int(cmd.p(2)), now)
        if c == ML.MAV_CMD_NAV_TAKEOFF:
            alt_rel = cmd.p(7)  # metres above home
            if self.mode != AC_GUIDED or not v.armed or v.taken_off or not math.isfinite(alt_rel) or alt_rel <= 0:
                return ML.MAV_RESULT_FAILED
            v.set_behaviour(Behaviour.TAKEOFF, target_down=float(v.home_ned[2]) - alt_rel)
            return ML.MAV_RESULT_ACCEPTED
        if c == ML.MAV_CMD_NAV_LAND:
            return self.request_mode(AC_LAND, now)
        if c == ML.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self.request_mode(AC_RTL, now)
        return None

    # setpoints and timers -------------------------------------------------------
    def on_setpoint(self, sp: Setpoint, now: float) -> None:
        v = self.v
        if self.mode != AC_GUIDED or not v.armed:
            return  # ArduCopter takes position targets only in GUIDED
        v.last_sp_time = now
        if v.on_ground and not v.taken_off and v.behaviour is not Behaviour.TAKEOFF:
            return  # landed: the target waits for a NAV_TAKEOFF
        v.accept_setpoint(sp)
        if v.behaviour is not Behaviour.SETPOINT:
            v.set_behaviour(Behaviour.SETPOINT)

    def on_takeoff_complete(self, target_ned: np.ndarray) -> None:
        self.v.set_behaviour(Behaviour.HOLD, at=target_ned)  # GUIDED holds the takeoff point until a target arrives

    def takeoff_speed_mps(self) -> float:
        return self.v.param("WPNAV_SPEED_UP") / 100.0

    def land_speed_mps(self, height_m: float) -> float:
        p = self.v.param
        if height_m * 100.0 <= p("LAND_ALT_LOW"):
            return p("LAND_SPEED") / 100.0
        return (p("LAND_SPEED_HIGH") or p("WPNAV_SPEED_DN")) / 100.0

    def tick(self, now: float) -> None:
        v = self.v
        if v.armed and v.on_ground:
            if self.mode == AC_LAND and v.taken_off:
                self.auto_disarm(now, self.LAND_DISARM_S, "Disarming: landed")
            else:
                self.auto_disarm(now, v.param("DISARM_DELAY"), "Disarming: auto disarm")
        sp = v.ext_sp
        if (
            self.mode == AC_GUIDED
            and v.behaviour is Behaviour.SETPOINT
            and sp is not None
            and not sp.has_position
            and now - sp.t_s > v.param("GUID_TIMEOUT")
        ):
            v.set_behaviour(Behaviour.HOLD)  # stale velocity/acceleration target: stop
        self._gcs_failsafe(now)
        self._fence(now)

    def _fence(self, now: float) -> None:
        """AC_Fence as Copter::fence_check runs it: armed, in the air, FENCE_ENABLE 1; FENCE_TYPE
        picks the altitude (1) and polygon (4) fences; on a new breach FENCE_ACTION: 0 report only,
        1 and 3 RTL, 2, 4 and 5 LAND (SmartRTL and BRAKE are not simulated)."""
        v = self.v
        if not (int(v.param("FENCE_ENABLE")) and v.armed and not v.on_ground):
            self.fence_breached = None
            return
        kinds = int(v.param("FENCE_TYPE"))
        breach = self.fence_breach(v.param("FENCE_ALT_MAX"), bool(kinds & 4), bool(kinds & 1))
        if breach is None or breach == self.fence_breached:
            if breach is None and self.fence_breached is not None:
                v.statustext(ML.MAV_SEVERITY_INFO, "Fence breach cleared")
            self.fence_breached = breach
            return
        self.fence_breached = breach
        action = int(v.param("FENCE_ACTION"))
        v.statustext(ML.MAV_SEVERITY_CRITICAL, f"Fence Breached: {breach}")
        if action in (1, 3) and self.mode not in (AC_RTL, AC_LAND):
            self._enter(AC_RTL)
        elif action in (2, 4, 5) and self.mode != AC_LAND:
            self._enter(AC_LAND)

    def _gcs_failsafe(self, now: float) -> None:
        v = self.v
        enable = int(v.param("FS_GCS_ENABLE"))
        last = v.last_gcs_heartbeat(int(v.param("MAV_GCS_SYSID")))
        if last is None:  # never seen our GCS: the failsafe is not armed
            return
        lost = now - last > v.param("FS_GCS_TIMEOUT")
        if self.failsafe == "gcs":
            if not lost:
                self.failsafe = None
                v.statustext(ML.MAV_SEVERITY_CRITICAL, "GCS Failsafe Cleared")
            return
        if not (enable and lost and v.armed):
            return
        self.failsafe = "gcs"
        v.statustext(ML.MAV_SEVERITY_CRITICAL, "GCS Failsafe")
        if v.on_ground:
            v.disarm(now)
            v.statustext(ML.MAV_SEVERITY_INFO, "Disarming: GCS failsafe while landed")
        elif enable == 1:
            self._enter(AC_RTL)
        else:
            self._enter(AC_LAND)
