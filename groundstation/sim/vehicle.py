"""One simulated vehicle: its state, its lifecycle (boot, arm, disarm) and how it sends MAVLink.

A ``SimVehicle`` owns row ``row`` of the fleet's ``FleetDynamics`` (its local NED frame, about
its EKF origin). Around it:

- ``guidance.Guidance`` flies its current behaviour (hold, setpoint, takeoff, land, return);
- its dialect (``fw``: ``px4.Px4`` or ``ardupilot.ArduCopter``, chosen by ``dialects``) makes
  every autopilot-specific decision: modes, arming rules, failsafes, parameters, streams;
- ``handlers`` is what it does with each incoming message (``commands`` with each command),
  ``telemetry`` what it says;
- the fleet (``fleet.SimFleet``, seen through ``FleetServices``) schedules its streams,
  moves its bytes and injects link faults.

Frames leave through ``send``, framed by ``framing.pack`` (pymavlink's bytes, faster) with the
vehicle's own sequence number, and signed by pymavlink when the fleet has a signing key.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from groundstation.geo import GeoOrigin
from groundstation.sim.dynamics import FleetDynamics
from groundstation.sim.framing import pack
from groundstation.sim.guidance import Guidance
from groundstation.sim.transport import Link
from groundstation.sim.types import Behaviour, Dialect, FenceUpload, Setpoint
from groundstation.wire import mavutil

ML = mavutil.mavlink

#: MAVLink 2 signing timestamps count 10 us ticks since 2015-01-01 00:00:00 UTC.
SIGNING_EPOCH_UNIX_S = 1420070400


class FleetServices(Protocol):
    """What a vehicle needs from the fleet that drives it (``fleet.SimFleet``)."""

    def now(self) -> float: ...
    def log_event(self, vehicle: SimVehicle, text: str) -> None: ...
    def geodetic(self, row: int) -> tuple[float, float, float]: ...
    def geodetic_to_local_later(
        self, vehicle: SimVehicle, lat: float, lon: float, alt: float, done: Callable[[np.ndarray], None]
    ) -> None: ...
    def reschedule(self, vehicle: SimVehicle, msgid: int) -> None: ...
    def outbound(self, vehicle: SimVehicle, buf: bytes) -> None: ...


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
    """State + lifecycle + sending of one simulated vehicle (see the module docstring)."""

    link: Link  # set by the fleet once its socket is open

    def __init__(
        self,
        *,
        fleet: FleetServices,
        row: int,
        index: int,
        sysid: int,
        vehicle_id: str,
        dyn: FleetDynamics,
        ekf_origin: GeoOrigin,
        home_geodetic: tuple[float, float, float],
        home_ned: np.ndarray,
        firmware_cls: Callable[[SimVehicle], Dialect],
        ekf_delay_s: float,
        params: dict[str, float],
        signing_key: bytes | None,
        now: float,
    ):
        self.fleet = fleet
        self.row = row
        self.index = index
        self.sysid = sysid
        self.compid: int = ML.MAV_COMP_ID_AUTOPILOT1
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
            self.mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_UNIX_S) * 1e5)
        self.fw: Dialect = firmware_cls(self)
        self.guidance = Guidance(dyn, row, self.fw)
        self.params: dict[str, float] = {name: d.default for name, d in self.fw.PARAMS.items()}
        for name, value in params.items():
            if name in self.params:
                self.params[name] = float(value)
        self.intervals: dict[int, float | None] = {}
        self.stream_gen: dict[int, int] = {}
        self.stats = {"rx": 0, "tx": 0, "commands": 0}
        self.first_armed_at: float | None = None
        self.battery = Battery()
        #: the geofence uploaded with the mission protocol (MAV_MISSION_TYPE_FENCE): its
        #: MISSION_ITEM_INT messages, kept across reboots like the parameters; an upload in progress
        self.fence_items: list[Any] = []
        self.fence_upload: FenceUpload | None = None
        self.download_next: int | None = None  # the fence item a download in progress serves next
        #: SYS_STATUS sensor bits that report unhealthy; the barometer fails on arming when set
        self.failed_sensors = 0
        self.baro_fails_on_arm = False
        self.boot(now)

    # ------------------------------------------------------------------ lifecycle and state
    def boot(self, now: float) -> None:
        """Power-on state (also after MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN): parameters, the
        battery and the time of the first arming survive it."""
        self.boot_time = now
        self.ekf_ready_at = now + self.ekf_delay_s
        self.armed = False
        self.dyn.armed[self.row] = False
        self.armed_at: float | None = None
        self.taken_off = False
        self.landed_since: float | None = now
        self.ext_sp: Setpoint | None = None
        self.last_sp_time: float | None = None
        self.gcs_heartbeat_time: dict[int, float] = {}
        self._tick_count = 0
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
        return self.guidance.on_ground

    @property
    def ground_down_m(self) -> float:
        return self.guidance.ground_down_m

    @property
    def height_m(self) -> float:
        """Height above the ground below the vehicle (positive up)."""
        return self.guidance.height_m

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
        if self.baro_fails_on_arm and not self.failed_sensors & ML.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE:
            self.failed_sensors |= ML.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            self.statustext(ML.MAV_SEVERITY_WARNING, "No valid data from Baro 0")
        if self.behaviour is Behaviour.HOLD:
            self.set_behaviour(Behaviour.HOLD)  # re-latch where it stands

    def disarm(self, now: float) -> None:
        self.armed = False
        self.dyn.armed[self.row] = False
        self.armed_at = None
        self.landed_since = now

    # ------------------------------------------------------------------ guidance
    @property
    def behaviour(self) -> Behaviour:
        return self.guidance.behaviour

    def set_behaviour(self, behaviour: Behaviour, **kw: Any) -> None:
        """Switch guidance (``guidance.Guidance.set``); SETPOINT starts from the last accepted setpoint."""
        self.guidance.set(behaviour, self.ext_sp, **kw)

    def accept_setpoint(self, sp: Setpoint) -> None:
        """Make ``sp`` the tracked setpoint (the dialect decides when to call this)."""
        self.ext_sp = sp
        if self.guidance.behaviour is Behaviour.SETPOINT:
            self.guidance.write_setpoint(sp)

    def update(self, now: float, dt: float) -> None:
        """Per physics step: advance the current behaviour, landed bookkeeping, dialect timers."""
        if self.failed_sensors & ML.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE and self.behaviour is Behaviour.TAKEOFF:
            self.set_behaviour(Behaviour.HOLD)  # no height estimate: the take-off does not leave the ground
        self.guidance.step(dt, self.home_ned)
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
            if self.fence_upload is not None:
                self._ask_again(self.fence_upload, now)

    def _ask_again(self, up: FenceUpload, now: float) -> None:
        """The mission protocol's timeouts, vehicle side (as PX4 and ArduPilot): the item expected
        is asked for again every 0.25 s; after 10 tries the upload is given up (MISSION_ACK
        MAV_MISSION_OPERATION_CANCELLED)."""
        if now - up.asked_s < 0.25:
            return
        fence = ML.MAV_MISSION_TYPE_FENCE
        if up.tries >= 10:
            self.fence_upload = None
            self.send(
                ML.MAVLink_mission_ack_message(
                    up.gcs_system, up.gcs_component, ML.MAV_MISSION_OPERATION_CANCELLED, fence
                )
            )
            return
        up.asked_s, up.tries = now, up.tries + 1
        self.send(ML.MAVLink_mission_request_int_message(up.gcs_system, up.gcs_component, len(up.items), fence))

    # ------------------------------------------------------------------ sending
    def can_send(self) -> bool:
        """Someone could hear it: a client is connected (or, for UDP, always) and it is not silenced."""
        return not self.link_down and self.has_peer()

    def send(self, msg: Any) -> None:
        """Frame ``msg`` (a pymavlink message) with the next sequence number and hand it to the fleet."""
        if not self.can_send():
            return
        buf = pack(msg, self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.stats["tx"] += 1
        self.fleet.outbound(self, buf)

    def statustext(self, severity: int, text: str) -> None:
        self.fleet.log_event(self, text)
        self.send(ML.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0))

    def set_interval(self, msgid: int, interval_s: float | None) -> None:
        self.intervals[msgid] = interval_s
        self.stream_gen[msgid] = self.stream_gen.get(msgid, 0) + 1
        self.fleet.reschedule(self, msgid)

    def new_parser(self) -> Any:
        """A MAVLink parser for one incoming connection (signing enforced when a key is set)."""
        parser = ML.MAVLink(None, self.sysid, self.compid)
        parser.robust_parsing = True
        if self.signing_key is not None:
            parser.signing.secret_key = self.signing_key
            parser.signing.timestamp = int((time.time() - SIGNING_EPOCH_UNIX_S) * 1e5)
            parser.signing.allow_unsigned_callback = _reject_unsigned
        return parser


def _reject_unsigned(mav: Any, msgid: int) -> bool:
    return False
