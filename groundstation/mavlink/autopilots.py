"""ArduPilot vs PX4: the one place where the two autopilot dialects differ.

An ``Autopilot`` is chosen from a vehicle's HEARTBEAT (``autopilot_from_heartbeat``) and answers
every dialect question the flight asks: how a mode is encoded and named, what arms, what takes off
(and what ``param7`` of MAV_CMD_NAV_TAKEOFF means), how to enter the mode that follows external
setpoints (ArduCopter GUIDED, PX4 OFFBOARD), which setpoint message and ``type_mask`` to stream,
how to hold and how to land. Nothing else in ``groundstation`` tests which autopilot it talks to.

Commands are returned as plain ``Command`` values (a MAV_CMD and its seven parameters, plus the
mode the heartbeat must show once it has worked); ``groundstation.mavlink.commands`` sends them
(as COMMAND_LONG over pymavlink), retries them until acknowledged and waits for the heartbeat to
confirm.

References (read, not guessed):

* ArduCopter: custom_mode is the Copter mode number (GUIDED 4, LAND 9, BRAKE 17 ...), set with
  MAV_CMD_DO_SET_MODE (param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = mode). Taking off is
  GUIDED + arm + MAV_CMD_NAV_TAKEOFF with param7 = altitude *above home* in metres. In GUIDED,
  SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (offsets from the EKF origin) accepts
  position + velocity + acceleration together ("When providing Pos, Vel and/or Accel all 3 axis
  must be provided"); the last position target is held indefinitely.
  https://ardupilot.org/dev/docs/copter-commands-in-guided-mode.html
* PX4: custom_mode packs ``main_mode << 16 | sub_mode << 24`` (OFFBOARD = main 6; AUTO = main 4
  with sub LOITER 3, TAKEOFF 2, LAND 6); MAV_CMD_DO_SET_MODE takes param2 = main, param3 = sub.
  MAV_CMD_NAV_TAKEOFF's param7 is an *AMSL* altitude. OFFBOARD may only be entered once setpoints
  have been streaming (> 2 Hz, PX4 wants about a second of them) and is left when they stop for
  COM_OF_LOSS_T; position + velocity + acceleration in MAV_FRAME_LOCAL_NED is a supported
  combination (velocity and acceleration are feed-forward).
  https://docs.px4.io/main/en/flight_modes/offboard.html
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from groundstation.errors import FlightAborted  # noqa: E402
from groundstation.wire import mavlink2  # noqa: E402

NAN = float("nan")

#: SET_POSITION_TARGET_*: ignore nothing but the yaw rate (position, velocity, acceleration, yaw).
TYPE_MASK_PVA_YAW = mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
#: ... and the yaw too, when the vehicle's heading is unknown.
TYPE_MASK_PVA = TYPE_MASK_PVA_YAW | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE


@dataclass(frozen=True)
class Command:
    """A MAV_CMD to send as COMMAND_LONG, and the mode the heartbeat shows once it has worked."""

    name: str
    command: int
    params: tuple[float, float, float, float, float, float, float]
    expect_mode: str | None = None

    def __str__(self) -> str:
        return self.name


#: Telemetry every vehicle is asked for (MAV_CMD_SET_MESSAGE_INTERVAL), message id -> rate.
TELEMETRY_RATES_HZ: dict[int, float] = {
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20.0,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.5,
}

#: Most telemetry the ground station takes in, per second, for the whole fleet: beyond it the
#: position streams slow down (never below these floors), so 200 vehicles get 10 Hz positions.
TELEMETRY_BUDGET_HZ = {
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (2000.0, 5.0),
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (400.0, 1.0),
}


def telemetry_rates_hz(fleet_size: int) -> dict[int, float]:
    """``TELEMETRY_RATES_HZ`` within ``TELEMETRY_BUDGET_HZ`` for a fleet of ``fleet_size``."""
    rates = dict(TELEMETRY_RATES_HZ)
    for msg_id, (budget, floor) in TELEMETRY_BUDGET_HZ.items():
        rates[msg_id] = max(floor, min(rates[msg_id], budget / max(1, fleet_size)))
    return rates


#: Streams the flight does not use and switches off (interval -1) on its link, because an
#: autopilot's offboard/companion link sends them fast (PX4: ATTITUDE at tens of Hz) and a
#: 200-vehicle fleet would spend its CPU decoding them. Only this link's streams change.
UNUSED_STREAMS = (mavlink2.MAVLINK_MSG_ID_ATTITUDE, mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)

#: Messages also asked for once (MAV_CMD_REQUEST_MESSAGE) until they arrive: they change rarely.
ONE_SHOT_MESSAGES = (mavlink2.MAVLINK_MSG_ID_HOME_POSITION, mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)


def _cmd(name: str, command: int, *params: float, expect_mode: str | None = None) -> Command:
    p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
    return Command(name, command, p, expect_mode)  # type: ignore[arg-type]


class Autopilot:
    """What every dialect shares; subclasses fill in modes, arming, takeoff, offboard and landing."""

    name = "generic"
    #: The mode in which the vehicle follows SET_POSITION_TARGET_* setpoints.
    offboard_mode = ""
    #: How long setpoints must already be streaming before ``enter_offboard`` is sent.
    offboard_lead_s = 0.0

    # --- modes ------------------------------------------------------------------------------
    def mode_name(self, base_mode: int, custom_mode: int) -> str:
        raise NotImplementedError

    def set_mode(self, mode: str) -> Command:
        raise NotImplementedError

    # --- the flight -------------------------------------------------------------------------
    def before_arm(self) -> list[Command]:
        """Commands that must precede arming (e.g. the mode arming and takeoff happen in)."""
        return []

    def arm(self) -> Command:
        return _cmd("arm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)

    def disarm(self) -> Command:
        return _cmd("disarm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0)

    def takeoff(self, climb_m: float, home_amsl_m: float) -> Command:
        """Take off and climb ``climb_m`` above home (``home_amsl_m``: home's AMSL altitude)."""
        raise NotImplementedError

    def enter_offboard(self) -> Command:
        """Switch to the setpoint-following mode (send after ``offboard_lead_s`` of setpoints)."""
        return self.set_mode(self.offboard_mode)

    def land(self) -> Command:
        raise NotImplementedError

    def hold(self) -> Command | None:
        """The autopilot's own hold, to leave a braked vehicle in when we stop streaming."""
        return None

    def is_offboard(self, mode: str) -> bool:
        return mode == self.offboard_mode

    # --- backstops: geofence and ground-station-loss failsafe (backstops.py) ---------------------
    #: INT32 parameters travel as their bit pattern in PARAM_VALUE/PARAM_SET (PX4,
    #: MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) or cast to float (ArduPilot, C_CAST).
    param_bytewise = False
    #: Parameters read to say what the vehicle does without the ground station (set or not).
    report_params: tuple[str, ...] = ()

    def backstop_params(self, action: str, gcs_timeout_s: float, alt_max_m: float | None) -> dict[str, float]:
        """The parameters that make the vehicle ``action`` ("land" | "rtl") on losing the ground
        station after ``gcs_timeout_s`` and, with ``alt_max_m`` (m above home; None: ``--no-fence``),
        enable the uploaded fence with the same action on a breach."""
        raise NotImplementedError

    def gcs_loss_text(self, p: dict[str, float]) -> str:
        """What the vehicle does when the ground station disappears, from its parameters ``p``."""
        raise NotImplementedError

    def fence_text(self, p: dict[str, float]) -> tuple[bool, str]:
        """(whether the fence acts, what the vehicle does on a breach), from its parameters ``p``."""
        raise NotImplementedError

    def failsafe_delay_s(self, p: dict[str, float]) -> float:
        """Seconds from the ground station's last message to the land/RTL of its failsafe."""
        raise NotImplementedError

    # --- setpoints --------------------------------------------------------------------------
    def setpoint(
        self,
        mav: mavlink2.MAVLink,
        target_system: int,
        target_component: int,
        time_boot_ms: int,
        p_ned,
        v_ned,
        a_ned,
        yaw_rad: float | None,
    ):
        """SET_POSITION_TARGET_LOCAL_NED: position + velocity + acceleration in MAV_FRAME_LOCAL_NED.

        ``p_ned`` is metres from the vehicle's EKF origin (its local NED), ``v_ned``/``a_ned`` m/s,
        m/s^2; ``yaw_rad`` a fixed heading (None: let the autopilot keep its own).
        """
        mask = TYPE_MASK_PVA if yaw_rad is None else TYPE_MASK_PVA_YAW
        return mav.set_position_target_local_ned_encode(
            time_boot_ms & 0xFFFFFFFF,
            target_system,
            target_component,
            mavlink2.MAV_FRAME_LOCAL_NED,
            mask,
            float(p_ned[0]),
            float(p_ned[1]),
            float(p_ned[2]),
            float(v_ned[0]),
            float(v_ned[1]),
            float(v_ned[2]),
            float(a_ned[0]),
            float(a_ned[1]),
            float(a_ned[2]),
            0.0 if yaw_rad is None else float(yaw_rad),
            0.0,
        )

    def __repr__(self) -> str:
        return f"<Autopilot {self.name}>"


class ArduCopter(Autopilot):
    """ArduPilot Copter: GUIDED for setpoints, takeoff altitude relative to home, LAND mode."""

    name = "ArduPilot"
    offboard_mode = "GUIDED"

    def mode_name(self, base_mode: int, custom_mode: int) -> str:
        return _ACM_MODES.get(int(custom_mode), f"MODE{int(custom_mode)}")

    def set_mode(self, mode: str) -> Command:
        try:
            number = _ACM_NUMBERS[mode]
        except KeyError:
            raise ValueError(f"ArduCopter has no mode {mode!r}") from None
        return _cmd(
            f"mode {mode}",
            mavlink2.MAV_CMD_DO_SET_MODE,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            number,
            expect_mode=mode,
        )

    def before_arm(self) -> list[Command]:
        # ArduCopter takes off only in GUIDED (or AUTO): be in GUIDED before arming.
        return [self.set_mode("GUIDED")]

    def takeoff(self, climb_m: float, home_amsl_m: float) -> Command:
        # param7: altitude above home, metres (ArduCopter GUIDED takeoff).
        return _cmd("takeoff", mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, climb_m)

    def enter_offboard(self) -> Command:
        return self.set_mode("GUIDED")  # already GUIDED since before arming; harmless to repeat

    def land(self) -> Command:
        return self.set_mode("LAND")

    def hold(self) -> Command | None:
        return None  # GUIDED keeps flying to the last position target (the brake point) for ever

    # ArduCopter parameters (https://ardupilot.org/copter/docs/parameters.html): FS_GCS_ENABLE
    # 0 off, 1 RTL, 3 SmartRTL or RTL, 4 SmartRTL or land, 5 land; FENCE_TYPE bits 1 max
    # altitude, 2 circle, 4 polygon, 8 min altitude; FENCE_ACTION 0 report only, 1 RTL or land,
    # 2 always land, 3 SmartRTL or RTL, 4 brake or land, 5 SmartRTL or land; FENCE_ALT_MAX m
    # above home; RTL_ALT cm above home.
    report_params = ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX")

    def backstop_params(self, action: str, gcs_timeout_s: float, alt_max_m: float | None) -> dict[str, float]:
        rtl = action == "rtl"
        p = {"FS_GCS_ENABLE": 1.0 if rtl else 5.0, "FS_GCS_TIMEOUT": float(gcs_timeout_s)}
        if alt_max_m is not None:
            p.update(
                FENCE_ENABLE=1.0, FENCE_TYPE=5.0, FENCE_ALT_MAX=round(alt_max_m, 1), FENCE_ACTION=1.0 if rtl else 2.0
            )
            if rtl:  # return below the fence's ceiling, or the climb itself breaches it
                p["RTL_ALT"] = float(max(200, int(100 * (alt_max_m - 1.0))))
        return p

    def gcs_loss_text(self, p: dict[str, float]) -> str:
        how = {1: "RTL", 3: "SmartRTL (else RTL)", 4: "SmartRTL (else LAND)", 5: "LAND", 6: "RTL"}
        enable = int(p.get("FS_GCS_ENABLE", 0))
        if not enable:
            return "nothing: FS_GCS_ENABLE 0, it keeps its last GUIDED target, armed, until the battery runs out"
        return (
            f"keeps its last GUIDED target (a hold), then {how.get(enable, f'action {enable}')} "
            f"{p.get('FS_GCS_TIMEOUT', 5.0):g} s after the last GCS heartbeat (FS_GCS_ENABLE {enable})"
        )

    def fence_text(self, p: dict[str, float]) -> tuple[bool, str]:
        if not int(p.get("FENCE_ENABLE", 0)):
            return False, "no fence: FENCE_ENABLE 0"
        action = int(p.get("FENCE_ACTION", 0))
        how = {0: "reports only", 1: "RTL (else LAND)", 2: "LAND", 3: "SmartRTL or RTL", 4: "BRAKE, then LAND"}
        kinds = int(p.get("FENCE_TYPE", 0))
        parts = [f"max altitude {p.get('FENCE_ALT_MAX', 0):g} m" if kinds & 1 else "", "polygon" if kinds & 4 else ""]
        return (
            action != 0,
            f"{how.get(action, f'SmartRTL or LAND ({action})')} (FENCE_ACTION {action}) on leaving the "
            + (" and ".join(x for x in parts if x) or f"fence (FENCE_TYPE {kinds})"),
        )

    def failsafe_delay_s(self, p: dict[str, float]) -> float:
        return float(p.get("FS_GCS_TIMEOUT", 5.0))


class PX4(Autopilot):
    """PX4 multicopter: AUTO.TAKEOFF to an AMSL altitude, OFFBOARD for setpoints, AUTO.LAND."""

    name = "PX4"
    offboard_mode = "OFFBOARD"
    offboard_lead_s = 1.5

    def mode_name(self, base_mode: int, custom_mode: int) -> str:
        main = (int(custom_mode) >> 16) & 0xFF
        sub = (int(custom_mode) >> 24) & 0xFF
        if main == _PX4_MAIN["AUTO"]:
            return "AUTO." + _PX4_AUTO_SUB_NAMES.get(sub, str(sub))
        return _PX4_MAIN_NAMES.get(main, f"MAIN{main}")

    def set_mode(self, mode: str) -> Command:
        main: int | None
        if mode.startswith("AUTO."):
            main, sub = _PX4_MAIN["AUTO"], _PX4_AUTO_SUB.get(mode[5:])
        else:
            main, sub = _PX4_MAIN.get(mode), 0
        if main is None or sub is None:
            raise ValueError(f"PX4 has no mode {mode!r}")
        return _cmd(
            f"mode {mode}",
            mavlink2.MAV_CMD_DO_SET_MODE,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            main,
            sub,
            expect_mode=mode,
        )

    def takeoff(self, climb_m: float, home_amsl_m: float) -> Command:
        # param7: AMSL altitude; lat/lon/yaw NaN = here, current heading (PX4 MAV_CMD_NAV_TAKEOFF).
        return _cmd(
            "takeoff", mavlink2.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, home_amsl_m + climb_m, expect_mode=None
        )

    def land(self) -> Command:
        # Land where it is: lat/lon NaN. PX4 switches to AUTO.LAND.
        return _cmd("land", mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, 0, expect_mode="AUTO.LAND")

    def hold(self) -> Command | None:
        return self.set_mode("AUTO.LOITER")  # PX4 "Hold"; OFFBOARD would fail-safe once we stop

    # PX4 parameters (https://docs.px4.io/main/en/advanced_config/parameter_reference.html):
    # COM_OF_LOSS_T s without setpoints, then at once (no hold first: PX4 SITL, docs/sitl.md)
    # COM_OBL_RC_ACT (0-2 need RC, else NAV_RCL_ACT's action; 3 return, 4 land, 5 hold); NAV_DLL_ACT
    # COM_DL_LOSS_T s after the last GCS heartbeat, after COM_FAIL_ACT_T s in Hold (1 hold, 2 return,
    # 3 land); GF_ACTION on a breach (2 hold, 3 return, 5 land); GF_MAX_VER_DIST m above home.
    param_bytewise = True
    report_params = (
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "NAV_RCL_ACT",
        "COM_FAIL_ACT_T",
        "NAV_DLL_ACT",
        "COM_DL_LOSS_T",
        "GF_ACTION",
        "GF_MAX_VER_DIST",
    )

    def backstop_params(self, action: str, gcs_timeout_s: float, alt_max_m: float | None) -> dict[str, float]:
        rtl = action == "rtl"
        p = {
            "COM_OF_LOSS_T": 1.0,
            "COM_OBL_RC_ACT": 3.0 if rtl else 4.0,
            "NAV_DLL_ACT": 2.0 if rtl else 3.0,
            "COM_DL_LOSS_T": float(gcs_timeout_s),
        }
        if alt_max_m is not None:
            p.update(GF_ACTION=3.0 if rtl else 5.0, GF_MAX_VER_DIST=round(alt_max_m, 1))
            if rtl:
                p["RTL_RETURN_ALT"] = round(max(2.0, alt_max_m - 1.0), 1)
        return p

    @staticmethod
    def _offboard_loss(p: dict[str, float]) -> tuple[str, str]:
        """What offboard loss does (a verb) and the parameters that say so."""
        obl = int(p.get("COM_OBL_RC_ACT", 0))
        if obl <= 2:  # position/altitude/manual need RC; without it, the RC-loss action
            rcl = int(p.get("NAV_RCL_ACT", 2))
            how = {1: "Hold", 2: "Return", 3: "Land"}.get(rcl, "Hold")
            return how, f"COM_OBL_RC_ACT {obl} without RC: NAV_RCL_ACT {rcl}"
        return {3: "Return", 5: "Hold"}.get(obl, "Land"), f"COM_OBL_RC_ACT {obl}"

    def gcs_loss_text(self, p: dict[str, float]) -> str:
        how, why = self._offboard_loss(p)
        dll = int(p.get("NAV_DLL_ACT", 0))
        dll_how = {0: "", 1: "Hold", 2: "Return", 3: "Land"}.get(dll, f"action {dll}")
        text = f"{how} {p.get('COM_OF_LOSS_T', 1.0):g} s after the last setpoint ({why})"
        if dll_how:
            text += (
                f"; {dll_how} {p.get('COM_DL_LOSS_T', 10.0):g} s after the last GCS heartbeat, after "
                f"{p.get('COM_FAIL_ACT_T', 5.0):g} s in Hold (NAV_DLL_ACT {dll})"
            )
        else:
            text += "; no datalink-loss action (NAV_DLL_ACT 0): a vehicle in Hold stays there"
        return text

    def fence_text(self, p: dict[str, float]) -> tuple[bool, str]:
        action = int(p.get("GF_ACTION", 0))
        how = {0: "nothing", 1: "a warning only", 2: "Hold", 3: "Return", 4: "flight termination", 5: "Land"}
        alt = p.get("GF_MAX_VER_DIST", 0.0)
        where = "the polygon" + (f" or {alt:g} m above home" if alt else "")
        return action >= 2, f"{how.get(action, str(action))} (GF_ACTION {action}) on leaving {where}"

    def failsafe_delay_s(self, p: dict[str, float]) -> float:
        offboard = p.get("COM_OF_LOSS_T", 1.0) if self._offboard_loss(p)[0] != "Hold" else float("inf")
        dll = float("inf")
        if int(p.get("NAV_DLL_ACT", 0)) in (2, 3):
            dll = p.get("COM_DL_LOSS_T", 10.0) + p.get("COM_FAIL_ACT_T", 5.0)
        return float(min(offboard, dll))


_ACM_MODES: dict[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    19: "AVOID_ADSB",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
}
_ACM_NUMBERS = {v: k for k, v in _ACM_MODES.items()}
_PX4_MAIN = {
    "MANUAL": 1,
    "ALTCTL": 2,
    "POSCTL": 3,
    "AUTO": 4,
    "ACRO": 5,
    "OFFBOARD": 6,
    "STABILIZED": 7,
    "RATTITUDE": 8,
}
_PX4_MAIN_NAMES = {v: k for k, v in _PX4_MAIN.items()}
_PX4_AUTO_SUB = {
    "READY": 1,
    "TAKEOFF": 2,
    "LOITER": 3,
    "MISSION": 4,
    "RTL": 5,
    "LAND": 6,
    "RTGS": 7,
    "FOLLOW_TARGET": 8,
    "PRECLAND": 9,
}
_PX4_AUTO_SUB_NAMES = {v: k for k, v in _PX4_AUTO_SUB.items()}


def autopilot_from_heartbeat(heartbeat) -> Autopilot:
    """The dialect for the vehicle that sent ``heartbeat`` (its ``autopilot`` field).

    Raises ``FlightAborted`` for an autopilot we cannot fly (the flight has not started yet, so
    nothing is left without a command).
    """
    kind = int(heartbeat.autopilot)
    if kind == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduCopter()
    if kind == mavlink2.MAV_AUTOPILOT_PX4:
        return PX4()
    names = mavlink2.enums["MAV_AUTOPILOT"]
    label = names[kind].name if kind in names else str(kind)
    raise FlightAborted(
        f"system {heartbeat.get_srcSystem()} reports autopilot {label}: only ArduPilot and PX4 can be flown"
    )


def is_vehicle_heartbeat(heartbeat) -> bool:
    """A flight controller's heartbeat (not a GCS, camera, gimbal or onboard computer)."""
    return int(heartbeat.autopilot) != mavlink2.MAV_AUTOPILOT_INVALID and int(heartbeat.type) not in (
        mavlink2.MAV_TYPE_GCS,
        mavlink2.MAV_TYPE_GIMBAL,
        mavlink2.MAV_TYPE_CAMERA,
        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
    )


def is_armed(base_mode: int) -> bool:
    return bool(int(base_mode) & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)


def yaw_from_heading_cdeg(hdg: int) -> float | None:
    """GLOBAL_POSITION_INT.hdg (centidegrees, 65535 unknown) -> yaw radians (NED) or None."""
    if hdg is None or int(hdg) == 65535:
        return None
    return math.radians(int(hdg) / 100.0)
