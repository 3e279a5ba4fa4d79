"""The pymavlink transport (the default): our own sockets, one I/O thread, raw MAVLink 2 frames.

One ``link.Link`` per distinct URL (vehicles sharing a URL are told apart by system id), all
served by one ``link.LinkLoop`` thread. Every frame received is recorded raw
(``/mavlink/<id>/rx``) and decoded by ``telemetry.Telemetry``; every frame sent is recorded as
packed and signed (``/mavlink/<id>/tx``). Commands go as COMMAND_LONG; the GCS heartbeat at
1 Hz. Setpoints are SET_POSITION_TARGET_LOCAL_NED (``Autopilot.setpoint``), packed and signed for
a group's next deadline right after the current one is sent, so a deadline costs only the
``sendto`` calls.

Only what passes the receive path's checks (``frame_filter``) reaches the recording's rx topics
and ``Telemetry``: a frame from a system id that is none of the flight's vehicles is refused
here (``unknown_system``), the rest in ``link.Link``. What was refused is counted by reason per
link and for the flight (``StreamStats.rx_rejected``, in the report) and recorded once a second
while it grows, as a ``rejected`` event naming the link (and its vehicle when it serves one).
"""

from __future__ import annotations

import time
from typing import Any

from groundstation import clock
from groundstation.errors import FlightAborted
from groundstation.mavlink.autopilots import (
    ONE_SHOT_MESSAGES,
    UNUSED_STREAMS,
    Command,
    is_vehicle_heartbeat,
    telemetry_rates_hz,
)
from groundstation.mavlink.frame_filter import RxRejects
from groundstation.mavlink.link import Link, LinkLoop, parse_url
from groundstation.mavlink.options import FlightOptions, VehicleLink
from groundstation.mavlink.recorder_process import Recorder
from groundstation.mavlink.report import StreamStats
from groundstation.mavlink.stream import SetpointStream
from groundstation.mavlink.telemetry import Telemetry, VehicleState
from groundstation.mavlink.transport import Transport
from groundstation.wire import mavlink2 as M

#: A packed setpoint ready to go: ``(vehicle, its link, the frame's bytes)``.
_Frame = tuple[VehicleState, Link, bytes]


def _open_vehicle_links(
    links: list[VehicleLink], signing_key: bytes | None, rejects: RxRejects | None = None
) -> dict[str, Link]:
    """One ``Link`` per distinct URL; a vehicle that cannot be reached aborts, naming it."""
    opened: dict[str, Link] = {}
    for i, where in enumerate(links):
        key = str(parse_url(where.url))
        if key in opened:
            continue
        try:
            opened[key] = Link(where.url, signing_key=signing_key, link_id=i, rejects=rejects)
        except ConnectionError as e:
            for link in opened.values():
                link.close()
            raise FlightAborted(f"{where.vehicle_id}: cannot connect: {e}") from None
    return opened


class PymavlinkTransport(Transport):
    """The fleet over our own sockets (see the module docstring)."""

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
        self.vehicles = vehicles
        self.telemetry = telemetry
        self.rec = recorder
        self.stats = stats
        telemetry.rejects = stats.rx_rejected
        self._links = _open_vehicle_links(links, signing_key, stats.rx_rejected)
        self._rejects_recorded: dict[int, int] = {}  # link -> its total when last recorded
        self._link_of: list[Link] = []  # row = vehicle index
        self._by_link_sysid: dict[tuple[int, int], VehicleState] = {}
        self.strangers: dict[tuple[int, int], int] = {}  # (link, sysid) -> heartbeats from unknown systems
        for v, where in zip(vehicles, links):
            link = self._links[str(parse_url(where.url))]
            self._link_of.append(link)
            self._by_link_sysid[(id(link), where.system_id)] = v
        self._boot = time.monotonic()
        self._batches: dict[int, tuple[float, int, list[_Frame]]] = {}  # group -> (deadline, generation, frames)
        self.loop = LinkLoop(list(self._links.values()), self._on_frames, realtime=options.realtime)

    #: The GCS heartbeat at 1 Hz is ours to send (MAVSDK's transport: MAVSDK sends its own).
    sends_heartbeats = True

    def start(self) -> None:
        if self.sends_heartbeats:
            self.loop.every(1.0, self._send_heartbeats, name="heartbeat")
        self.loop.every(1.0, self._record_rejects, name="rejects")
        self.loop.at_exit(lambda: self._record_rejects(0.0))  # what the last second refused

    def close(self) -> None:
        for link in self._links.values():
            link.close()

    def _record_rejects(self, deadline: float) -> None:
        """A ``rejected`` event for each link that refused frames since the last one (1 Hz)."""
        for link in self._links.values():
            r = link.rejects
            total, before = r.total, self._rejects_recorded.get(id(link), 0)
            if total == before:
                continue
            self._rejects_recorded[id(link)] = total
            served = [v for v in self.vehicles if self._link_of[v.index] is link]
            who = served[0].id if len(served) == 1 else None
            self.rec.event(
                clock.wall_ns(),
                "rejected",
                who,
                f"{who or link.url}: {total - before} received frame(s) rejected ({total} so far: {r.describe()})",
                url=link.url,
                new=total - before,
                **r.as_dict(),
            )

    # --- receiving (I/O thread) -------------------------------------------------------------------
    def _on_frames(self, link: Link, frames: list, t_ns: int) -> list[bytes]:
        """Frames of the flight's vehicles recorded and decoded; returns their raw bytes."""
        now = time.monotonic()
        self.stats.rx_frames += len(frames)
        accepted = []
        for msg, raw in frames:
            v = self._vehicle_of(link, msg)
            if v is not None:
                self.rec.mavlink(v.id, "rx", raw, t_ns)
                v.last_rx = now
                accepted.append(raw)
                self._decode(link, v, msg, now, t_ns)
        return accepted

    def _vehicle_of(self, link: Link, msg: Any) -> VehicleState | None:
        """The flight's vehicle that sent ``msg`` on ``link``; None (counted: ``unknown_system``,
        and a vehicle's heartbeat kept for ``why_silent``) for any other system id."""
        v = self._by_link_sysid.get((id(link), msg.get_srcSystem()))
        if v is None:
            link.rejects.count("unknown_system")
            if msg.get_msgId() == M.MAVLINK_MSG_ID_HEARTBEAT and is_vehicle_heartbeat(msg):
                key = (id(link), msg.get_srcSystem())
                self.strangers[key] = self.strangers.get(key, 0) + 1
        return v

    def _decode(self, link: Link, v: VehicleState, msg: Any, now: float, t_ns: int) -> None:
        """``msg`` into ``v``'s state through the telemetry handler of its id, if any."""
        handler = self.telemetry.handlers.get(msg.get_msgId())
        if handler is not None:
            try:
                handler(v, msg, now, t_ns)
            except (ValueError, TypeError, ArithmeticError, KeyError, IndexError, AttributeError):
                link.rejects.count("bad_values")  # a value no handler can read must not stop the I/O thread

    def read_pending(self, v: VehicleState) -> bool:
        link = self._link_of[v.index]
        frames = link.read()
        if frames:
            self._on_frames(link, frames, clock.wall_ns())
        return bool(frames)

    # --- sending ----------------------------------------------------------------------------------
    def _send(self, v: VehicleState, msg: Any) -> bool:
        buf = self._link_of[v.index].send(msg, v.system_id)
        if buf is None:
            return False
        self.rec.mavlink(v.id, "tx", buf, clock.wall_ns())
        return True

    def _send_heartbeats(self, deadline: float) -> None:
        for v in self.vehicles:
            hb = self._link_of[v.index].mav.heartbeat_encode(
                M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
            )
            self._send(v, hb)

    def send_command(self, v: VehicleState, cmd: Command, confirmation: int = 0) -> None:
        def go() -> None:
            v.acks.pop(cmd.command, None)
            msg = self._link_of[v.index].mav.command_long_encode(
                v.system_id, v.component_id, cmd.command, confirmation, *cmd.params
            )
            self._send(v, msg)

        self.loop.call_soon(go)

    def send_message(self, v: VehicleState, build: Any) -> bool:
        """Send ``build(mav)`` (a message of the parameter or mission protocol) to ``v``, from the I/O thread."""

        def go() -> None:
            self._send(v, build(self._link_of[v.index].mav))

        self.loop.call_soon(go)
        return True

    def request_telemetry(self) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for what the flight watches, off for what it does not use,
        MAV_CMD_REQUEST_MESSAGE for what changes rarely."""
        for v in self.vehicles:
            for msg_id, rate in telemetry_rates_hz(len(self.vehicles)).items():
                self.send_command(
                    v, Command("interval", M.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / rate, 0, 0, 0, 0, 0))
                )
            for msg_id in UNUSED_STREAMS:
                self.send_command(v, Command("interval", M.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, -1, 0, 0, 0, 0, 0)))
            for msg_id in ONE_SHOT_MESSAGES:
                self.send_command(v, Command("request", M.MAV_CMD_REQUEST_MESSAGE, (msg_id, 0, 0, 0, 0, 0, 0)))

    # --- streaming (I/O thread) -------------------------------------------------------------------
    def _build_batch(self, stream: SetpointStream, deadline: float, group: int) -> list[_Frame]:
        """The packed (and signed) setpoint frames of ``group`` for ``deadline``."""
        boot_ms = int((deadline - self._boot) * 1000)
        out = []
        for v, p, vel, acc in stream.targets(deadline, group):
            link = self._link_of[v.index]
            out.append(
                (
                    v,
                    link,
                    link.pack(
                        v.dialect.setpoint(link.mav, v.system_id, v.component_id, boot_ms, p, vel, acc, v.yaw_rad)
                    ),
                )
            )
        return out

    def stream_tick(self, stream: SetpointStream, group: int, deadline: float) -> None:
        batch = self._batches.get(group)
        if batch is None or batch[0] != deadline or batch[1] != stream.generation:
            frames = self._build_batch(stream, deadline, group)
        else:
            frames = batch[2]
        stream.count_missed(group, bool(frames))
        if frames:
            first = last = None
            sent = 0
            for v, link, buf in frames:
                if link.send_bytes(buf, v.system_id):
                    last = time.monotonic()
                    first = first if first is not None else last
                    sent += 1
                    self.rec.mavlink(v.id, "tx", buf, clock.wall_ns())
                else:
                    self.stats.send_failures += 1
            stream.record_tick(deadline, first, last, sent)
        nxt = deadline + stream.period_s
        self._batches[group] = (nxt, stream.generation, self._build_batch(stream, nxt, group))

    # --- diagnosis --------------------------------------------------------------------------------
    def why_silent(self, v: VehicleState) -> str:
        link = self._link_of[v.index]
        heard = [sysid for (lid, sysid), n in self.strangers.items() if lid == id(link)]
        extra = []
        if heard:
            extra.append(f"heard system id(s) {', '.join(map(str, sorted(heard)))} there instead")
        if link.rejected:
            extra.append(f"{link.rejected} frame(s) dropped: unsigned or wrongly signed")
        if link.closed:
            extra.append("the connection was closed")
        return f"{v.label()}" + (f" ({'; '.join(extra)})" if extra else "")
