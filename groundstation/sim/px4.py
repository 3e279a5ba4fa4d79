"""The PX4 dialect: a PX4 SITL multicopter as a ground station sees it over MAVLink.

What PX4 does differently from ArduPilot, all here: the ports (it sends UDP to 14540+k whether
or not anyone listens), the heartbeat's ``custom_mode`` (main mode << 16 | sub mode << 24),
Commander's mode switches (OFFBOARD only after a setpoint stream, manual modes refused without
RC), arming and disarming rules, takeoff to an AMSL altitude (NaN: ``MIS_TAKEOFF_ALT`` above
home) from any state, setpoints counted in any mode but flown in OFFBOARD with a per-axis
``type_mask``, the offboard-loss and datalink-loss failsafes, automatic disarming, default
streams, and INT32 parameters sent byte-wise. docs/sim.md lists the values and wording.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from groundstation.errors import InputError
from groundstation.sim.firmware import CAPABILITIES, FORCE_MAGIC, Firmware, sw_version
from groundstation.sim.transport import Link, ParserFactory, UdpLink
from groundstation.sim.types import INT32, Behaviour, Command, ParamDef, Setpoint
from groundstation.wire import mavutil

ML = mavutil.mavlink

#: PX4 SITL's offboard/API link: vehicle k sends to UDP 127.0.0.1:(14540+k) (DESIGN.md)
GCS_PORT = 14540

PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_AUTO, PX4_ACRO, PX4_OFFBOARD, PX4_STABILIZED = 1, 2, 3, 4, 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION, PX4_AUTO_RTL, PX4_AUTO_LAND = 1, 2, 3, 4, 5, 6

PX4_MODE_NAMES = {
    (PX4_MANUAL, 0): "MANUAL",
    (PX4_ALTCTL, 0): "ALTCTL",
    (PX4_POSCTL, 0): "POSCTL",
    (PX4_AUTO, PX4_AUTO_READY): "AUTO.READY",
    (PX4_AUTO, PX4_AUTO_TAKEOFF): "AUTO.TAKEOFF",
    (PX4_AUTO, PX4_AUTO_LOITER): "AUTO.LOITER",
    (PX4_AUTO, PX4_AUTO_MISSION): "AUTO.MISSION",
    (PX4_AUTO, PX4_AUTO_RTL): "AUTO.RTL",
    (PX4_AUTO, PX4_AUTO_LAND): "AUTO.LAND",
    (PX4_ACRO, 0): "ACRO",
    (PX4_OFFBOARD, 0): "OFFBOARD",
    (PX4_STABILIZED, 0): "STABILIZED",
}
_PX4_DISPLAY = {
    "MANUAL": "Manual",
    "ALTCTL": "Altitude",
    "POSCTL": "Position",
    "ACRO": "Acro",
    "STABILIZED": "Stabilized",
    "AUTO.MISSION": "Mission",
    "AUTO.READY": "Ready",
    "OFFBOARD": "Offboard",
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


class Px4(Firmware):
    """PX4 (v1.15) Commander, navigator and mavlink module, as far as the link shows them."""

    AUTOPILOT = ML.MAV_AUTOPILOT_PX4
    NAME = "px4"
    PARAM_BYTEWISE = True
    PER_AXIS_TYPE_MASK = True
    UNKNOWN_MESSAGE_RESULT = ML.MAV_RESULT_DENIED
    DENIED_RESULT = ML.MAV_RESULT_TEMPORARILY_REJECTED
    SET_MODE_ACK_COMMAND = ML.MAV_CMD_DO_SET_MODE
    NOT_STREAMED = frozenset({ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT})
    EKF_DELAY_S = 0.0
    STRICT_MISSION_DOWNLOAD = True
    #: setpoints must have streamed this long (at > 2 Hz) before OFFBOARD is accepted
    OFFBOARD_STREAM_S = 1.0
    PARAMS = {
        "MAV_SYS_ID": ParamDef(1, INT32),
        "COM_OF_LOSS_T": ParamDef(1.0),  # s without setpoints before the offboard-loss failsafe
        "COM_OBL_RC_ACT": ParamDef(0, INT32),  # offboard loss: 0-2 (no RC: NAV_RCL_ACT), 3 return, 4 land, 5 hold
        "NAV_RCL_ACT": ParamDef(2, INT32),  # RC loss (COM_OBL_RC_ACT 0-2 too): 1 hold, 2 return, 3 land
        "COM_FAIL_ACT_T": ParamDef(5.0),  # s of hold before a failsafe action (not the offboard-loss fallback)
        "COM_DISARM_PRFLT": ParamDef(10.0),  # s armed on the ground without taking off -> disarm
        "COM_DISARM_LAND": ParamDef(2.0),  # s after touchdown -> disarm
        "COM_DL_LOSS_T": ParamDef(10.0),  # s without GCS heartbeat = datalink lost
        "NAV_DLL_ACT": ParamDef(0, INT32),  # datalink-loss action: 0 off, 1 hold, 2 return, 3 land
        "MIS_TAKEOFF_ALT": ParamDef(2.5),  # m above home when NAV_TAKEOFF param7 is NaN
        "MPC_TKO_SPEED": ParamDef(1.0),  # m/s (PX4 default 1.5; the sim climbs at 1 m/s)
        "MPC_LAND_SPEED": ParamDef(0.7),  # m/s below MPC_LAND_ALT2
        "MPC_LAND_ALT2": ParamDef(5.0),  # m
        "MPC_Z_V_AUTO_DN": ParamDef(1.5),  # m/s descent above MPC_LAND_ALT2
        "RTL_RETURN_ALT": ParamDef(60.0),  # m above home
        "GF_ACTION": ParamDef(2, INT32),  # geofence breach: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land
        "GF_MAX_HOR_DIST": ParamDef(0.0),  # m from home, 0 = no limit
        "GF_MAX_VER_DIST": ParamDef(0.0),  # m above home, 0 = no limit
    }

    @staticmethod
    def open_link(host: str, index: int, parser_factory: ParserFactory, boot: Callable[[], None]) -> Link:
        # PX4 SITL sends from 14580+k, which is also the ground-station port of vehicle k+40 (of
        # this fleet or of another run on the machine): send from a free port instead; a udpin
        # peer replies to wherever the packets come from. It boots at once, listened to or not.
        return UdpLink(host, 0, GCS_PORT + index, parser_factory)

    @staticmethod
    def endpoint_urls(host: str, index: int) -> tuple[str, str]:
        port = GCS_PORT + index
        bind = "0.0.0.0" if host == "127.0.0.1" else host  # DESIGN.md's MAVSDK URL
        return f"udpin:{host}:{port}", f"udpin://{bind}:{port}"

    @classmethod
    def gcs_failsafe_params(cls, timeout_s: float) -> dict[str, float]:
        raise InputError("--gcs-failsafe: only the ardupilot dialect has a GCS failsafe (PX4: --param NAV_DLL_ACT=...)")

    def boot(self, now: float) -> None:
        self.main, self.sub = PX4_AUTO, PX4_AUTO_LOITER  # no RC: Position falls back to Hold
        self.failsafe = None
        self.failsafe_since = 0.0
        self.stream_start: float | None = None
        self.fence_breached: str | None = None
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
            flags |= (
                ML.MAV_MODE_FLAG_AUTO_ENABLED | ML.MAV_MODE_FLAG_GUIDED_ENABLED | ML.MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        elif self.main == PX4_POSCTL:
            flags |= (
                ML.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                | ML.MAV_MODE_FLAG_STABILIZE_ENABLED
                | ML.MAV_MODE_FLAG_GUIDED_ENABLED
            )
        elif self.main == PX4_MANUAL:
            flags |= ML.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        else:
            flags |= ML.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | ML.MAV_MODE_FLAG_STABILIZE_ENABLED
        return flags

    def autopilot_version(self) -> Any:
        caps = CAPABILITIES | ML.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        return ML.MAVLink_autopilot_version_message(
            caps, sw_version(1, 15, 4), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x50583400 + self.v.sysid, [0] * 18
        )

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
        return (
            last is not None
            and self.stream_start is not None
            and now - last <= self.v.param("COM_OF_LOSS_T")
            and last - self.stream_start >= self.OFFBOARD_STREAM_S
        )

    def request_mode(self, main: int, sub: int, now: float) -> int:
        """Switch mode as Commander would; returns the MAV_RESULT."""
        v = self.v
        name = PX4_MODE_NAMES.get((main, sub))
        if name is None:
            return ML.MAV_RESULT_DENIED
        if main == PX4_OFFBOARD and not self.offboard_available(now):
            v.statustext(ML.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
            return ML.MAV_RESULT_TEMPORARILY_REJECTED
        if main in (PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_ACRO, PX4_STABILIZED) or name in (
            "AUTO.MISSION",
            "AUTO.READY",
        ):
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
                # Commander's mode fallback: at once, no COM_FAIL_ACT_T hold (PX4 SITL, docs/sitl.md)
                self.failsafe, self.failsafe_since = "offboard", now
                v.statustext(ML.MAV_SEVERITY_CRITICAL, "Failsafe activated: no offboard signal")
                self._failsafe_action(self._offboard_loss_action(), "no offboard signal")
        elif self.failsafe == "offboard" and v.armed and self.offboard_available(now):
            self.failsafe = None  # the fallback ends with the signal: back to the intended mode
            v.statustext(ML.MAV_SEVERITY_INFO, "Failsafe cleared: offboard signal regained")
            self._enter(PX4_OFFBOARD)
        dll_act = int(v.param("NAV_DLL_ACT"))
        last_hb = v.last_gcs_heartbeat()
        lost = dll_act and v.armed and last_hb is not None and now - last_hb > v.param("COM_DL_LOSS_T")
        hold_s = v.param("COM_FAIL_ACT_T")
        hold_s = hold_s if hold_s > 0.1 else 0.0  # PX4: 0.1 s or less, no hold
        if lost and self.failsafe not in ("datalink_hold", "datalink"):
            # a failsafe proper: Hold for COM_FAIL_ACT_T first (a pilot could take over), then the action
            self.failsafe, self.failsafe_since = "datalink_hold", now
            if hold_s:
                v.statustext(ML.MAV_SEVERITY_CRITICAL, f"Failsafe activated: entering Hold for {hold_s:g} seconds")
                self._enter(PX4_AUTO, PX4_AUTO_LOITER)
        if self.failsafe == "datalink_hold" and now - self.failsafe_since >= hold_s:
            self.failsafe = "datalink"
            self._failsafe_action({1: 5, 2: 3, 3: 4}.get(dll_act, 4), "no connection to the ground station")
        self._geofence()
        if self.failsafe and not v.armed:
            self.failsafe = None

    def _geofence(self) -> None:
        """PX4's navigator geofence: armed and in the air, outside the uploaded inclusion polygon
        or higher than GF_MAX_VER_DIST (or farther than GF_MAX_HOR_DIST) from home; on a new
        breach GF_ACTION: 1 a warning, 2 Hold, 3 Return, 5 Land (4, terminate, is not simulated:
        it lands)."""
        v = self.v
        action = int(v.param("GF_ACTION"))
        if not (action and v.armed and not v.on_ground):
            self.fence_breached = None
            return
        breach = self.fence_breach(v.param("GF_MAX_VER_DIST"), True, True)
        max_hor = v.param("GF_MAX_HOR_DIST")
        if breach is None and max_hor > 0:
            d = v.p_ned[:2] - v.home_ned[:2]
            breach = "distance" if float(np.hypot(d[0], d[1])) > max_hor else None
        if breach is None or breach == self.fence_breached:
            self.fence_breached = breach
            return
        self.fence_breached = breach
        if action == 1:
            v.statustext(ML.MAV_SEVERITY_CRITICAL, f"Geofence violated ({breach})")
            return
        self.failsafe = "geofence"
        self._failsafe_action({2: 5, 3: 3}.get(action, 4), f"geofence violated ({breach})")

    def _offboard_loss_action(self) -> int:
        """COM_OBL_RC_ACT as a ``_failsafe_action`` code; 0-2 (position, altitude, manual) need RC,
        which the sim never has: NAV_RCL_ACT's action instead (1 hold, 2 return, 3 land)."""
        obl = int(self.v.param("COM_OBL_RC_ACT"))
        if obl <= 2:
            return {1: 5, 2: 3, 3: 4}.get(int(self.v.param("NAV_RCL_ACT")), 5)
        return obl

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
