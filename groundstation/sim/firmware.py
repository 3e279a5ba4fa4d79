"""The two autopilots the loopback simulator imitates: PX4 and ArduCopter, as seen over MAVLink.

Everything that differs between them lives here (the Skybrush pattern: one object per dialect
instead of ``if px4:`` through the code): heartbeat mode encoding, which commands are accepted in
which state and with which MAV_RESULT and STATUSTEXT, how setpoints are gated (PX4 OFFBOARD needs
a setpoint stream first; ArduPilot takes them only in GUIDED), failsafes (PX4 offboard loss;
ArduPilot GCS heartbeat loss), automatic disarming, default telemetry streams and parameters.

Behaviour follows the real firmware where it is observable on the link; the values and messages
used, and what is simplified, are listed in docs/sim.md. Parameters use the real names and
defaults unless docs/sim.md says otherwise; a ground station can read and set them with the
MAVLink parameter protocol, and ``gs sim --param NAME=VALUE`` overrides them at start.
"""

from __future__ import annotations



import math
from dataclasses import dataclass

import numpy as np
from groundstation.wire import mavutil

from groundstation import geo
from groundstation.sim import telemetry as sim_telemetry
from groundstation.sim.vehicle import Behaviour, Command, Setpoint

ML = mavutil.mavlink

REAL32 = ML.MAV_PARAM_TYPE_REAL32
INT32 = ML.MAV_PARAM_TYPE_INT32
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force (disarm in air, arm without checks)
ARDUPILOT_FORCE_ARM_MAGIC = 2989

_CAPS_COMMON = (ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | ML.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | ML.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | ML.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | ML.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)


@dataclass(frozen=True)
class ParamDef:
    default: float
    type: int = REAL32


def _sw_version(major: int, minor: int, patch: int) -> int:
    return (major << 24) | (minor << 16) | (patch << 8) | ML.FIRMWARE_VERSION_TYPE_OFFICIAL


class Firmware:
    """Interface the vehicle calls; one instance per vehicle (``self.v``)."""

    AUTOPILOT: int
    NAME: str
    PARAMS: dict[str, ParamDef]
    PARAM_BYTEWISE: bool  # INT32 parameters travel as their bit pattern (PX4) or cast to float (ArduPilot)
    PER_AXIS_TYPE_MASK: bool  # PX4 ignores per axis; ArduPilot ignores a whole group on any of its bits
    LOCAL_FRAMES = frozenset({ML.MAV_FRAME_LOCAL_NED, ML.MAV_FRAME_LOCAL_OFFSET_NED,
                              ML.MAV_FRAME_BODY_NED, ML.MAV_FRAME_BODY_OFFSET_NED})
    UNKNOWN_MESSAGE_RESULT: int
    DENIED_RESULT: int
    SET_MODE_ACK_COMMAND: int
    NOT_STREAMED: frozenset = frozenset()

    def __init__(self, vehicle):
        self.v = vehicle
        self.failsafe: str | None = None

    # hooks with defaults
    def boot(self, now: float) -> None: ...
    def tick(self, now: float) -> None: ...
    def on_touchdown(self, now: float) -> None: ...
    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> None: ...

    def streams(self) -> frozenset:
        return sim_telemetry.STREAMS - self.NOT_STREAMED

    def system_status(self) -> int:
        if self.failsafe:
            return ML.MAV_STATE_CRITICAL
        return ML.MAV_STATE_ACTIVE if self.v.armed else ML.MAV_STATE_STANDBY

    def target_down_for_altitude_amsl(self, alt_m: float) -> float:
        """Local NED down of the point at ``alt_m`` directly above the vehicle (WGS-84 exact)."""
        lat, lon, _ = self.v.fleet.geodetic(self.v.row)
        return float(geo.geodetic_to_ned(lat, lon, alt_m, self.v.ekf_origin)[2])

    def auto_disarm(self, now: float, delay_s: float, text: str) -> bool:
        v = self.v
        if v.armed and v.on_ground and v.landed_since is not None and delay_s > 0 and now - v.landed_since >= delay_s:
            v.disarm(now)
            v.statustext(ML.MAV_SEVERITY_INFO, text)
            return True
        return False


# ---------------------------------------------------------------------------------------------
# PX4
# ---------------------------------------------------------------------------------------------

PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_AUTO, PX4_ACRO, PX4_OFFBOARD, PX4_STABILIZED = 1, 2, 3, 4, 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION, PX4_AUTO_RTL, PX4_AUTO_LAND = 1, 2, 3, 4, 5, 6

PX4_MODE_NAMES = {
    (PX4_MANUAL, 0): "MANUAL", (PX4_ALTCTL, 0): "ALTCTL", (PX4_POSCTL, 0): "POSCTL",
    (PX4_AUTO, PX4_AUTO_READY): "AUTO.READY", (PX4_AUTO, PX4_AUTO_TAKEOFF): "AUTO.TAKEOFF",
    (PX4_AUTO, PX4_AUTO_LOITER): "AUTO.LOITER", (PX4_AUTO, PX4_AUTO_MISSION): "AUTO.MISSION",
    (PX4_AUTO, PX4_AUTO_RTL): "AUTO.RTL", (PX4_AUTO, PX4_AUTO_LAND): "AUTO.LAND",
    (PX4_ACRO, 0): "ACRO", (PX4_OFFBOARD, 0): "OFFBOARD", (PX4_STABILIZED, 0): "STABILIZED",
}
_PX4_DISPLAY = {"MANUAL": "Manual", "ALTCTL": "Altitude", "POSCTL": "Position", "ACRO": "Acro",
                "STABILIZED": "Stabilized", "AUTO.MISSION": "Mission", "AUTO.READY": "Ready",
                "OFFBOARD": "Offboard"}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


class Px4(Firmware):
    AUTOPILOT = ML.MAV_AUTOPILOT_PX4
    NAME = "px4"
    PARAM_BYTEWISE = True
    PER_AXIS_TYPE_MASK = True
    UNKNOWN_MESSAGE_RESULT = ML.MAV_RESULT_DENIED
    DENIED_RESULT = ML.MAV_RESULT_TEMPORARILY_REJECTED
    SET_MODE_ACK_COMMAND = ML.MAV_CMD_DO_SET_MODE
    NOT_STREAMED = frozenset({ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT})
    #: setpoints must have streamed this long (at > 2 Hz) before OFFBOARD is accepted
    OFFBOARD_STREAM_S = 1.0
    PARAMS = {
        "MAV_SYS_ID": ParamDef(1, INT32),
        "COM_OF_LOSS_T": ParamDef(1.0),       # s without setpoints before the offboard-loss failsafe
        "COM_OBL_RC_ACT": ParamDef(0, INT32),  # offboard-loss action: 0-2 (no RC: land), 3 return, 4 land, 5 hold
        "COM_FAIL_ACT_T": ParamDef(5.0),      # s of hold before a failsafe action
        "COM_DISARM_PRFLT": ParamDef(10.0),   # s armed on the ground without taking off -> disarm
        "COM_DISARM_LAND": ParamDef(2.0),     # s after touchdown -> disarm
        "COM_DL_LOSS_T": ParamDef(10.0),      # s without GCS heartbeat = datalink lost
        "NAV_DLL_ACT": ParamDef(0, INT32),    # datalink-loss action: 0 off, 1 hold, 2 return, 3 land
        "MIS_TAKEOFF_ALT": ParamDef(2.5),     # m above home when NAV_TAKEOFF param7 is NaN
        "MPC_TKO_SPEED": ParamDef(1.0),       # m/s (PX4 default 1.5; the sim climbs at 1 m/s)
        "MPC_LAND_SPEED": ParamDef(0.7),      # m/s below MPC_LAND_ALT2
        "MPC_LAND_ALT2": ParamDef(5.0),       # m
        "MPC_Z_V_AUTO_DN": ParamDef(1.5),     # m/s descent above MPC_LAND_ALT2
        "RTL_RETURN_ALT": ParamDef(60.0),     # m above home
    }

    def boot(self, now: float) -> None:
        self.main, self.sub = PX4_AUTO, PX4_AUTO_LOITER  # no RC: Position falls back to Hold
        self.failsafe = None
        self.failsafe_since = 0.0
        self.stream_start: float | None = None
        self.v.params["MAV_SYS_ID"] = self.v.sysid

    @property
    def mode_name(self) -> str:
        return PX4_MODE_NAMES.get((self.main, self.sub), f"{self.main}.{self.sub}")

    def default_intervals(self) -> dict[int, float | None]:
        return {
            ML.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
            ML.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
            ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.2,
            ML.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
            ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1 / 30,
            ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1 / 30,
            ML.MAVLINK_MSG_ID_ATTITUDE: 1 / 20,
            ML.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
            ML.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 5.0,
            ML.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
            ML.MAVLINK_MSG_ID_TIMESYNC: 5.0,
        }

    # heartbeat ------------------------------------------------------------
    def custom_mode(self) -> int:
        return px4_custom_mode(self.main, self.sub)

    def base_mode(self) -> int:
        flags = ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.v.armed:
            flags |= ML.MAV_MODE_FLAG_SAFETY_ARMED
        if self.main in (PX4_AUTO, PX4_OFFBOARD):
            flags |= ML.MAV_MODE_FLAG_AUTO_ENABLED | ML.MAV_MODE_FLAG_GUIDED_ENABLED | ML.MAV_MODE_FLAG_STABILIZE_ENABLED
        elif self.main == PX4_POSCTL:
            flags |= (ML.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | ML.MAV_MODE_FLAG_STABILIZE_ENABLED
                      | ML.MAV_MODE_FLAG_GUIDED_ENABLED)
        elif self.main == PX4_MANUAL:
            flags |= ML.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        else:
            flags |= ML.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | ML.MAV_MODE_FLAG_STABILIZE_ENABLED
        return flags

    def autopilot_version(self):
        caps = _CAPS_COMMON | ML.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        return ML.MAVLink_autopilot_version_message(caps, _sw_version(1, 15, 4), 0, 0, 0, [0] * 8, [0] * 8,
                                                    [0] * 8, 0, 0, 0x50583400 + self.v.sysid, [0] * 18)

    # modes -----------------------------------------------------------------
    def _enter(self, main: int, sub: int = 0) -> None:
        self.main, self.sub = main, sub
        v = self.v
        if main == PX4_OFFBOARD:
            v.set_behaviour(Behaviour.SETPOINT)
        elif (main, sub) == (PX4_AUTO, PX4_AUTO_LAND):
            v.set_behaviour(Behaviour.LAND)
        elif (main, sub) == (PX4_AUTO, PX4_AUTO_RTL):
            v.set_behaviour(Behaviour.RTL, return_down=float(v.home_ned[2]) - v.param("RTL_RETURN_ALT"))
        elif (main, sub) == (PX4_AUTO, PX4_AUTO_TAKEOFF):
            alt = self._takeoff_alt_amsl
            v.set_behaviour(Behaviour.TAKEOFF, target_down=self.target_down_for_altitude_amsl(alt))
        else:
            v.set_behaviour(Behaviour.HOLD)

    def offboard_available(self, now: float) -> bool:
        last = self.v.last_sp_time
        return (last is not None and self.stream_start is not None and now - last <= self.v.param("COM_OF_LOSS_T")
                and last - self.stream_start >= self.OFFBOARD_STREAM_S)

    def request_mode(self, main: int, sub: int, now: float) -> int:
        """Switch mode as Commander would; returns the MAV_RESULT."""
        v = self.v
        name = PX4_MODE_NAMES.get((main, sub))
        if name is None:
            return ML.MAV_RESULT_DENIED
        if main == PX4_OFFBOARD and not self.offboard_available(now):
            v.statustext(ML.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
            return ML.MAV_RESULT_TEMPORARILY_REJECTED
        if main in (PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_ACRO, PX4_STABILIZED) or name in ("AUTO.MISSION",
                                                                                            "AUTO.READY"):
            # no RC in the loopback sim (manual modes need one); no mission is ever uploaded
            v.statustext(ML.MAV_SEVERITY_CRITICAL, f"Switching to {_PX4_DISPLAY[name]} is currently not available")
            return ML.MAV_RESULT_TEMPORARILY_REJECTED
        if (main, sub) == (PX4_AUTO, PX4_AUTO_TAKEOFF):
            if not v.ekf_ready(now):
                return ML.MAV_RESULT_TEMPORARILY_REJECTED
            self._takeoff_alt_amsl = v.home_geodetic[2] + v.param("MIS_TAKEOFF_ALT")
        self.failsafe = None
        if (main, sub) != (self.main, self.sub) or main != PX4_OFFBOARD:
            self._enter(main, sub)
        return ML.MAV_RESULT_ACCEPTED

    def set_mode(self, base_mode: int, custom_mode: int, now: float) -> int:
        if not base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return ML.MAV_RESULT_DENIED
        return self.request_mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF, now)

    # commands ----------------------------------------------------------------
    def command(self, cmd: Command, now: float) -> int | None:
        v = self.v
        c = cmd.command
        if c == ML.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(round(cmd.p(2))) == FORCE_MAGIC if math.isfinite(cmd.p(2)) else False
            if cmd.p(1) == 1:
                if v.armed:
                    return ML.MAV_RESULT_ACCEPTED
                if not force and not v.ekf_ready(now):
                    v.statustext(ML.MAV_SEVERITY_CRITICAL, "Arming denied: no valid position estimate")
                    return ML.MAV_RESULT_TEMPORARILY_REJECTED
                if self.main == PX4_OFFBOARD and not self.offboard_available(now):
                    v.statustext(ML.MAV_SEVERITY_CRITICAL, "Arming denied: no offboard signal")
                    return ML.MAV_RESULT_TEMPORARILY_REJECTED
                v.arm(now)
                v.statustext(ML.MAV_SEVERITY_INFO, "Armed by external command")
                return ML.MAV_RESULT_ACCEPTED
            if cmd.p(1) == 0:
                if not v.armed:
                    return ML.MAV_RESULT_ACCEPTED
                if not v.on_ground and not force:
                    v.statustext(ML.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
                    return ML.MAV_RESULT_TEMPORARILY_REJECTED
                v.disarm(now)
                v.statustext(ML.MAV_SEVERITY_INFO, "Disarmed by external command")
                return ML.MAV_RESULT_ACCEPTED
            return ML.MAV_RESULT_DENIED
        if c == ML.MAV_CMD_DO_SET_MODE:
            if not int(cmd.p(1)) & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return ML.MAV_RESULT_DENIED
            return self.request_mode(int(cmd.p(2)), int(cmd.p(3)) if math.isfinite(cmd.p(3)) else 0, now)
        if c == ML.MAV_CMD_NAV_TAKEOFF:
            if not v.ekf_ready(now):
                v.statustext(ML.MAV_SEVERITY_CRITICAL, "Takeoff denied: no valid position estimate")
                return ML.MAV_RESULT_TEMPORARILY_REJECTED
            alt = cmd.p(7)  # AMSL; NaN -> MIS_TAKEOFF_ALT above home
            self._takeoff_alt_amsl = alt if math.isfinite(alt) else v.home_geodetic[2] + v.param("MIS_TAKEOFF_ALT")
            self.failsafe = None
            self._enter(PX4_AUTO, PX4_AUTO_TAKEOFF)
            return ML.MAV_RESULT_ACCEPTED
        if c == ML.MAV_CMD_NAV_LAND:
            self.failsafe = None
            self._enter(PX4_AUTO, PX4_AUTO_LAND)
            return ML.MAV_RESULT_ACCEPTED
        if c == ML.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.failsafe = None
            self._enter(PX4_AUTO, PX4_AUTO_RTL)
            return ML.MAV_RESULT_ACCEPTED
        return None

    # setpoints and timers -------------------------------------------------------
    def on_setpoint(self, sp: Setpoint, now: float) -> None:
        v = self.v
        last = v.last_sp_time
        if last is None or now - last > 0.5:  # slower than 2 Hz: a new stream starts
            self.stream_start = now
        v.last_sp_time = now
        v.accept_setpoint(sp)

    def on_takeoff_complete(self, target_ned: np.ndarray) -> None:
        self.main, self.sub = PX4_AUTO, PX4_AUTO_LOITER
        self.v.set_behaviour(Behaviour.HOLD, at=target_ned)

    def takeoff_speed_mps(self) -> float:
        return self.v.param("MPC_TKO_SPEED")

    def land_speed_mps(self, height_m: float) -> float:
        p = self.v.param
        return p("MPC_LAND_SPEED") if height_m <= p("MPC_LAND_ALT2") else p("MPC_Z_V_AUTO_DN")

    def tick(self, now: float) -> None:
        v = self.v
        if v.armed and v.on_ground:
            if v.taken_off:
                if self.auto_disarm(now, v.param("COM_DISARM_LAND"), "Disarmed by landing"):
                    self._after_landed_disarm()
            else:
                self.auto_disarm(now, v.param("COM_DISARM_PRFLT"), "Disarmed by auto preflight disarming")
        if self.main == PX4_OFFBOARD and v.armed:
            last = v.last_sp_time
            if last is None or now - last > v.param("COM_OF_LOSS_T"):
                self.failsafe, self.failsafe_since = "offboard_hold", now
                v.statustext(ML.MAV_SEVERITY_CRITICAL, "Failsafe activated: no offboard signal, holding")
                self.main, self.sub = PX4_AUTO, PX4_AUTO_LOITER
                v.set_behaviour(Behaviour.HOLD)
        elif self.failsafe == "offboard_hold":
            if self.offboard_available(now):
                self.failsafe = None
                v.statustext(ML.MAV_SEVERITY_INFO, "Failsafe cleared: offboard signal regained")
                self._enter(PX4_OFFBOARD)
            elif now - self.failsafe_since >= v.param("COM_FAIL_ACT_T"):
                self.failsafe = "offboard_action"
                self._failsafe_action(int(v.param("COM_OBL_RC_ACT")), "no offboard signal")
        dll_act = int(v.param("NAV_DLL_ACT"))
        if dll_act and v.armed and self.failsafe != "datalink":
            last_hb = v.last_gcs_heartbeat()
            if last_hb is not None and now - last_hb > v.param("COM_DL_LOSS_T"):
                self.failsafe = "datalink"
                self._failsafe_action({1: 5, 2: 3, 3: 4}.get(dll_act, 4), "no connection to the ground station")
        if self.failsafe and not v.armed:
            self.failsafe = None

    def _failsafe_action(self, action: int, why: str) -> None:
        v = self.v
        if action == 5:
            v.statustext(ML.MAV_SEVERITY_CRITICAL, f"Failsafe: {why}, holding")
            self._enter(PX4_AUTO, PX4_AUTO_LOITER)
        elif action == 3:
            v.statustext(ML.MAV_SEVERITY_CRITICAL, f"Failsafe: {why}, returning")
            self._enter(PX4_AUTO, PX4_AUTO_RTL)
        else:  # 0-2 need an RC that the sim does not have; 4 land; 6/7 not modelled -> land
            v.statustext(ML.MAV_SEVERITY_CRITICAL, f"Failsafe: {why}, landing")
            self._enter(PX4_AUTO, PX4_AUTO_LAND)

    def _after_landed_disarm(self) -> None:
        self.failsafe = None
        self.main, self.sub = PX4_AUTO, PX4_AUTO_LOITER
        self.v.set_behaviour(Behaviour.HOLD)


# ---------------------------------------------------------------------------------------------
# ArduCopter
# ---------------------------------------------------------------------------------------------

AC_STABILIZE, AC_ACRO, AC_ALT_HOLD, AC_AUTO, AC_GUIDED, AC_LOITER, AC_RTL, AC_CIRCLE = 0, 1, 2, 3, 4, 5, 6, 7
AC_LAND, AC_POSHOLD, AC_BRAKE = 9, 16, 17
ARDUCOPTER_MODE_NAMES = {AC_STABILIZE: "STABILIZE", AC_ACRO: "ACRO", AC_ALT_HOLD: "ALT_HOLD", AC_AUTO: "AUTO",
                         AC_GUIDED: "GUIDED", AC_LOITER: "LOITER", AC_RTL: "RTL", AC_CIRCLE: "CIRCLE",
                         AC_LAND: "LAND", AC_POSHOLD: "POSHOLD", AC_BRAKE: "BRAKE"}
_AC_NEEDS_POSITION = {AC_AUTO, AC_GUIDED, AC_LOITER, AC_RTL, AC_CIRCLE, AC_POSHOLD, AC_BRAKE}
_AC_NOT_ARMABLE = {AC_RTL, AC_LAND, AC_CIRCLE, AC_BRAKE, AC_AUTO}
_AC_GUIDED_FLAG_MODES = {AC_AUTO, AC_GUIDED, AC_LOITER, AC_RTL, AC_CIRCLE, AC_POSHOLD, AC_BRAKE}

# REQUEST_DATA_STREAM groups (ArduCopter's SRx_ stream sets, restricted to what the sim encodes)
_AC_DATA_STREAMS = {
    ML.MAV_DATA_STREAM_EXTENDED_STATUS: (ML.MAVLINK_MSG_ID_SYS_STATUS, ML.MAVLINK_MSG_ID_GPS_RAW_INT,
                                         ML.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
                                         ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    ML.MAV_DATA_STREAM_POSITION: (ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    ML.MAV_DATA_STREAM_EXTRA1: (ML.MAVLINK_MSG_ID_ATTITUDE,),
    ML.MAV_DATA_STREAM_EXTRA2: (ML.MAVLINK_MSG_ID_VFR_HUD,),
    ML.MAV_DATA_STREAM_EXTRA3: (ML.MAVLINK_MSG_ID_BATTERY_STATUS, ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
}


class ArduCopter(Firmware):
    AUTOPILOT = ML.MAV_AUTOPILOT_ARDUPILOTMEGA
    NAME = "ardupilot"
    PARAM_BYTEWISE = False
    PER_AXIS_TYPE_MASK = False
    UNKNOWN_MESSAGE_RESULT = ML.MAV_RESULT_FAILED
    DENIED_RESULT = ML.MAV_RESULT_FAILED
    SET_MODE_ACK_COMMAND = ML.MAVLINK_MSG_ID_SET_MODE
    #: s the vehicle stays in LAND on the ground before disarming (land detector + disarm)
    LAND_DISARM_S = 1.0
    PARAMS = {
        "SYSID_THISMAV": ParamDef(1, INT32),
        "SYSID_MYGCS": ParamDef(255, INT32),  # only this system's HEARTBEATs keep the GCS failsafe away
        "FS_GCS_ENABLE": ParamDef(5, INT32),  # 0 off, 1 RTL, 5 LAND (sim default 5; ArduCopter's is 0)
        "FS_GCS_TIMEOUT": ParamDef(5.0),      # s
        "DISARM_DELAY": ParamDef(10, INT32),  # s armed on the ground -> disarm
        "GUID_TIMEOUT": ParamDef(3.0),        # s a velocity/acceleration target stays valid in GUIDED
        "WPNAV_SPEED_UP": ParamDef(100.0),    # cm/s takeoff climb (sim default 100; ArduCopter's is 250)
        "WPNAV_SPEED_DN": ParamDef(150.0),    # cm/s
        "LAND_SPEED": ParamDef(50.0),         # cm/s final descent
        "LAND_SPEED_HIGH": ParamDef(0.0),     # cm/s above LAND_ALT_LOW, 0 = WPNAV_SPEED_DN
        "LAND_ALT_LOW": ParamDef(1000.0),     # cm
        "RTL_ALT": ParamDef(1500.0),          # cm above home
    }

    def boot(self, now: float) -> None:
        self.mode = AC_STABILIZE
        self.failsafe = None
        self.v.params["SYSID_THISMAV"] = self.v.sysid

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
        flags = (ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ML.MAV_MODE_FLAG_STABILIZE_ENABLED
                 | ML.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
        if self.mode in _AC_GUIDED_FLAG_MODES:
            flags |= ML.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.v.armed:
            flags |= ML.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    def autopilot_version(self):
        caps = _CAPS_COMMON | ML.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        return ML.MAVLink_autopilot_version_message(caps, _sw_version(4, 5, 7), 0, 0, 0, [0] * 8, [0] * 8,
                                                    [0] * 8, 0, 0, 0x41503400 + self.v.sysid, [0] * 18)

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
                if p2 not in (ARDUPILOT_FORCE_ARM_MAGIC, FORCE_MAGIC):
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
        if (self.mode == AC_GUIDED and v.behaviour is Behaviour.SETPOINT and sp is not None and not sp.has_position
                and now - sp.t_s > v.param("GUID_TIMEOUT")):
            v.set_behaviour(Behaviour.HOLD)  # stale velocity/acceleration target: stop
        self._gcs_failsafe(now)

    def _gcs_failsafe(self, now: float) -> None:
        v = self.v
        enable = int(v.param("FS_GCS_ENABLE"))
        last = v.last_gcs_heartbeat(int(v.param("SYSID_MYGCS")))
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


FIRMWARES: dict[str, type[Firmware]] = {"px4": Px4, "ardupilot": ArduCopter}
