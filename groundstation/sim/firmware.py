"""What every autopilot dialect of the simulator is: the ``Firmware`` base class.

A dialect (``px4.Px4``, ``ardupilot.ArduCopter``; ``dialects.firmware_for`` picks one) is, at
class level, how a vehicle of that autopilot is reached (``open_link``, ``endpoint_urls``: the
DESIGN.md ports) and what it models (``PARAMS``, ``EKF_DELAY_S``); per vehicle, an instance
(``self.v``) is its autopilot: the heartbeat's mode encoding, which commands are accepted in
which state and with which MAV_RESULT and STATUSTEXT, how setpoints are gated, failsafes,
automatic disarming, default streams. It implements ``types.Dialect``, the interface the
autopilot-neutral vehicle uses; this base class holds what both dialects share.

Behaviour follows the real firmware where it is observable on the link; the values and messages
used, and what is simplified, are listed in docs/sim.md. Parameters use the real names and
defaults unless docs/sim.md says otherwise; a ground station can read and set them with the
MAVLink parameter protocol, and ``gs sim --param NAME=VALUE`` overrides them at start.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from groundstation import geo
from groundstation.sim import telemetry
from groundstation.sim.transport import Link, ParserFactory
from groundstation.sim.types import Dialect, ParamDef
from groundstation.wire import mavutil

if TYPE_CHECKING:
    from groundstation.sim.vehicle import SimVehicle

ML = mavutil.mavlink

#: MAV_CMD_COMPONENT_ARM_DISARM param2: force (disarm in air, arm without checks)
FORCE_MAGIC = 21196

#: AUTOPILOT_VERSION capabilities of both dialects (each adds its parameter encoding)
CAPABILITIES = (
    ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | ML.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | ML.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | ML.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | ML.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
)


def sw_version(major: int, minor: int, patch: int) -> int:
    """AUTOPILOT_VERSION.flight_sw_version of an official release."""
    return (major << 24) | (minor << 16) | (patch << 8) | ML.FIRMWARE_VERSION_TYPE_OFFICIAL


class Firmware(Dialect):
    """Base of the dialects: one instance per vehicle (``self.v``).

    A dialect subclasses it and defines what ``types.Dialect`` lists and this class does not
    (the class constants, ``mode_name``, ``base_mode``, ``custom_mode``, ``autopilot_version``,
    ``default_intervals``, ``command``, ``set_mode``, ``on_setpoint``, ``on_takeoff_complete``,
    ``takeoff_speed_mps``, ``land_speed_mps``), and the three class-level methods below.
    """

    AUTOPILOT: int
    NAME: str
    PARAMS: dict[str, ParamDef]
    PARAM_BYTEWISE: bool  # INT32 parameters travel as their bit pattern (PX4) or cast to float (ArduPilot)
    PER_AXIS_TYPE_MASK: bool  # PX4 ignores per axis; ArduPilot ignores a whole group on any of its bits
    LOCAL_FRAMES: frozenset[int] = frozenset(
        {ML.MAV_FRAME_LOCAL_NED, ML.MAV_FRAME_LOCAL_OFFSET_NED, ML.MAV_FRAME_BODY_NED, ML.MAV_FRAME_BODY_OFFSET_NED}
    )
    UNKNOWN_MESSAGE_RESULT: int
    DENIED_RESULT: int
    SET_MODE_ACK_COMMAND: int
    NOT_STREAMED: frozenset[int] = frozenset()
    #: a fence download serves only the next item or the last one again (PX4), or any (ArduPilot)
    STRICT_MISSION_DOWNLOAD: bool = False
    #: s from boot until the position estimate is ready (arming refused before), unless the
    #: fleet is given ``ekf_delay_s``
    EKF_DELAY_S: float

    def __init__(self, vehicle: SimVehicle):
        self.v = vehicle
        self.failsafe: str | None = None

    # how a vehicle is reached (DESIGN.md ports) ------------------------------------
    @staticmethod
    def open_link(host: str, index: int, parser_factory: ParserFactory, boot: Callable[[], None]) -> Link:
        """The socket(s) of vehicle ``index``; ``boot`` boots it (for a dialect that boots on a connection)."""
        raise NotImplementedError

    @staticmethod
    def endpoint_urls(host: str, index: int) -> tuple[str, str]:
        """(pymavlink URL, MAVSDK URL) a ground station reaches vehicle ``index`` with."""
        raise NotImplementedError

    @classmethod
    def gcs_failsafe_params(cls, timeout_s: float) -> dict[str, float]:
        """The parameters ``gs sim --gcs-failsafe S`` sets (0 disables the failsafe)."""
        raise NotImplementedError

    # hooks with defaults ---------------------------------------------------------------
    def boot(self, now: float) -> None: ...
    def tick(self, now: float) -> None: ...
    def on_touchdown(self, now: float) -> None: ...
    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> None: ...

    def streams(self) -> frozenset[int]:
        return telemetry.STREAMS - self.NOT_STREAMED

    def system_status(self) -> int:
        if self.failsafe:
            return ML.MAV_STATE_CRITICAL
        return ML.MAV_STATE_ACTIVE if self.v.armed else ML.MAV_STATE_STANDBY

    # helpers of both dialects -------------------------------------------------------------
    def target_down_for_altitude_amsl(self, alt_m: float) -> float:
        """Local NED down of the point at ``alt_m`` directly above the vehicle (WGS-84 exact)."""
        lat, lon, _ = self.v.fleet.geodetic(self.v.row)
        return float(geo.geodetic_to_ned(lat, lon, alt_m, self.v.ekf_origin)[2])

    def fence_breach(self, alt_max_m: float, polygon: bool, altitude: bool) -> str | None:
        """Which part of the uploaded fence the vehicle is outside now, or None.

        ``altitude``: higher than ``alt_max_m`` above home (0: no altitude limit). ``polygon``:
        outside an inclusion polygon (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION items, param1 =
        the polygon's vertex count; https://mavlink.io/en/services/geofence.html). Exclusion
        polygons and circles are stored and sent back but not enforced (docs/sim.md).
        """
        v = self.v
        lat, lon, alt = v.fleet.geodetic(v.row)
        if altitude and alt_max_m > 0 and alt - v.home_geodetic[2] > alt_max_m:
            return "altitude"
        if polygon:
            for poly in inclusion_polygons(v.fence_items):
                if not point_in_polygon(lat, lon, poly):
                    return "polygon"
        return None

    def auto_disarm(self, now: float, delay_s: float, text: str) -> bool:
        """Disarm (saying ``text``) once armed on the ground for ``delay_s`` (0: never); True if it did."""
        v = self.v
        if v.armed and v.on_ground and v.landed_since is not None and delay_s > 0 and now - v.landed_since >= delay_s:
            v.disarm(now)
            v.statustext(ML.MAV_SEVERITY_INFO, text)
            return True
        return False


def inclusion_polygons(items: list) -> list[list[tuple[float, float]]]:
    """The inclusion polygons of a fence's MISSION_ITEM_INT items, as (lat, lon) degrees."""
    out: list[list[tuple[float, float]]] = []
    current: list[tuple[float, float]] = []
    for it in items:
        if it.command != ML.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION:
            current = []
            continue
        current.append((it.x / 1e7, it.y / 1e7))
        if len(current) == max(3, int(round(it.param1))):
            out.append(current)
            current = []
    return out


def point_in_polygon(lat: float, lon: float, poly: list[tuple[float, float]]) -> bool:
    """Even-odd rule in (lat, lon) degrees: exact enough for a fence a few hundred metres wide."""
    inside = False
    j = len(poly) - 1
    for i in range(len(poly)):
        (yi, xi), (yj, xj) = poly[i], poly[j]
        if (yi > lat) != (yj > lat) and lon < (xj - xi) * (lat - yi) / (yj - yi) + xi:
            inside = not inside
        j = i
    return inside
