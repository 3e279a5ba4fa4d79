"""``gs upload --backend mavsdk``: the same flight phases, flown through MAVSDK (PX4 only).

MAVSDK >= 4.1's native API (``mavsdk.Mavsdk``, ctypes over libcmavsdk). ONE ``Mavsdk`` instance
for the fleet, configured as a ground station, on a ``raw://`` connection: MAVSDK does not open
sockets; the vehicles' links are ours (``link.Link``, the pymavlink transport's, one per URL:
``udpin:127.0.0.1:14540+n`` for PX4 SITL and ``gs sim``). Systems are matched to plan vehicles
by system id. Per vehicle: ``Telemetry`` (position/velocity NED, global position, heading, armed,
flight mode, landed state, battery, home, health, status text, GPS global origin), ``Action``
(arm, takeoff via MIS_TAKEOFF_ALT, land, hold) and ``Offboard`` (``start`` and
``set_position_velocity_acceleration_ned``: position + velocity + acceleration setpoints, NED).

The bytes, both ways:

- received: a frame passes our receive path first (``frame_filter``: garbage, bad CRC, strangers
  and second senders are refused and counted, as with pymavlink), is recorded raw
  (``/mavlink/<id>/rx``) and is handed to MAVSDK (``pass_received_raw_bytes``); what MAVSDK's
  plugins do not decode for us (parameters, the mission protocol: ``backstops.py``) is decoded by
  ``telemetry.Telemetry`` as with pymavlink;
- sent: MAVSDK hands every frame it sends to ``_on_mavsdk_bytes``
  (``subscribe_raw_bytes_to_be_sent``); it goes to the vehicle its ``target_system`` names (to
  every vehicle when it names none, or 0: MAVSDK's heartbeat) and is recorded raw
  (``/mavlink/<id>/tx``). Frames MAVSDK sends from the I/O thread (the setpoints) leave at once;
  from its own threads, through ``LinkLoop.call_soon``.

So the recording holds every frame, and the backstops (fence, failsafe parameters) are set
through our links exactly as with pymavlink, from system 255; MAVSDK itself is system 245.
Everything else is shared with the pymavlink backend: ``flight.fly`` runs the same phases, the
same setpoint clock streams the plan sampled exactly at absolute deadlines, the same watchdog and
abort policy apply. Not available with this backend: MAVLink signing (MAVSDK's frames are
unsigned) and ArduPilot vehicles.
"""

from __future__ import annotations

import math
import re
import struct
import threading
import time
from typing import IO, Any

import numpy as np

from groundstation import clock
from groundstation.errors import FlightAborted, InputError
from groundstation.mavlink.autopilots import PX4, Command
from groundstation.mavlink.flight import fly
from groundstation.mavlink.link import Link
from groundstation.mavlink.options import FlightOptions, VehicleLink
from groundstation.mavlink.pymavlink_backend import PymavlinkTransport
from groundstation.mavlink.recorder_process import Recorder
from groundstation.mavlink.report import FlightReport, StreamStats
from groundstation.mavlink.stream import SetpointStream
from groundstation.mavlink.telemetry import GeoPoint, Telemetry, VehicleState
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

#: What MAVSDK's plugins decode into the vehicle state (``_attach``); our handlers would do it twice.
_DECODED_BY_MAVSDK = frozenset(
    {
        M.MAVLINK_MSG_ID_HEARTBEAT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        M.MAVLINK_MSG_ID_BATTERY_STATUS,
        M.MAVLINK_MSG_ID_HOME_POSITION,
        M.MAVLINK_MSG_ID_STATUSTEXT,
        M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
        M.MAVLINK_MSG_ID_COMMAND_ACK,  # MAVSDK's Action and Offboard results are the acks
    }
)

_TARGET_OFFSETS: dict[int, int | None] = {}


def target_system(frame: bytes) -> int | None:
    """The ``target_system`` field of a MAVLink 1 or 2 frame; None when its message has none or
    the frame is not one. MAVLink 2 drops trailing zero bytes of a payload, so a field past the
    payload's end is 0 (a broadcast)."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        msg_id, payload = frame[7] | frame[8] << 8 | frame[9] << 16, frame[10 : 10 + frame[1]]
    elif len(frame) >= 6 and frame[0] == 0xFE:
        msg_id, payload = frame[5], frame[6 : 6 + frame[1]]
    else:
        return None
    if msg_id not in _TARGET_OFFSETS:
        _TARGET_OFFSETS[msg_id] = _target_offset(msg_id)
    offset = _TARGET_OFFSETS[msg_id]
    if offset is None:
        return None
    return payload[offset] if offset < len(payload) else 0


def _target_offset(msg_id: int) -> int | None:
    """Byte offset of ``target_system`` in the wire-ordered payload of message ``msg_id``."""
    cls = M.mavlink_map.get(msg_id)
    if cls is None or "target_system" not in cls.ordered_fieldnames:
        return None
    tokens = re.findall(r"\d*[a-zA-Z?]", cls.unpacker.format.lstrip("<"))  # one per field, wire order
    k = cls.ordered_fieldnames.index("target_system")
    return struct.calcsize("<" + "".join(tokens[:k]))


class MavsdkTransport(PymavlinkTransport):
    """The fleet through MAVSDK over our sockets (see the module docstring): the pymavlink
    transport's links and receive path, MAVSDK's plugins above them."""

    touches_params = ("MIS_TAKEOFF_ALT",)  # Action.takeoff climbs to it: ours is put back after landing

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
        super().__init__(vehicles, links, options, telemetry, recorder, stats, None)
        from mavsdk import ComponentType, Configuration, LogLevel, Mavsdk, log_subscribe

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
        self._by_sysid = {v.system_id: v for v in vehicles}  # where a frame MAVSDK sends goes
        result = self._mavsdk.add_any_connection("raw://")
        if result.name != "SUCCESS":
            self.close()
            raise FlightAborted(f"MAVSDK cannot open its raw connection: {result.name}")
        self._mavsdk.subscribe_raw_bytes_to_be_sent(self._on_mavsdk_bytes)

    sends_heartbeats = False  # MAVSDK sends the GCS heartbeat itself (through ``_on_mavsdk_bytes``)

    def start(self) -> None:
        """The pymavlink transport's jobs, and a look for the vehicles' systems every 0.2 s."""
        super().start()
        self.loop.every(0.2, self._discover, name="discover")

    def close(self) -> None:
        mavsdk, self._mavsdk = self._mavsdk, None
        if mavsdk is not None:
            from mavsdk import log_unsubscribe

            mavsdk.destroy()
            log_unsubscribe()
        super().close()

    # --- the bytes (module docstring) ---------------------------------------------------------
    def _on_frames(self, link: Link, frames: list, t_ns: int) -> list[bytes]:
        """Received frames that passed the receive path: recorded and decoded as with pymavlink
        (``_decode`` leaves out what MAVSDK decodes), then handed to MAVSDK (I/O thread)."""
        accepted = super()._on_frames(link, frames, t_ns)
        mavsdk = self._mavsdk
        if accepted and mavsdk is not None:
            mavsdk.pass_received_raw_bytes(b"".join(accepted))
        return accepted

    def _decode(self, link: Link, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        if msg.get_msgId() not in _DECODED_BY_MAVSDK:
            super()._decode(link, v, msg, now, t_ns)

    def _on_mavsdk_bytes(self, frame: bytes) -> None:
        """A frame MAVSDK sends (any thread): to its target vehicle, or to all, and recorded."""
        target = target_system(frame)
        if threading.get_ident() == self.loop.ident:
            self._route(frame, target)
        else:
            self.loop.call_soon(lambda: self._route(frame, target))

    def _route(self, frame: bytes, target: int | None) -> None:
        t_ns = clock.wall_ns()
        if target:  # a setpoint or command: one vehicle, found by system id (no scan of the fleet)
            v = self._by_sysid.get(target)
            vehicles = [v] if v is not None else []
        else:
            vehicles = self.vehicles
        for v in vehicles:
            if self._link_of[v.index].send_bytes(frame, v.system_id):
                self.rec.mavlink(v.id, "tx", frame, t_ns)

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
