"""``gs upload --backend mavsdk``: the same flight phases, flown through MAVSDK (PX4 only).

MAVSDK >= 4.1's native API (``mavsdk.Mavsdk``, ctypes over libcmavsdk). ONE ``Mavsdk`` instance
for the fleet, configured as a ground station, with ``add_any_connection`` per vehicle URL
(``udpin://0.0.0.0:14540+n`` for PX4 SITL and ``gs sim``); systems are matched to plan vehicles
by system id. Per vehicle: ``Telemetry`` (position/velocity NED, global position, heading, armed,
flight mode, landed state, battery, home, health, status text, GPS global origin), ``Action``
(arm, takeoff via MIS_TAKEOFF_ALT, land, hold) and ``Offboard`` (``start`` and
``set_position_velocity_acceleration_ned``: position + velocity + acceleration setpoints, NED).

Everything else is shared with the pymavlink backend: ``flight.fly`` runs the same phases, the
same setpoint clock streams the plan sampled exactly at absolute deadlines, the same watchdog and
abort policy apply. ``MavsdkTransport`` is only the ``transport.Transport``: how vehicles are
found, how telemetry arrives (MAVSDK's callbacks, handed to ``telemetry.Telemetry``), how commands
are sent (``send_command`` maps each ``Command`` onto the matching MAVSDK call and turns its
result into an acknowledgement) and how a setpoint is handed over.

Not available with this backend (MAVSDK owns the sockets): MAVLink signing, ArduPilot vehicles,
and the raw ``/mavlink/<id>/rx|tx`` frames in the recording (decoded positions, fixes and events
are recorded as usual).
"""

from __future__ import annotations

import math
import time
from typing import IO, Any

import numpy as np

from groundstation import clock
from groundstation.errors import FlightAborted, InputError
from groundstation.mavlink.autopilots import PX4, Command
from groundstation.mavlink.flight import fly
from groundstation.mavlink.link import LinkLoop, parse_url
from groundstation.mavlink.options import FlightOptions, VehicleLink
from groundstation.mavlink.recorder_process import Recorder
from groundstation.mavlink.report import FlightReport, StreamStats
from groundstation.mavlink.stream import SetpointStream
from groundstation.mavlink.telemetry import GeoPoint, Telemetry, VehicleState
from groundstation.mavlink.transport import Transport
from groundstation.trajectory import Plan
from groundstation.wire import mavlink2 as M

_MODE_NAMES = {  # mavsdk.telemetry.FlightMode -> the PX4 names autopilots.PX4 uses
    "READY": "AUTO.READY",
    "TAKEOFF": "AUTO.TAKEOFF",
    "HOLD": "AUTO.LOITER",
    "MISSION": "AUTO.MISSION",
    "RETURN_TO_LAUNCH": "AUTO.RTL",
    "LAND": "AUTO.LAND",
    "OFFBOARD": "OFFBOARD",
    "FOLLOW_ME": "AUTO.FOLLOW_TARGET",
    "MANUAL": "MANUAL",
    "ALTCTL": "ALTCTL",
    "POSCTL": "POSCTL",
    "ACRO": "ACRO",
    "STABILIZED": "STABILIZED",
    "RATTITUDE": "RATTITUDE",
    "UNKNOWN": "?",
}


class MavsdkTransport(Transport):
    """The fleet through MAVSDK (see the module docstring)."""

    def __init__(
        self,
        vehicles: list[VehicleState],
        links: list[VehicleLink],
        options: FlightOptions,
        telemetry: Telemetry,
        recorder: Recorder,
        stats: StreamStats,
        signing_key: bytes | None,
    ):
        if signing_key is not None:
            raise InputError("--signing-key is not supported with --backend mavsdk (use --backend pymavlink)")
        from mavsdk import ComponentType, Configuration, LogLevel, Mavsdk, log_subscribe

        self.vehicles = vehicles
        self.telemetry = telemetry
        self.rec = recorder
        self.stats = stats

        def on_log(level: Any, message: str, file: Any, line: Any) -> bool:  # MAVSDK's own log
            if level >= LogLevel.WARN:  # warnings into the recording
                self.rec.event(clock.wall_ns(), "info", None, f"MAVSDK: {message}", level=level.name)
            return True  # nothing on stdout/stderr

        log_subscribe(on_log)
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self._mavsdk: Any = Mavsdk(config)
        self._config = config
        self._plugins: dict[VehicleState, tuple] = {}  # vehicle -> (system, telemetry, action, offboard)
        self._wrong_autopilot: str | None = None
        added = set()
        for v, link in zip(vehicles, links):
            url = parse_url(link.url).mavsdk_url()
            if url not in added:
                result = self._mavsdk.add_any_connection(url)
                if result.name != "SUCCESS":
                    raise FlightAborted(f"{link.vehicle_id}: MAVSDK cannot open {url}: {result.name}")
                added.add(url)
            v.url = url  # where MAVSDK reaches it, in MAVSDK's form (messages name it)
        self.loop = LinkLoop([], lambda *a: None)  # no sockets of ours: deadlines only

    def start(self) -> None:
        """Look for the vehicles' systems every 0.2 s (MAVSDK sends the GCS heartbeat itself)."""
        self.loop.every(0.2, self._discover, name="discover")

    def close(self) -> None:
        mavsdk, self._mavsdk = self._mavsdk, None
        if mavsdk is not None:
            from mavsdk import log_unsubscribe

            mavsdk.destroy()
            log_unsubscribe()

    # --- discovery and telemetry (MAVSDK callback threads) ----------------------------------------
    def _discover(self, deadline: float) -> None:
        missing = {v.system_id: v for v in self.vehicles if v not in self._plugins}
        if not missing or self._mavsdk is None:
            return
        if self._mavsdk.system_count() == len(self._plugins):
            return
        for system in self._mavsdk.get_systems():
            sysid = system.get_system_id()
            v = missing.get(sysid)
            if v is None or not system.has_autopilot():
                system.destroy()
                continue
            self._attach(v, system)

    def _attach(self, v: VehicleState, system: Any) -> None:
        from mavsdk import Autopilot as Kind
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.offboard import Offboard
        from mavsdk.plugins.telemetry import Telemetry as TelemetryPlugin

        kind = system.autopilot_type()
        if kind in (Kind.UNKNOWN, Kind.GENERIC):
            system.destroy()  # its heartbeat has not been seen yet: look again next time
            return
        if kind != Kind.PX4:
            self._wrong_autopilot = (
                f"{v.id} (system {v.system_id}) is {kind.name}: the mavsdk backend flies "
                "PX4 only (use --backend pymavlink)"
            )
        telemetry, action, offboard = TelemetryPlugin(system), Action(system), Offboard(system)
        self._plugins[v] = (system, telemetry, action, offboard)
        v.autopilot = PX4()
        v.component_id = M.MAV_COMP_ID_AUTOPILOT1
        decode = self.telemetry

        def seen() -> None:
            now = time.monotonic()
            v.last_rx = now
            if v.last_heartbeat is None:
                v.last_heartbeat = now

        def on_pv(pv: Any, _: Any) -> None:
            seen()
            p, vel = pv.position, pv.velocity
            decode.position(
                v,
                np.array([p.north_m, p.east_m, p.down_m]),
                np.array([vel.north_m_s, vel.east_m_s, vel.down_m_s]),
                time.monotonic(),
                clock.wall_ns(),
            )

        def on_position(pos: Any, _: Any) -> None:
            seen()
            v.global_position = GeoPoint(pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m)
            self.rec.fix(v.id, clock.wall_ns(), pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m)

        def on_heading(h: Any, _: Any) -> None:
            v.heading_rad = math.radians(h.heading_deg) if math.isfinite(h.heading_deg) else None

        def on_armed(armed: Any, _: Any) -> None:
            seen()
            decode.armed(v, bool(armed), clock.wall_ns())

        def on_mode(mode: Any, _: Any) -> None:
            seen()
            decode.mode(v, _MODE_NAMES.get(mode.name, mode.name), clock.wall_ns())

        def on_landed(state: Any, _: Any) -> None:
            v.landed_state = int(state)  # same numbering as MAV_LANDED_STATE

        def on_battery(b: Any, _: Any) -> None:
            if math.isfinite(b.remaining_percent):
                v.battery_pct = float(b.remaining_percent)
            if math.isfinite(b.voltage_v):
                v.battery_v = float(b.voltage_v)

        def on_home(pos: Any, _: Any) -> None:
            v.home = GeoPoint(pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m)

        def on_health(h: Any, _: Any) -> None:
            v.health = h

        def on_text(st: Any, _: Any) -> None:
            decode.text(v, st.text, clock.wall_ns())

        telemetry.subscribe_position_velocity_ned(on_pv)
        telemetry.subscribe_position(on_position)
        telemetry.subscribe_heading(on_heading)
        telemetry.subscribe_armed(on_armed)
        telemetry.subscribe_flight_mode(on_mode)
        telemetry.subscribe_landed_state(on_landed)
        telemetry.subscribe_battery(on_battery)
        telemetry.subscribe_home(on_home)
        telemetry.subscribe_health(on_health)
        telemetry.subscribe_status_text(on_text)

    def _ask_origin(self, v: VehicleState) -> None:
        plugins = self._plugins.get(v)
        if plugins is None:
            return

        def on_origin(result: Any, origin: Any, _: Any) -> None:
            if result.name == "SUCCESS" and math.isfinite(origin.latitude_deg):
                # rounded as GPS_GLOBAL_ORIGIN carries it (degE7, mm), as the pymavlink backend sees it
                lat_e7 = int(round(origin.latitude_deg * 1e7))
                lon_e7 = int(round(origin.longitude_deg * 1e7))
                alt_mm = int(round(float(origin.altitude_m) * 1e3))
                self.telemetry.origin(v, GeoPoint(lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3), clock.wall_ns())

        plugins[1].get_gps_global_origin_async(on_origin)

    # --- what the phases ask ----------------------------------------------------------------------
    def check_heartbeats(self) -> None:
        if self._wrong_autopilot:
            raise FlightAborted(self._wrong_autopilot)

    def why_silent(self, v: VehicleState) -> str:
        return f"{v.id} (system {v.system_id} on {v.url}, MAVSDK)"

    def request_telemetry(self) -> None:
        def noop(*a: Any) -> None:
            pass

        for v, (_system, telemetry, _action, _offboard) in self._plugins.items():
            telemetry.set_rate_position_velocity_ned_async(20.0, noop)
            telemetry.set_rate_position_async(4.0, noop)
            telemetry.set_rate_battery_async(1.0, noop)
            telemetry.set_rate_landed_state_async(2.0, noop)
            telemetry.set_rate_home_async(0.5, noop)
            if v.ekf_origin is None:
                self._ask_origin(v)

    def readiness(self, v: VehicleState) -> list[str]:
        health = v.health
        if health is None:
            return ["no health report"]
        return [] if health.is_armable else ["not armable (MAVSDK health)"]

    def send_command(self, v: VehicleState, cmd: Command, confirmation: int = 0) -> None:
        """Run ``cmd`` through the matching MAVSDK call; its result becomes ``v.acks[cmd.command]``."""
        plugins = self._plugins.get(v)
        v.acks.pop(cmd.command, None)
        if plugins is None:
            return
        _system, telemetry, action, offboard = plugins

        def answer(result: Any, _: Any = None) -> None:
            ok = result.name == "SUCCESS"
            v.acks[cmd.command] = (M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED, time.monotonic())
            if not ok:
                v.last_text = f"MAVSDK {cmd.name}: {result.name}"

        c = cmd.command
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            (action.arm_async if cmd.params[0] == 1 else action.disarm_async)(answer)
        elif c == M.MAV_CMD_NAV_TAKEOFF:
            home = v.home.alt_m if v.home is not None else 0.0
            climb = float(cmd.params[6]) - home

            def then_take_off(result: Any, _: Any = None) -> None:
                if result.name != "SUCCESS":
                    answer(result)
                else:
                    action.takeoff_async(answer)

            action.set_takeoff_altitude_async(climb, then_take_off)
        elif c == M.MAV_CMD_NAV_LAND:
            action.land_async(answer)
        elif c == M.MAV_CMD_DO_SET_MODE and cmd.expect_mode == "OFFBOARD":
            offboard.start_async(answer)
        elif c == M.MAV_CMD_DO_SET_MODE and cmd.expect_mode == "AUTO.LOITER":
            action.hold_async(answer)
        elif c == M.MAV_CMD_DO_SET_MODE and cmd.expect_mode == "AUTO.LAND":
            action.land_async(answer)
        elif c in (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE):
            pass  # request_telemetry does this through the Telemetry plugin
        else:
            v.acks[c] = (M.MAV_RESULT_UNSUPPORTED, time.monotonic())

    def stream_tick(self, stream: SetpointStream, group: int, deadline: float) -> None:
        """Hand each vehicle of ``group`` its setpoint for ``deadline`` (MAVSDK also repeats it at
        20 Hz). Nothing is prepared ahead: the targets are taken at each deadline."""
        from mavsdk.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw

        first = last = None
        sent = 0
        for v, p, vel, acc in stream.targets(deadline, group):
            plugins = self._plugins.get(v)
            if plugins is None:
                continue
            yaw = math.degrees(v.yaw_rad) if v.yaw_rad is not None else 0.0
            try:
                plugins[3].set_position_velocity_acceleration_ned(
                    PositionNedYaw(float(p[0]), float(p[1]), float(p[2]), yaw),
                    VelocityNedYaw(float(vel[0]), float(vel[1]), float(vel[2]), yaw),
                    AccelerationNed(float(acc[0]), float(acc[1]), float(acc[2])),
                )
            except Exception:  # noqa: BLE001 - counted; the watchdog decides
                self.stats.send_failures += 1
                continue
            last = time.monotonic()
            first = first if first is not None else last
            sent += 1
        stream.count_missed(group, sent > 0)
        if sent:
            stream.record_tick(deadline, first, last, sent)


def fly_mavsdk(
    plan: Plan,
    links: list[VehicleLink],
    options: FlightOptions,
    recorder: Any = None,
    signing_key: bytes | None = None,
    out: IO[str] | None = None,
) -> FlightReport:
    """``flight.fly`` with MAVSDK as the transport."""
    return fly(plan, links, options, recorder=recorder, signing_key=signing_key, out=out, transport=MavsdkTransport)
