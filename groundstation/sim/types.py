"""The vocabulary the simulator's modules share: behaviours, commands, setpoints, parameters,
the dialect interface and the fleet's counters.

The vehicle (``vehicle.py``, ``guidance.py``, ``handlers.py``, ``commands.py``) is
autopilot-neutral; everything PX4 and ArduPilot do differently lives in one module per dialect
(``px4.py``, ``ardupilot.py``). The two meet here: ``Dialect`` is the whole interface a vehicle
uses of its dialect, and the dialects program against the concrete ``SimVehicle``. So the vehicle
never imports a dialect and no module of the package imports one that imports it back (before,
the vehicle and the dialects imported each other).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol

import numpy as np

from groundstation.wire import mavutil

REAL32 = mavutil.mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavutil.mavlink.MAV_PARAM_TYPE_INT32


class Behaviour(Enum):
    """The autopilot-neutral things a vehicle can be doing (``guidance.py`` flies them)."""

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


@dataclass(frozen=True)
class ParamDef:
    """A firmware parameter the sim models: its default and its MAV_PARAM_TYPE."""

    default: float
    type: int = REAL32


class Dialect(Protocol):
    """What a vehicle asks of its autopilot dialect (``px4.Px4``, ``ardupilot.ArduCopter``).

    One instance per vehicle. ``firmware.Firmware`` implements the parts both dialects share.
    """

    # identity and wire conventions
    AUTOPILOT: int  # MAV_AUTOPILOT_*
    NAME: str  # "px4" | "ardupilot"
    PARAMS: dict[str, ParamDef]  # the parameters it models, in PARAM_VALUE index order
    PARAM_BYTEWISE: bool  # INT32 parameters travel as their bit pattern (PX4) or cast to float (ArduPilot)
    PER_AXIS_TYPE_MASK: bool  # PX4 ignores per axis; ArduPilot ignores a whole group on any of its bits
    LOCAL_FRAMES: frozenset[int]  # SET_POSITION_TARGET_LOCAL_NED frames it accepts
    UNKNOWN_MESSAGE_RESULT: int  # MAV_RESULT for a message interval / request of an unknown message
    DENIED_RESULT: int  # MAV_RESULT for a command refused in this state (e.g. a reboot while armed)
    SET_MODE_ACK_COMMAND: int  # the command id a SET_MODE message is acknowledged with
    STRICT_MISSION_DOWNLOAD: bool  # a download serves only the next item or the last again (PX4)
    failsafe: str | None  # the failsafe it is in, if any

    # heartbeat and telemetry
    @property
    def mode_name(self) -> str: ...
    def base_mode(self) -> int: ...
    def custom_mode(self) -> int: ...
    def system_status(self) -> int: ...
    def autopilot_version(self) -> Any: ...  # an AUTOPILOT_VERSION message
    def default_intervals(self) -> dict[int, float | None]: ...
    def streams(self) -> frozenset[int]: ...

    # what the vehicle hears
    def command(self, cmd: Command, now: float) -> int | None: ...  # None: not a command it knows
    def set_mode(self, base_mode: int, custom_mode: int, now: float) -> int: ...
    def on_setpoint(self, sp: Setpoint, now: float) -> None: ...
    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> None: ...

    # lifecycle, timers, guidance events
    def boot(self, now: float) -> None: ...
    def tick(self, now: float) -> None: ...  # every 5th physics step
    def on_touchdown(self, now: float) -> None: ...
    def on_takeoff_complete(self, target_ned: np.ndarray) -> None: ...
    def takeoff_speed_mps(self) -> float: ...
    def land_speed_mps(self, height_m: float) -> float: ...


@dataclass
class FenceUpload:
    """A fence upload in progress (the mission protocol, vehicle side): what the ground station
    announced (MISSION_COUNT), what has arrived, and when the next item was last asked for."""

    count: int
    gcs_system: int
    gcs_component: int
    items: list[Any]
    asked_s: float
    tries: int = 1


@dataclass
class FleetStats:
    """What the fleet's loop did (``SimFleet.stats``); the fault injector counts what it dropped."""

    ticks: int = 0
    late_ticks: int = 0  # physics steps run more than one step late
    resyncs: int = 0  # times the loop fell > 0.25 s behind and skipped ahead
    packets_out: int = 0
    packets_dropped_out: int = 0
    messages_in: int = 0
    messages_dropped_in: int = 0
    bad_messages_in: int = 0  # bad CRC, bad or missing signature, garbage
    loop_cpu_s: float = 0.0
    wall_s: float = 0.0
    longest_pass_s: float = 0.0  # longest single pass of the loop (how long it held the GIL at most)


@dataclass(frozen=True)
class SimEndpoint:
    """Where a ground station reaches one simulated vehicle."""

    vehicle_id: str
    sysid: int
    url: str  # pymavlink: "udpin:127.0.0.1:14540" / "tcp:127.0.0.1:5760"
    mavsdk_url: str  # MAVSDK: "udpin://0.0.0.0:14540" / "tcpout://127.0.0.1:5760"


@dataclass(frozen=True)
class VehicleState:
    """Ground truth of one simulated vehicle (mission ENU frame), for tests and `gs demo`."""

    vehicle_id: str
    sysid: int
    mode: str
    armed: bool
    landed_state: int
    behaviour: str
    position_enu_m: np.ndarray
    velocity_enu_mps: np.ndarray
    position_ned_m: np.ndarray  # in the vehicle's own local frame (what LOCAL_POSITION_NED says)
    battery_remaining: float
    link_down: bool
