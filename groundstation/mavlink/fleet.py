"""Flying a plan: preflight, synchronised start, streaming, abort policy — ``fly`` reads as the flight.

``fly(plan, vehicles, options)`` is the whole flight in one function: connect, wait for heartbeats
(learning each vehicle's ``Autopilot`` dialect from it), ask for telemetry, wait until every
vehicle has a usable position and is ready to arm, run the preflight checks, arm and take off,
wait until every vehicle is at its start, start everyone together a few seconds ahead, stream the
plan, hold or land at the goals, report. Every ``FlightAborted`` (a silent vehicle, one that strays
from its setpoint, Ctrl-C/SIGTERM, a failed step) runs one abort policy: every vehicle brakes to a
hold at its current position, then the others land (or hold), and the reason names the vehicle.

Streaming (DESIGN.md, frames): setpoints are the plan sampled exactly at each deadline's plan
time and converted from the mission's ENU into each vehicle's own local NED exactly once, at the
MAVLink edge (``setpoints.py``). Recording runs off the critical path (``recorder_process.py``);
the status table is ``status_view.py``.

Threads: one ``LinkLoop`` thread does all I/O for the fleet (receive, GCS heartbeat at 1 Hz,
setpoints at ``rate_hz`` on absolute deadlines, the watchdog); the flight thread (the caller)
runs the steps, sends commands through the loop and shows status.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from groundstation.wire import mavlink2  # noqa: E402

from groundstation.errors import FlightAborted, InputError  # noqa: E402
from groundstation.mavlink.autopilots import (  # noqa: E402
    ONE_SHOT_MESSAGES, UNUSED_STREAMS, Autopilot, Command, autopilot_from_heartbeat,
    is_armed, is_vehicle_heartbeat, telemetry_rates_hz, yaw_from_heading_cdeg)
from groundstation.mavlink.link import Link, LinkLoop, parse_url  # noqa: E402
from groundstation.mavlink.recorder_process import RecorderProcess, _NullRecorder, _QueuedRecorder  # noqa: E402
from groundstation.mavlink.setpoints import FleetSampler, FrameTransform  # noqa: E402
from groundstation.mavlink.status_view import StatusView, battery_text  # noqa: E402
from groundstation.trajectory import Plan  # noqa: E402

M = mavlink2

# =============================================================================================
# Options and connections
# =============================================================================================


@dataclass
class FlightOptions:
    """Everything ``gs upload`` can set; units in the names."""

    rate_hz: float = 20.0
    on_finish: str = "land"  # "hold" | "land"
    abort: str = "land"  # "hold" | "land": what the others do after braking
    link_timeout_s: float = 1.5
    max_tracking_error_m: float = 1.5
    heartbeat_timeout_s: float = 10.0
    ready_timeout_s: float = 90.0
    takeoff_timeout_s: float = 60.0
    land_timeout_s: float = 60.0
    ground_tolerance_m: float = 1.0  # preflight: horizontal distance from below the plan start
    start_tolerance_m: float = 0.3  # in the air: distance from the plan start before the start
    start_lead_s: float = 3.0  # the common start time is this far ahead
    settle_s: float = 1.0  # hold at the goals this long before measuring the goal error
    min_battery_pct: float = 20.0
    dry_run: bool = False
    #: Decoded positions (and WGS-84 fixes) in the recording, per vehicle (the raw frames are
    #: all recorded): this rate, but at most ``position_record_budget_hz`` for the whole fleet
    #: (a decoded position is three JSON messages, ~70 us to write: 100 vehicles get 2.5 Hz).
    position_record_hz: float = 10.0
    position_record_budget_hz: float = 250.0
    status: str = "auto"  # "auto" | "live" | "lines" | "off"
    realtime: bool = False  # the I/O thread at a real-time priority (Linux, CAP_SYS_NICE)


@dataclass(frozen=True)
class VehicleLink:
    """Where to reach one plan vehicle: a connection URL and the system id it answers with."""

    vehicle_id: str
    url: str
    system_id: int


def px4_default_url(instance: int, host: str = "127.0.0.1") -> str:
    """PX4 SITL (and ``gs sim --autopilot px4``): instance i sends to UDP 14540 + i."""
    return f"udpin:{host}:{14540 + instance}"


def ardupilot_default_url(instance: int, host: str = "127.0.0.1") -> str:
    """ArduPilot SITL (and ``gs sim --autopilot ardupilot``): instance i serves TCP 5760 + 10 i."""
    return f"tcp:{host}:{5760 + 10 * instance}"


def _tcp_listening(url: str, timeout_s: float = 0.2) -> bool:
    import socket

    ep = parse_url(url)
    try:
        with socket.create_connection((ep.host, ep.port), timeout=timeout_s):
            return True
    except OSError:
        return False


def resolve_links(plan: Plan, connect: dict[str, str] | None = None,
                  system_ids: dict[str, int] | None = None, autopilot_ports: str = "auto",
                  instance_base: int = 0, host: str = "127.0.0.1") -> list[VehicleLink]:
    """Each plan vehicle's URL and system id.

    URL: ``connect[id]`` (``--connect ID=URL``), else the mission vehicle's ``connection``, else
    the loopback default for instance ``instance_base + i`` on ``host`` (``--host``): PX4's
    ``udpin:HOST:14540+n`` or ArduPilot's ``tcp:HOST:5760+10n``; with ``autopilot_ports="auto"`` the ArduPilot TCP port
    is used when something listens on it, else the PX4 UDP port. System id: ``system_ids[id]``,
    else ``n + 1`` (both SITLs' convention).
    """
    connect = dict(connect or {})
    system_ids = dict(system_ids or {})
    unknown = sorted((set(connect) | set(system_ids)) - set(plan.ids))
    if unknown:
        raise InputError(f"--connect/--sysid: no vehicle {unknown[0]!r} in the plan "
                         f"(vehicles: {', '.join(plan.ids)})")
    if autopilot_ports not in ("auto", "px4", "ardupilot"):
        raise InputError(f"--autopilot-ports: expected auto, px4 or ardupilot, got {autopilot_ports!r}")
    mission_vehicles = {v.id: v for v in getattr(plan.mission, "vehicles", ())}
    out = []
    for i, vid in enumerate(plan.ids):
        n = instance_base + i
        url = connect.get(vid) or getattr(mission_vehicles.get(vid), "connection", None)
        if not url:
            px4_url, ardupilot_url = px4_default_url(n, host), ardupilot_default_url(n, host)
            if autopilot_ports == "px4":
                url = px4_url
            elif autopilot_ports == "ardupilot":
                url = ardupilot_url
            else:
                url = ardupilot_url if _tcp_listening(ardupilot_url) else px4_url
        parse_url(url)  # validate now: exit 2 with the URL named
        sysid = int(system_ids.get(vid, n + 1))
        if not 1 <= sysid <= 254:
            raise InputError(f"--sysid {vid}={sysid}: a system id is 1..254")
        out.append(VehicleLink(vid, url, sysid))
    pairs = [(l.url, l.system_id) for l in out]
    for j, pair in enumerate(pairs):
        if pairs.index(pair) != j:
            raise InputError(f"vehicles {out[pairs.index(pair)].vehicle_id} and {out[j].vehicle_id} "
                             f"both use system id {pair[1]} on {pair[0]}")
    return out


# =============================================================================================
# The fleet's view of one vehicle
# =============================================================================================


@dataclass
class GeoPoint:
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(eq=False)
class VehicleState:
    """One plan vehicle: how to reach it, what it last told us, what we are streaming to it."""

    index: int
    id: str
    link: Link
    system_id: int
    url: str
    component_id: int = 1
    autopilot: Autopilot | None = None
    # telemetry (written by the I/O thread)
    last_rx: float | None = None  # monotonic s of the last frame from this vehicle
    last_heartbeat: float | None = None
    base_mode: int = 0
    custom_mode: int = 0
    mode: str = "?"
    armed: bool = False
    system_status: int = 0
    landed_state: int | None = None
    position_ned: np.ndarray | None = None
    velocity_ned: np.ndarray | None = None
    position_t: float | None = None  # monotonic s
    position_enu: np.ndarray | None = None  # mission frame
    velocity_enu: np.ndarray | None = None
    global_position: GeoPoint | None = None
    heading_rad: float | None = None
    ekf_origin: GeoPoint | None = None
    home: GeoPoint | None = None
    battery_pct: float | None = None
    battery_v: float | None = None
    sensors_present: int = 0
    sensors_health: int = 0
    sys_status_seen: bool = False
    last_text: str = ""
    acks: dict = field(default_factory=dict)  # command id -> (result, monotonic s)
    transform: FrameTransform | None = None
    # what the fleet does with it
    stream: str | None = None  # None | "plan" | "hold"
    hold_ned: np.ndarray | None = None
    yaw_rad: float | None = None
    lost: bool = False
    land_sent: bool = False
    # flown statistics (plan phase)
    err_max_m: float = 0.0
    err_sum_sq: float = 0.0
    err_n: int = 0
    closest_m: float = math.inf
    closest_to: str | None = None
    goal_error_m: float | None = None
    next_record_t: float = 0.0
    next_fix_t: float = 0.0

    @property
    def landed(self) -> bool:
        if self.landed_state is not None and self.landed_state != M.MAV_LANDED_STATE_UNDEFINED:
            return self.landed_state == M.MAV_LANDED_STATE_ON_GROUND or not self.armed
        return not self.armed

    def label(self) -> str:
        return f"{self.id} (system {self.system_id} on {self.url})"


@dataclass
class Check:
    vehicle_id: str | None
    name: str
    ok: bool
    detail: str

    def __post_init__(self) -> None:
        self.ok = bool(self.ok)

    def __str__(self) -> str:
        who = f"{self.vehicle_id}: " if self.vehicle_id else ""
        return f"{'ok  ' if self.ok else 'FAIL'} {who}{self.name}: {self.detail}"


@dataclass
class VehicleReport:
    id: str
    system_id: int
    autopilot: str
    goal_error_m: float | None
    max_tracking_error_m: float | None
    rms_tracking_error_m: float | None
    closest_approach_m: float | None
    closest_to: str | None
    final_mode: str
    landed: bool


@dataclass
class StreamStats:
    ticks: int = 0
    missed: int = 0
    setpoints_sent: int = 0
    send_failures: int = 0
    deadlines_s: list = field(default_factory=list)  # each streamed tick's deadline (monotonic s)
    sent_per_tick: list = field(default_factory=list)  # setpoints sent at that deadline
    first_error_s: list = field(default_factory=list)  # first send of a tick - its deadline
    last_error_s: list = field(default_factory=list)  # last send of a tick - its deadline
    rx_frames: int = 0

    def percentile_ms(self, which: str, q: float) -> float | None:
        data = self.first_error_s if which == "first" else self.last_error_s
        return float(np.percentile(np.asarray(data) * 1e3, q)) if data else None


@dataclass
class FlightReport:
    mission: str
    vehicles: list[VehicleReport]
    checks: list[Check]
    aborted: str | None
    dry_run: bool
    stream: StreamStats
    duration_s: float
    radius_m: float

    def to_json(self) -> dict:
        def num(x):
            return None if x is None or not math.isfinite(x) else round(float(x), 4)

        return {
            "mission": self.mission, "dry_run": self.dry_run, "aborted": self.aborted,
            "radius_m": self.radius_m,
            "checks": [{"vehicle_id": c.vehicle_id, "name": c.name, "ok": c.ok, "detail": c.detail}
                       for c in self.checks],
            "vehicles": [{"id": v.id, "system_id": v.system_id, "autopilot": v.autopilot,
                          "goal_error_m": num(v.goal_error_m),
                          "max_tracking_error_m": num(v.max_tracking_error_m),
                          "rms_tracking_error_m": num(v.rms_tracking_error_m),
                          "closest_approach_m": num(v.closest_approach_m), "closest_to": v.closest_to,
                          "final_mode": v.final_mode, "landed": bool(v.landed)} for v in self.vehicles],
            "stream": {"ticks": self.stream.ticks, "missed_deadlines": self.stream.missed,
                       "setpoints_sent": self.stream.setpoints_sent,
                       "send_failures": self.stream.send_failures,
                       "send_error_p50_ms": self.stream.percentile_ms("last", 50),
                       "send_error_p99_ms": self.stream.percentile_ms("last", 99)},
            "duration_s": round(self.duration_s, 3),
        }

    def format(self) -> str:
        def f(x, unit="m"):
            return "-" if x is None or not math.isfinite(x) else f"{x:.3f} {unit}"

        lines = []
        if self.dry_run:
            lines.append(f"dry run of {self.mission}: preflight checks")
            lines += [f"  {c}" for c in self.checks]
            return "\n".join(lines)
        head = f"{'vehicle':<10} {'sys':>4} {'autopilot':<9} {'goal error':>11} {'max track':>11} " \
               f"{'rms track':>11} {'closest':>10}  {'to':<8} {'final'}"
        lines.append(f"flight {self.mission}: " + (f"ABORTED: {self.aborted}" if self.aborted else "completed"))
        lines.append(head)
        for v in self.vehicles:
            lines.append(f"{v.id:<10} {v.system_id:>4} {v.autopilot:<9} {f(v.goal_error_m):>11} "
                         f"{f(v.max_tracking_error_m):>11} {f(v.rms_tracking_error_m):>11} "
                         f"{f(v.closest_approach_m):>10}  {v.closest_to or '-':<8} "
                         f"{v.final_mode}{' landed' if v.landed else ''}")
        s = self.stream
        p50, p99 = s.percentile_ms("last", 50), s.percentile_ms("last", 99)
        lines.append(f"streamed {s.setpoints_sent} setpoints in {s.ticks} ticks, {s.missed} deadlines "
                     f"missed, send error p50 {p50 or 0:.2f} ms p99 {p99 or 0:.2f} ms; R = {self.radius_m} m")
        return "\n".join(lines)


def _open_vehicle_links(links: list[VehicleLink], signing_key: bytes | None) -> dict[str, Link]:
    """One ``Link`` per distinct URL; a vehicle that cannot be reached aborts, naming it."""
    opened: dict[str, Link] = {}
    for i, l in enumerate(links):
        key = str(parse_url(l.url))
        if key in opened:
            continue
        try:
            opened[key] = Link(l.url, signing_key=signing_key, link_id=i)
        except ConnectionError as e:
            for link in opened.values():
                link.close()
            raise FlightAborted(f"{l.vehicle_id}: cannot connect: {e}") from None
    return opened


# =============================================================================================
# The fleet: state, I/O callbacks, and the flight steps
# =============================================================================================


class Fleet:
    """All vehicles of one flight, the I/O loop serving them and the steps ``fly`` calls."""

    def __init__(self, plan: Plan, links: list[VehicleLink], options: FlightOptions,
                 recorder=None, signing_key: bytes | None = None, out=None):
        if len(links) != len(plan.ids):
            raise InputError("one connection per plan vehicle is needed")
        self.plan = plan
        self.mission = plan.mission
        self.opt = options
        if recorder is None:
            self.rec = _NullRecorder()
        elif isinstance(recorder, RecorderProcess):
            self.rec = recorder  # already non-blocking: records are shipped to its process
        else:
            self.rec = _QueuedRecorder(recorder, self._next_deadline)
        self.out = out if out is not None else sys.stderr
        self.sampler = FleetSampler(plan)
        self.radius_m = float(getattr(self.mission, "radius_m", 0.0))
        self.vscale = float(getattr(self.mission, "vertical_scale", 1.0) or 1.0)
        self.origin = getattr(self.mission, "origin", None)
        self.signing = signing_key is not None
        self.vehicles: list[VehicleState] = []
        self._by_link_sysid: dict[tuple[int, int], VehicleState] = {}
        self.strangers: dict[tuple[int, int], int] = {}  # (link, sysid) -> heartbeats from unknown systems
        self.loop = self._open_transport(links, signing_key)
        for v in self.vehicles:
            if self.origin is None:
                v.transform = FrameTransform.swap()
        self.stats = StreamStats()
        n = len(self.vehicles)
        self._pos_enu = np.full((n, 3), np.nan)  # latest estimates, row = vehicle index
        self._vel_enu = np.zeros((n, 3))
        self._pos_t = np.zeros(n)
        self._record_period_s = 1.0 / min(options.position_record_hz,
                                          options.position_record_budget_hz / max(1, len(self.vehicles)))
        self.checks: list[Check] = []
        self.t0: float | None = None  # monotonic s of plan time 0
        self.plan_end: float | None = None
        self.watch_links = False
        self.watch_tracking = False
        self.abort_reason: str | None = None
        self.abort_event = threading.Event()
        self._mono_to_wall_ns = time.time_ns() - time.monotonic_ns()
        self._generation = 0
        self._boot = time.monotonic()
        self._stream_jobs: list = []
        self._groups: list[list[VehicleState]] = []
        self._status = StatusView(self, options.status, self.out)
        self._started = time.monotonic()

    # --- transport (pymavlink: our own sockets; see mavsdk_backend for the other) --------------
    def _open_transport(self, links: list[VehicleLink], signing_key: bytes | None) -> LinkLoop:
        """Open one ``Link`` per distinct URL, make the vehicles, return the I/O loop serving them."""
        self._links = _open_vehicle_links(links, signing_key)
        for i, l in enumerate(links):
            link = self._links[str(parse_url(l.url))]
            v = VehicleState(i, l.vehicle_id, link, l.system_id, l.url)
            self.vehicles.append(v)
            self._by_link_sysid[(id(link), l.system_id)] = v
        return LinkLoop(list(self._links.values()), self._on_frames, realtime=self.opt.realtime)

    def _next_deadline(self) -> float | None:
        """The I/O loop's next deadline (monotonic s), read from any thread."""
        loop = getattr(self, "loop", None)
        return loop.next_deadline() if loop is not None else None

    # --- lifecycle ----------------------------------------------------------------------------
    #: Vehicles per send group. A big fleet's setpoints go out in groups spread evenly over the
    #: period, each group on its own absolute deadline and sampled exactly at it, so that no
    #: setpoint waits behind 199 others (one sendto costs ~10 us).
    SEND_GROUP = 20

    def start(self) -> None:
        self.loop.start()
        if self.opt.realtime:
            self.loop.call_and_wait(lambda: None)  # the thread has tried by now
            if self.loop.realtime_error:
                self._status.say(f"--realtime: not available ({self.loop.realtime_error}); normal priority")
        self.loop.every(1.0, self._send_heartbeats, name="heartbeat")
        self.loop.every(0.1, self._watchdog, name="watchdog")
        period = 1.0 / self.opt.rate_hz
        n = len(self.vehicles)
        count = max(1, math.ceil(n / self.SEND_GROUP))
        size = math.ceil(n / count)
        self._groups = [self.vehicles[g * size:(g + 1) * size] for g in range(count)]
        self._group_rows = [np.array([v.index for v in grp]) for grp in self._groups]
        self._batches: dict[int, tuple] = {}
        self._seen_missed: dict[int, int] = {}
        t_first = time.monotonic() + 0.01
        self.group_grid = [(t_first + g * period / count, period, len(grp)) for g, grp in enumerate(self._groups)]
        self._stream_jobs = [
            self.loop.every(period, (lambda g: lambda deadline: self._stream_tick(g, deadline))(g),
                            start_s=t_first + g * period / count, name=f"stream{g}")
            for g in range(count)]
        self.loop.every(period, self._fleet_tick, start_s=t_first + period / 2, name="fleet")

    def close(self) -> None:
        self._status.close()
        self.loop.stop()
        for link in getattr(self, "_links", {}).values():
            link.close()
        if isinstance(self.rec, _QueuedRecorder):
            self.rec.close()

    def wall_ns(self, mono_s: float) -> int:
        return int(mono_s * 1e9) + self._mono_to_wall_ns

    def event(self, kind: str, vehicle: VehicleState | None, message: str, **data) -> None:
        self.rec.event(time.time_ns(), kind, vehicle.id if vehicle else None, message, **data)
        if kind in ("abort", "error"):
            self._status.say(f"{kind}: {message}")

    # --- receiving (I/O thread) ---------------------------------------------------------------
    def _on_frames(self, link: Link, frames: list, t_ns: int) -> None:
        now = time.monotonic()
        self.stats.rx_frames += len(frames)
        for msg, raw in frames:
            v = self._by_link_sysid.get((id(link), msg.get_srcSystem()))
            if v is None:
                if msg.get_msgId() == M.MAVLINK_MSG_ID_HEARTBEAT and is_vehicle_heartbeat(msg):
                    key = (id(link), msg.get_srcSystem())
                    self.strangers[key] = self.strangers.get(key, 0) + 1
                continue
            self.rec.mavlink(v.id, "rx", raw, t_ns)
            v.last_rx = now
            handler = _HANDLERS.get(msg.get_msgId())
            if handler is not None:
                handler(self, v, msg, now, t_ns)

    def _on_heartbeat(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        if not is_vehicle_heartbeat(msg):
            return
        if v.autopilot is None:
            v.autopilot = autopilot_from_heartbeat(msg)
            v.component_id = msg.get_srcComponent()
        v.last_heartbeat = now
        mode = v.autopilot.mode_name(msg.base_mode, msg.custom_mode)
        armed = is_armed(msg.base_mode)
        if mode != v.mode and v.mode != "?":
            self.rec.event(t_ns, "mode", v.id, f"{v.id}: mode {v.mode} -> {mode}", mode=mode)
        if armed != v.armed and v.mode != "?":
            self.rec.event(t_ns, "arm" if armed else "disarm", v.id, f"{v.id}: {'armed' if armed else 'disarmed'}")
        v.mode, v.armed = mode, armed
        v.base_mode, v.custom_mode, v.system_status = msg.base_mode, msg.custom_mode, msg.system_status

    def _on_local_position(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        self.update_position(v, np.array([msg.x, msg.y, msg.z]), np.array([msg.vx, msg.vy, msg.vz]), now, t_ns)

    def update_position(self, v: VehicleState, p_ned: np.ndarray, v_ned: np.ndarray, now: float,
                        t_ns: int) -> None:
        """A new local position estimate of ``v``: mission frame, tracking error, recording."""
        v.position_ned = p_ned
        v.velocity_ned = v_ned
        v.position_t = now
        if v.transform is None:
            return
        p = v.transform.to_enu(v.position_ned)
        v.position_enu = p
        v.velocity_enu = v.transform.vector_to_enu(v.velocity_ned)
        i = v.index
        self._pos_enu[i], self._vel_enu[i], self._pos_t[i] = p, v.velocity_enu, now
        sp = None
        if v.stream == "plan" and self.t0 is not None:
            t = now - self.t0
            sp = self.sampler.position(i, t)
            if self.watch_tracking and -0.0 <= t:
                err = math.dist(p, sp)
                v.err_max_m = max(v.err_max_m, err)
                v.err_sum_sq += err * err
                v.err_n += 1
                if err > self.opt.max_tracking_error_m:
                    self._abort(f"{v.id} strayed {err:.2f} m from its setpoint (more than "
                                f"--max-tracking-error {self.opt.max_tracking_error_m} m)", v)
        elif v.stream == "hold" and v.hold_ned is not None:
            sp = v.transform.to_enu(v.hold_ned)
        if now >= v.next_record_t:
            v.next_record_t = now + self._record_period_s
            self.rec.position(v.id, t_ns, p, v.velocity_enu, sp)

    def _on_global_position(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        v.global_position = GeoPoint(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
        v.heading_rad = yaw_from_heading_cdeg(msg.hdg)
        if now >= v.next_fix_t:
            v.next_fix_t = now + self._record_period_s
            self.rec.fix(v.id, t_ns, v.global_position.lat_deg, v.global_position.lon_deg, v.global_position.alt_m)

    def _on_origin(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        origin = GeoPoint(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        if v.ekf_origin != origin:
            v.ekf_origin = origin
            if self.origin is not None:
                v.transform = FrameTransform.between(self.origin, origin)
            self.rec.event(t_ns, "info", v.id, f"{v.id}: EKF origin {origin.lat_deg:.7f}, "
                           f"{origin.lon_deg:.7f}, {origin.alt_m:.2f} m", lat_deg=origin.lat_deg,
                           lon_deg=origin.lon_deg, alt_m=origin.alt_m)

    def _on_home(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        v.home = GeoPoint(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)

    def _on_sys_status(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        v.sys_status_seen = True
        v.sensors_present = msg.onboard_control_sensors_present
        v.sensors_health = msg.onboard_control_sensors_health
        if msg.battery_remaining >= 0:
            v.battery_pct = float(msg.battery_remaining)
        if msg.voltage_battery not in (0, 65535):
            v.battery_v = msg.voltage_battery / 1000.0

    def _on_battery(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        if msg.battery_remaining >= 0:
            v.battery_pct = float(msg.battery_remaining)
        cells = [c for c in msg.voltages if c not in (65535, 0)]
        if cells:
            v.battery_v = sum(cells) / 1000.0

    def _on_extended_state(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        v.landed_state = msg.landed_state

    def _on_ack(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        v.acks[msg.command] = (msg.result, now)

    def _on_text(self, v: VehicleState, msg, now: float, t_ns: int) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("utf-8", "replace")
        v.last_text = text
        self.rec.event(t_ns, "info", v.id, f"{v.id}: {text}", severity=int(msg.severity))

    # --- sending (I/O thread) -----------------------------------------------------------------
    def _send(self, v: VehicleState, msg) -> bool:
        buf = v.link.send(msg, v.system_id)
        if buf is None:
            return False
        self.rec.mavlink(v.id, "tx", buf, time.time_ns())
        return True

    def _send_heartbeats(self, deadline: float) -> None:
        for v in self.vehicles:
            hb = v.link.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                             M.MAV_STATE_ACTIVE)
            self._send(v, hb)

    def targets(self, deadline: float, group: int = 0) -> list[tuple[VehicleState, np.ndarray, np.ndarray, np.ndarray]]:
        """What each streamed vehicle of send group ``group`` should be doing at ``deadline``, in
        its own local NED: ``(vehicle, p, v, a)`` — the plan sampled exactly at plan time
        ``deadline - t0`` (its start point before the start), or its hold point at rest."""
        vehicles = self._groups[group]
        if not any(v.stream is not None for v in vehicles):
            return []
        t_plan = deadline - self.t0 if self.t0 is not None else -1.0
        p_all, v_all, a_all = self.sampler.sample(t_plan, self._group_rows[group])
        out = []
        zero = np.zeros(3)
        for j, v in enumerate(vehicles):
            if v.stream is None or v.autopilot is None or v.transform is None:
                continue
            if v.stream == "hold":
                out.append((v, v.hold_ned, zero, zero))
            else:
                tf = v.transform
                out.append((v, tf.to_ned(p_all[j]), tf.vector_to_ned(v_all[j]), tf.vector_to_ned(a_all[j])))
        return out

    def _build_batch(self, deadline: float, group: int) -> list:
        """The packed (and signed) setpoint frames of ``group`` for ``deadline``."""
        boot_ms = int((deadline - self._boot) * 1000)
        return [(v, v.link.pack(v.autopilot.setpoint(v.link.mav, v.system_id, v.component_id, boot_ms,
                                                     p, vel, acc, v.yaw_rad)))
                for v, p, vel, acc in self.targets(deadline, group)]

    def _count_missed(self, group: int, streaming: bool) -> None:
        """Deadlines this group's job skipped since last time; they count only while streaming."""
        job = self._stream_jobs[group] if group < len(self._stream_jobs) else None
        if job is None:
            return
        new = job.missed - self._seen_missed.get(group, 0)
        self._seen_missed[group] = job.missed
        if streaming:
            self.stats.missed += new

    def _stream_tick(self, group: int, deadline: float) -> None:
        batch = self._batches.get(group)
        if batch is None or batch[0] != deadline or batch[1] != self._generation:
            frames = self._build_batch(deadline, group)
        else:
            frames = batch[2]
        self._count_missed(group, bool(frames))
        if frames:
            first = last = None
            sent = 0
            for v, buf in frames:
                if v.link.send_bytes(buf, v.system_id):
                    last = time.monotonic()
                    first = first if first is not None else last
                    sent += 1
                    self.rec.mavlink(v.id, "tx", buf, time.time_ns())
                else:
                    self.stats.send_failures += 1
            self._record_tick(deadline, first, last, sent)
        nxt = deadline + 1.0 / self.opt.rate_hz
        self._batches[group] = (nxt, self._generation, self._build_batch(nxt, group))

    def _record_tick(self, deadline: float, first: float | None, last: float | None, sent: int) -> None:
        st = self.stats
        st.setpoints_sent += sent
        st.ticks += 1
        if first is not None:
            st.deadlines_s.append(deadline)
            st.sent_per_tick.append(sent)
            st.first_error_s.append(first - deadline)
            st.last_error_s.append(last - deadline)

    def _fleet_tick(self, deadline: float) -> None:
        """Once a period, between the groups' deadlines: the closest approach."""
        if self.watch_tracking:
            self._closest_approach()

    def _restream(self) -> None:
        """Setpoint targets changed: rebuild the precomputed frames (I/O thread)."""
        self._generation += 1
        self._batches = {}

    def _closest_approach(self) -> None:
        """Every vehicle's nearest neighbour now (mission metric), kept if it is the closest yet."""
        if len(self.vehicles) < 2:
            return
        # everyone at the same instant: each estimate moved on by its velocity since it arrived
        p = self._pos_enu + self._vel_enu * (time.monotonic() - self._pos_t)[:, None]
        for v in self.vehicles:
            if v.lost:
                p[v.index] = np.nan
        d = p[:, None, :] - p[None, :, :]
        d[..., 2] /= self.vscale
        dist = np.sqrt(np.einsum("ijk,ijk->ij", d, d))
        np.fill_diagonal(dist, np.inf)
        dist[np.isnan(dist)] = np.inf
        j = np.argmin(dist, axis=1)
        best = dist[np.arange(len(j)), j]
        for i in np.flatnonzero(best < np.array([v.closest_m for v in self.vehicles])):
            v = self.vehicles[i]
            v.closest_m, v.closest_to = float(best[i]), self.vehicles[j[i]].id

    def _watchdog(self, deadline: float) -> None:
        if not self.watch_links:
            return
        now = time.monotonic()
        for v in self.vehicles:
            if v.lost or v.last_rx is None:
                continue
            silent = now - v.last_rx
            if silent > self.opt.link_timeout_s and v.link is not None:
                # the socket is the truth: if frames are waiting, this loop is behind, not the vehicle
                frames = v.link.read()
                if frames:
                    self._on_frames(v.link, frames, time.time_ns())
                    silent = time.monotonic() - v.last_rx
            if silent > self.opt.link_timeout_s:
                v.lost = True
                self.rec.event(time.time_ns(), "error", v.id,
                               f"{v.id}: link lost (silent for {silent:.1f} s)", silent_s=silent)
                self._abort(f"{v.id} went silent for {silent:.1f} s (more than --link-timeout "
                            f"{self.opt.link_timeout_s} s)", v)

    def _abort(self, reason: str, culprit: VehicleState | None = None) -> None:
        """Brake everyone to a hold at their current position (I/O thread). Idempotent."""
        if self.abort_reason is not None:
            return
        self.abort_reason = reason
        self.watch_tracking = False
        for v in self.vehicles:
            if v.stream is not None or (v.armed and not v.landed and not v.land_sent):
                if v.position_ned is not None:
                    v.hold_ned = v.position_ned.copy()
                    v.stream = "hold"
        self._restream()
        self.rec.event(time.time_ns(), "abort", culprit.id if culprit else None, reason)
        self.abort_event.set()

    # --- commands (flight thread) -------------------------------------------------------------
    def send_command(self, v: VehicleState, cmd: Command, confirmation: int = 0) -> None:
        def go():
            v.acks.pop(cmd.command, None)
            msg = v.link.mav.command_long_encode(v.system_id, v.component_id, cmd.command,
                                                 confirmation, *cmd.params)
            self._send(v, msg)
        self.loop.call_soon(go)

    def call(self, fn) -> None:
        """Run ``fn`` in the I/O thread (changes to what is streamed go through here)."""
        try:
            self.loop.call_and_wait(fn, timeout_s=10.0)
        except TimeoutError:
            raise FlightAborted("the ground station's I/O thread stopped answering (overloaded?)") from None

    def run_commands(self, sequences: dict[VehicleState, list[Command]], timeout_s: float,
                     what: str, retry_s: float = 0.7) -> None:
        """Walk each vehicle through its own list of commands, concurrently, until all succeeded.

        A command succeeds when acknowledged ACCEPTED (or IN_PROGRESS) and, where it names one,
        the heartbeat shows the expected mode (arming: the armed flag). It is re-sent every
        ``retry_s`` until then; a vehicle that has not finished after ``timeout_s`` aborts the
        flight with the command, the last result and the vehicle's last STATUSTEXT.
        """
        state = {v: [0, -math.inf, 0, None] for v, cmds in sequences.items() if cmds}  # step, sent_at, tries, result
        deadline = time.monotonic() + timeout_s
        while state:
            now = time.monotonic()
            for v in list(state):
                st = state[v]
                cmd = sequences[v][st[0]]
                ack = v.acks.get(cmd.command)
                accepted = ack is not None and ack[1] >= st[1] and ack[0] in (
                    M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS)
                if ack is not None and ack[1] >= st[1]:
                    st[3] = ack[0]
                # done when acknowledged and confirmed, or when telemetry shows it happened even
                # though the ack was lost (a re-sent takeoff may be refused as "already flying")
                done = (accepted and _confirmed(v, cmd)) or _observed(v, cmd)
                if done:
                    st[0] += 1
                    st[1], st[2] = -math.inf, 0
                    self.event(_event_kind(cmd), v, f"{v.id}: {cmd.name}")
                    if st[0] == len(sequences[v]):
                        del state[v]
                        continue
                    cmd = sequences[v][st[0]]
                if now - st[1] >= retry_s:
                    self.send_command(v, cmd, confirmation=min(st[2], 255))
                    st[1], st[2] = now, st[2] + 1
            if not state:
                return
            if now > deadline:
                v, st = next(iter(state.items()))
                cmd = sequences[v][st[0]]
                result = _result_name(st[3])
                text = f"; it said {v.last_text!r}" if v.last_text else ""
                others = [u.id for u in state if u is not v]
                also = f"; also stuck: {', '.join(others[:5])}{' ...' if len(others) > 5 else ''}" if others else ""
                raise FlightAborted(f"{v.id}: {what}: '{cmd.name}' did not succeed within {timeout_s:.0f} s "
                                    f"(last result {result}, mode {v.mode}{', armed' if v.armed else ''}){text}{also}")
            self.pause(0.05)

    def pause(self, seconds: float) -> None:
        """Sleep in the flight thread, keeping the status fresh and noticing aborts."""
        end = time.monotonic() + seconds
        while True:
            self.loop.check()
            if self.abort_reason is not None and not getattr(self, "_aborting", False):
                raise FlightAborted(self.abort_reason)
            self._status.update()
            left = end - time.monotonic()
            if left <= 0:
                return
            if self.abort_event.is_set():
                time.sleep(min(left, 0.05))
            else:
                self.abort_event.wait(min(left, 0.05))

    def wait_until(self, cond, timeout_s: float, what: str, pending) -> None:
        """Wait until ``cond()``; on timeout abort naming ``pending()`` (vehicles not there yet)."""
        deadline = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > deadline:
                raise FlightAborted(f"{what}: timed out after {timeout_s:.0f} s: {pending()}")
            self.pause(0.05)

    # --- the flight steps ---------------------------------------------------------------------
    def wait_for_heartbeats(self) -> None:
        """Step 1: a heartbeat from every vehicle; its autopilot picks the dialect."""
        self._status.say(f"waiting for heartbeats from {len(self.vehicles)} vehicle(s)")

        def missing():
            return [v for v in self.vehicles if v.last_heartbeat is None]

        try:
            self.wait_until(lambda: not missing(), self.opt.heartbeat_timeout_s, "heartbeats",
                            lambda: "; ".join(self._why_silent(v) for v in missing()))
        except FlightAborted as e:
            raise FlightAborted(f"no heartbeat from {', '.join(v.id for v in missing())}: {e}") from None
        for v in self.vehicles:
            self.event("info", v, f"{v.id}: {v.autopilot.name} system {v.system_id} "
                       f"component {v.component_id} on {v.url}", autopilot=v.autopilot.name)
        self.watch_links = True

    def _why_silent(self, v: VehicleState) -> str:
        heard = [sysid for (lid, sysid), n in self.strangers.items() if lid == id(v.link)]
        extra = []
        if heard:
            extra.append(f"heard system id(s) {', '.join(map(str, sorted(heard)))} there instead")
        if v.link.rejected:
            extra.append(f"{v.link.rejected} frame(s) dropped: unsigned or wrongly signed")
        if v.link.closed:
            extra.append("the connection was closed")
        return f"{v.label()}" + (f" ({'; '.join(extra)})" if extra else "")

    def request_telemetry(self) -> None:
        """Step 2a: MAV_CMD_SET_MESSAGE_INTERVAL for what the flight watches."""
        for v in self.vehicles:
            for msg_id, rate in telemetry_rates_hz(len(self.vehicles)).items():
                self.send_command(v, Command("interval", M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                             (msg_id, 1e6 / rate, 0, 0, 0, 0, 0)))
            for msg_id in UNUSED_STREAMS:
                self.send_command(v, Command("interval", M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                             (msg_id, -1, 0, 0, 0, 0, 0)))
            for msg_id in ONE_SHOT_MESSAGES:
                self.send_command(v, Command("request", M.MAV_CMD_REQUEST_MESSAGE,
                                             (msg_id, 0, 0, 0, 0, 0, 0)))

    def readiness(self, v: VehicleState) -> list[str]:
        """What keeps ``v`` from being ready to arm (empty: ready)."""
        now = time.monotonic()
        problems = []
        if v.position_t is None or now - v.position_t > 1.0:
            problems.append("no position estimate (LOCAL_POSITION_NED)")
        if self.origin is not None and v.ekf_origin is None:
            problems.append("EKF origin unknown (GPS_GLOBAL_ORIGIN)")
        if v.battery_pct is None and v.battery_v is None:
            problems.append("battery not reported")
        if v.global_position is None:
            problems.append("no global position (GLOBAL_POSITION_INT)")
        if v.landed_state is None:
            # the takeoff is confirmed by it when its ack is lost: a re-sent takeoff is refused
            # once the vehicle is climbing (a lost interval request left one vehicle without it,
            # and its takeoff "failed" for 60 s under 20 % packet loss)
            problems.append("landed state not reported (EXTENDED_SYS_STATE)")
        prearm = M.MAV_SYS_STATUS_PREARM_CHECK
        if v.sys_status_seen and (v.sensors_present & prearm) and not (v.sensors_health & prearm):
            problems.append("pre-arm checks failing" + (f" ({v.last_text})" if v.last_text else ""))
        return problems

    def wait_until_ready(self) -> None:
        """Step 2b: every vehicle has a usable position estimate and is ready to arm."""
        self._status.say("waiting for position estimates and pre-arm checks")
        last_request = last_say = time.monotonic()
        deadline = time.monotonic() + self.opt.ready_timeout_s
        while True:
            waiting = {v: self.readiness(v) for v in self.vehicles}
            waiting = {v: p for v, p in waiting.items() if p}
            if not waiting:
                return
            if time.monotonic() > deadline:
                raise FlightAborted("not ready after {:.0f} s: {}".format(
                    self.opt.ready_timeout_s,
                    "; ".join(f"{v.id}: {', '.join(p)}" for v, p in waiting.items())))
            if time.monotonic() - last_request > 3.0:  # SITLs take a while; ask again
                last_request = time.monotonic()
                self.request_telemetry()
                if time.monotonic() - last_say > 9.0:
                    last_say = time.monotonic()
                    v, p = next(iter(waiting.items()))
                    more = f" (and {len(waiting) - 1} more)" if len(waiting) > 1 else ""
                    self._status.say(f"not ready yet: {v.id}: {', '.join(p)}{more}")
            self.pause(0.1)

    def preflight(self) -> list[Check]:
        """Step 2c: readiness, landed below the plan start, no two vehicles closer than R."""
        checks: list[Check] = []
        starts = self.plan.positions_m()[:, 0]
        for v in self.vehicles:
            problems = self.readiness(v)
            checks.append(Check(v.id, "ready", not problems, "; ".join(problems) or
                                f"{v.autopilot.name}, mode {v.mode}, battery "
                                f"{battery_text(v)}" + (", EKF origin known" if v.ekf_origin else "")))
            if v.battery_pct is not None:
                checks.append(Check(v.id, "battery", v.battery_pct >= self.opt.min_battery_pct,
                                    f"{v.battery_pct:.0f} % (minimum {self.opt.min_battery_pct:.0f} %)"))
            checks.append(Check(v.id, "landed", v.landed and not v.armed,
                                "on the ground, disarmed" if v.landed and not v.armed else
                                f"{'armed' if v.armed else 'disarmed'}, landed state {v.landed_state}"))
            if v.position_enu is not None:
                dxy = float(np.linalg.norm(v.position_enu[:2] - starts[v.index, :2]))
                below = v.position_enu[2] <= starts[v.index, 2] + 0.05
                checks.append(Check(v.id, "below start", dxy <= self.opt.ground_tolerance_m and below,
                                    f"{dxy:.2f} m horizontally from below its start (tolerance "
                                    f"{self.opt.ground_tolerance_m} m), z {v.position_enu[2]:.2f} m, "
                                    f"start z {starts[v.index, 2]:.2f} m"))
        known = [v for v in self.vehicles if v.position_enu is not None]
        worst = None
        for a in range(len(known)):
            for b in range(a + 1, len(known)):
                d = known[a].position_enu - known[b].position_enu
                d[2] /= self.vscale
                dist = float(np.linalg.norm(d))
                if worst is None or dist < worst[0]:
                    worst = (dist, known[a].id, known[b].id)
        if worst is not None:
            checks.append(Check(None, "separation", worst[0] >= self.radius_m,
                                f"closest pair {worst[1]}-{worst[2]} {worst[0]:.2f} m apart (R = {self.radius_m} m)"))
        if self.opt.on_finish == "land":
            checks.append(self._landing_check())
        self.checks = checks
        for c in checks:
            if not c.ok:
                self.event("error", None, f"preflight: {c}")
        return checks

    def _landing_check(self) -> Check:
        """``--on-finish land`` lands every vehicle in place, lowest first: a vehicle that ends
        within R horizontally above another could only land on top of it (``land_in_order``
        keeps it holding), so such a plan is refused before take-off."""
        ends = self.plan.positions_m()[:, -1]
        ids = self.plan.ids
        dxy = np.hypot(ends[:, None, 0] - ends[None, :, 0], ends[:, None, 1] - ends[None, :, 1])
        above = (dxy < self.radius_m) & (ends[:, None, 2] > ends[None, :, 2])  # i above j
        pairs = [(int(i), int(j)) for i, j in zip(*np.nonzero(above))]
        if not pairs:
            return Check(None, "land in place", True, "no vehicle ends above another within R horizontally")
        text = ", ".join(f"{ids[i]} above {ids[j]} ({dxy[i, j]:.2f} m)" for i, j in pairs[:5])
        more = f" and {len(pairs) - 5} more" if len(pairs) > 5 else ""
        return Check(None, "land in place", False,
                     f"{len(pairs)} vehicle(s) end within R = {self.radius_m:g} m horizontally above another "
                     f"and could only land on it: {text}{more}; end the plan where every vehicle has a "
                     f"clear column below it, or fly with --on-finish hold")

    def _start_point_amsl(self, v: VehicleState) -> tuple[float, float]:
        """Climb above home and AMSL altitude of ``v``'s plan start (takeoff targets)."""
        start = self.plan.positions_m()[v.index, 0]
        if self.origin is not None:
            from groundstation.geo import enu_to_geodetic

            amsl = float(enu_to_geodetic(start, self.origin)[2])
        else:
            amsl = (v.global_position.alt_m if v.global_position else 0.0) + (start[2] - v.position_enu[2])
        home_amsl = v.home.alt_m if v.home is not None else (
            v.global_position.alt_m if v.global_position else amsl - start[2])
        return amsl - home_amsl, home_amsl

    def arm_and_take_off(self) -> None:
        """Step 3: per vehicle, without idling: [mode], arm, take off to its start altitude."""
        sequences = {}
        for v in self.vehicles:
            climb, home_amsl = self._start_point_amsl(v)
            v.yaw_rad = v.heading_rad
            sequences[v] = [*v.autopilot.before_arm(), v.autopilot.arm(), v.autopilot.takeoff(climb, home_amsl)]
        self._status.say("arming and taking off")
        self.run_commands(sequences, self.opt.takeoff_timeout_s, "arm and take off")
        starts = self.plan.positions_m()[:, 0]

        def low():
            return [v for v in self.vehicles if v.position_enu is None
                    or v.position_enu[2] < starts[v.index, 2] - max(0.3, self.opt.start_tolerance_m)]

        self.wait_until(lambda: not low(), self.opt.takeoff_timeout_s, "climb to the start altitude",
                        lambda: ", ".join(f"{v.id} at z {_z(v)}" for v in low()))

    def go_to_starts(self) -> None:
        """Step 3b: stream the plan's start points, enter offboard/guided, wait until all are there."""
        self._status.say("flying to the start points")

        def stream_starts():
            for v in self.vehicles:
                v.stream = "plan"  # before t0 the plan is its start point, at rest
            self._restream()

        self.call(stream_starts)
        self.pause(max(v.autopilot.offboard_lead_s for v in self.vehicles))
        self.run_commands({v: [v.autopilot.enter_offboard()] for v in self.vehicles},
                          self.opt.takeoff_timeout_s, "enter offboard")
        starts = self.plan.positions_m()[:, 0]

        def away():
            return [v for v in self.vehicles if v.position_enu is None or v.velocity_enu is None
                    or np.linalg.norm(v.position_enu - starts[v.index]) > self.opt.start_tolerance_m
                    or np.linalg.norm(v.velocity_enu) > 0.3]

        self.wait_until(lambda: not away(), self.opt.takeoff_timeout_s, "reach the start points",
                        lambda: ", ".join(f"{v.id} {_dist(v, starts[v.index])} from its start" for v in away()))

    def start_together(self) -> float:
        """Step 4: plan time 0 is a common instant ``start_lead_s`` ahead (monotonic s)."""
        t0 = time.monotonic() + self.opt.start_lead_s

        def go():
            self.t0 = t0
            self.plan_end = t0 + self.plan.duration_s
            self._restream()

        self.call(go)
        self.event("start", None, f"synchronised start in {self.opt.start_lead_s:.1f} s",
                   t0_ns=self.wall_ns(t0), rate_hz=self.opt.rate_hz, duration_s=self.plan.duration_s,
                   settle_s=self.opt.settle_s)
        self._status.say(f"start in {self.opt.start_lead_s:.1f} s; flying {self.plan.duration_s:.1f} s")
        return t0

    def follow_plan(self) -> None:
        """Step 5: stream the plan until its end plus ``settle_s``; the watchdog may abort. A
        show's formations are announced and recorded as the plan reaches and leaves each one."""
        self.pause(max(0.0, self.t0 - time.monotonic()))
        self.watch_tracking = True
        spans = self.plan.formations or []
        for f, span in enumerate(spans):
            for event, t_s in (("arrive", span.arrive_s), ("leave", span.leave_s)):
                self.pause(max(0.0, self.t0 + t_s - time.monotonic()))
                verb = "at" if event == "arrive" else "leaving"
                text = f"{verb} formation {f + 1} of {len(spans)}: {span.name}"
                self.rec.event(self.wall_ns(self.t0 + t_s), "formation", None, text, event=event, index=f,
                               name=span.name, plan_time_s=t_s)
                self._status.say(text)
        self.pause(max(0.0, self.plan_end + self.opt.settle_s - time.monotonic()))
        self.watch_tracking = False
        goals = self.plan.positions_m()[:, -1]
        for v in self.vehicles:
            if v.position_enu is not None:
                v.goal_error_m = float(np.linalg.norm(v.position_enu - goals[v.index]))
        self.event("info", None, "plan flown", goal_errors_m={v.id: v.goal_error_m for v in self.vehicles})

    def finish(self) -> None:
        """Step 6: hold at the goals or land."""
        if self.opt.on_finish == "land":
            self.land_in_order(self.vehicles)
        else:
            self.hold_in_place(self.vehicles, at_setpoint=True)

    # --- holding and landing ------------------------------------------------------------------
    def hold_in_place(self, vehicles, at_setpoint: bool = False) -> None:
        """Brake ``vehicles`` (unless ``at_setpoint``: they already hold where they should), then
        leave them in the autopilot's own hold: PX4 AUTO.LOITER; ArduCopter stays in GUIDED,
        which keeps flying to the last position target. Streaming to them then stops."""
        vehicles = [v for v in vehicles if v.autopilot is not None]

        def brake():
            for v in vehicles:
                if not at_setpoint and v.position_ned is not None:
                    v.hold_ned, v.stream = v.position_ned.copy(), "hold"
            self._restream()

        self.call(brake)
        self.pause(0.5)
        cmds = {v: [v.autopilot.hold()] for v in vehicles
                if not v.lost and v.armed and v.autopilot.hold() is not None}
        self.run_commands(cmds, 10.0, "hold")

        def stop():
            for v in vehicles:
                if not v.lost:
                    v.stream = None
            self._restream()

        self.call(stop)
        for v in vehicles:
            self.event("info", v, f"{v.id}: holding ({v.mode})")

    def _landing_blockers(self, candidates: list[VehicleState]) -> dict[VehicleState, VehicleState]:
        """For each candidate, a vehicle below it within R horizontally (landed or not), if any."""
        known = [u for u in self.vehicles if u.position_enu is not None]
        if not known:
            return {}
        p = np.array([u.position_enu for u in known])
        out = {}
        for v in candidates:
            if v.position_enu is None:
                continue
            dxy = np.hypot(p[:, 0] - v.position_enu[0], p[:, 1] - v.position_enu[1])
            mask = (dxy < self.radius_m) & (p[:, 2] < v.position_enu[2])
            for j in np.flatnonzero(mask):
                if known[j] is not v:
                    out[v] = known[j]
                    break
        return out

    def land_in_order(self, vehicles) -> None:
        """Land ``vehicles``, lowest first where one is above another: a vehicle descends only
        when nothing is below it within R horizontally (a vehicle already on the ground there
        keeps it holding for good). Until then it holds; silent vehicles are not commanded."""
        flying = [v for v in vehicles if v.armed and not v.landed and not v.lost]
        self._status.say(f"landing {len(flying)} vehicle(s)")
        deadline = time.monotonic() + self.opt.land_timeout_s
        blocked: dict[VehicleState, VehicleState] = {}
        while True:
            todo = [v for v in flying if not v.land_sent and not v.lost]
            blocked = self._landing_blockers(todo)
            ready = [v for v in todo if v not in blocked]
            if ready:
                self.run_commands({v: [v.autopilot.land()] for v in ready}, 15.0, "land")

                def stop(ready=ready):
                    for v in ready:
                        v.land_sent, v.stream = True, None
                    self._restream()

                self.call(stop)
            still = [v for v in flying if not v.lost and not v.landed]
            if not still:
                return
            if time.monotonic() > deadline:
                left = [v for v in still if not v.land_sent]
                text = ", ".join(v.id + (f" (held: {blocked[v].id} is below it)" if v in blocked else "")
                                 for v in still)
                if left:
                    self.hold_in_place(left)
                raise FlightAborted(f"not landed after {self.opt.land_timeout_s:.0f} s: {text}")
            self.pause(0.1)

    def run_abort(self, reason: str) -> None:
        """The abort policy (flight thread): everyone braked already; the others land or hold."""
        self._aborting = True
        if self.abort_reason is None:
            self.call(lambda: self._abort(reason))
        reason = self.abort_reason
        self._status.say(f"ABORT: {reason}")
        airborne = [v for v in self.vehicles if v.armed and not v.landed and not v.lost]
        if not airborne:
            return
        self.pause(1.0)  # brake and settle at the hold points
        if self.opt.abort == "land":
            self.land_in_order(airborne)
        else:
            self.hold_in_place(airborne, at_setpoint=True)

    # --- report -------------------------------------------------------------------------------
    def report(self) -> FlightReport:
        vehicles = []
        for v in self.vehicles:
            rms = math.sqrt(v.err_sum_sq / v.err_n) if v.err_n else None
            vehicles.append(VehicleReport(
                v.id, v.system_id, v.autopilot.name if v.autopilot else "?", v.goal_error_m,
                v.err_max_m if v.err_n else None, rms,
                v.closest_m if math.isfinite(v.closest_m) else None, v.closest_to, v.mode,
                v.landed))
        return FlightReport(getattr(self.mission, "name", ""), vehicles, self.checks, self.abort_reason,
                            self.opt.dry_run, self.stats, time.monotonic() - self._started, self.radius_m)


_HANDLERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: Fleet._on_heartbeat,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: Fleet._on_local_position,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: Fleet._on_global_position,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: Fleet._on_origin,
    M.MAVLINK_MSG_ID_HOME_POSITION: Fleet._on_home,
    M.MAVLINK_MSG_ID_SYS_STATUS: Fleet._on_sys_status,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: Fleet._on_battery,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: Fleet._on_extended_state,
    M.MAVLINK_MSG_ID_COMMAND_ACK: Fleet._on_ack,
    M.MAVLINK_MSG_ID_STATUSTEXT: Fleet._on_text,
}


def _confirmed(v: VehicleState, cmd: Command) -> bool:
    if cmd.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        return v.armed == (cmd.params[0] == 1)
    if cmd.expect_mode is not None:
        return v.mode == cmd.expect_mode
    return True


def _observed(v: VehicleState, cmd: Command) -> bool:
    """Telemetry shows that ``cmd`` took effect (whatever became of its acknowledgement)."""
    if cmd.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        return v.armed == (cmd.params[0] == 1) and v.last_heartbeat is not None
    if cmd.expect_mode is not None:
        return v.mode == cmd.expect_mode
    if cmd.command == M.MAV_CMD_NAV_TAKEOFF:
        return v.armed and v.landed_state in (M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_IN_AIR)
    return False


def _event_kind(cmd: Command) -> str:
    if cmd.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        return "arm" if cmd.params[0] == 1 else "disarm"
    if cmd.command == M.MAV_CMD_NAV_TAKEOFF:
        return "takeoff"
    if cmd.command == M.MAV_CMD_NAV_LAND or cmd.expect_mode in ("LAND", "AUTO.LAND"):
        return "land"
    return "mode" if cmd.expect_mode else "info"


def _result_name(result) -> str:
    if result is None:
        return "no answer"
    names = M.enums["MAV_RESULT"]
    return names[result].name if result in names else str(result)


def _z(v: VehicleState) -> str:
    return "?" if v.position_enu is None else f"{v.position_enu[2]:.2f} m"


def _dist(v: VehicleState, p) -> str:
    return "?" if v.position_enu is None else f"{np.linalg.norm(v.position_enu - p):.2f} m"


# =============================================================================================
# The flight
# =============================================================================================


@contextmanager
def _signals_raise():
    """SIGTERM behaves like Ctrl-C (KeyboardInterrupt) in the flight thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextmanager
def _prompt_switching():
    """Hand the GIL over within 0.5 ms so the I/O thread keeps its deadlines; and keep the
    garbage collector's full passes short: everything that exists once the fleet is set up is
    moved out of its sight (``gc.freeze``), so a full collection in flight (it holds the
    interpreter for its whole length: 30 ms with 100 vehicles) only looks at what is new."""
    import gc

    old = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    try:
        yield lambda: (gc.collect(), gc.freeze())
    finally:
        sys.setswitchinterval(old)
        gc.unfreeze()


def fly(plan: Plan, links: list[VehicleLink], options: FlightOptions, recorder=None,
        signing_key: bytes | None = None, out=None, fleet_class: type[Fleet] = Fleet) -> FlightReport:
    """Fly ``plan`` with the vehicles at ``links``: the whole flight, step by step.

    Returns the report; raises ``FlightAborted`` (exit 4) with the reason after running the abort
    policy, or for failed preflight checks (also with ``dry_run``). ``fleet_class`` is the
    transport: ``Fleet`` (pymavlink, our sockets) or ``mavsdk_backend.MavsdkFleet``.
    """
    fleet = fleet_class(plan, links, options, recorder, signing_key, out)
    with _signals_raise(), _prompt_switching() as settle_memory:
        fleet.start()
        try:
            fleet.wait_for_heartbeats()           # 1. who is there, which autopilot
            fleet.request_telemetry()             # 2. telemetry, readiness, preflight
            fleet.wait_until_ready()
            failed = [c for c in fleet.preflight() if not c.ok]
            if failed:
                raise FlightAborted("preflight failed: " + "; ".join(str(c)[5:] for c in failed))
            if options.dry_run:
                return fleet.report()
            settle_memory()
            fleet.arm_and_take_off()              # 3. arm, take off, go to the starts
            fleet.go_to_starts()
            fleet.start_together()                # 4. common start, stream the plan
            fleet.follow_plan()                   # 5. (the watchdog aborts on silence/stray)
            fleet.finish()                        # 6. hold at the goals or land
            return fleet.report()
        except (FlightAborted, KeyboardInterrupt, Exception) as why:
            if isinstance(why, FlightAborted):
                reason = str(why)
            elif isinstance(why, KeyboardInterrupt):
                reason = f"interrupted ({why.args[0] if why.args else 'SIGINT'})"
            else:  # a bug or an unexpected failure: the vehicles still get the abort policy
                reason = f"internal error: {type(why).__name__}: {why}"
            then = ""
            try:
                fleet.run_abort(reason)
            except KeyboardInterrupt:
                then = "; the abort was interrupted: vehicles left to their fail-safes"
                fleet.event("error", None, then[2:])
            except FlightAborted as e:
                then = f"; then {e}"
            error = FlightAborted((fleet.abort_reason or reason) + then)
            error.report = fleet.report()
            if not isinstance(why, (FlightAborted, KeyboardInterrupt)):
                raise error from why  # keep the traceback of what went wrong
            raise error from None
        finally:
            fleet.close()


# =============================================================================================
# gs upload
# =============================================================================================


def parse_assignments(values, option: str, convert=str) -> dict:
    """``["uav1=udpin:...", ...]`` -> ``{"uav1": "udpin:..."}`` (``InputError`` names the option)."""
    out = {}
    for text in values or ():
        vid, sep, value = str(text).partition("=")
        if not sep or not vid.strip() or not value.strip():
            raise InputError(f"{option} {text!r}: expected ID=VALUE, e.g. {option} uav1=udpin:127.0.0.1:14540")
        try:
            out[vid.strip()] = convert(value.strip())
        except ValueError:
            raise InputError(f"{option} {text!r}: bad value {value!r}") from None
    return out


def upload_command(plan_file: str, *, connect=(), sysid=(), autopilot_ports: str = "auto",
                   instance_base: int = 0, host: str = "127.0.0.1", record: str | None = None,
                   backend: str = "pymavlink", signing_key_file: str | None = None,
                   as_json: bool = False, options: FlightOptions | None = None) -> int:
    """``gs upload``: fly a plan file; print the report on stdout. Exit 0, or raise (exit 2/4)."""
    import json

    from groundstation.recording import read_plan_mcap

    opt = options or FlightOptions()
    if opt.rate_hz <= 0 or opt.rate_hz > 100:
        raise InputError(f"--rate: expected 0 < rate <= 100 Hz, got {opt.rate_hz}")
    for name in ("on_finish", "abort"):
        if getattr(opt, name) not in ("hold", "land"):
            raise InputError(f"--{name.replace('_', '-')}: expected hold or land, got {getattr(opt, name)!r}")
    plan = read_plan_mcap(plan_file)
    links = resolve_links(plan, parse_assignments(connect, "--connect"),
                          parse_assignments(sysid, "--sysid", int), autopilot_ports, instance_base, host)
    key = None
    if signing_key_file is not None:
        from groundstation.signing_key import load_signing_key

        key = load_signing_key(signing_key_file)
    recorder = RecorderProcess(record, plan) if record else None
    report = None
    try:
        if backend == "mavsdk":
            from groundstation.mavlink.mavsdk_backend import fly_mavsdk

            report = fly_mavsdk(plan, links, opt, recorder=recorder, signing_key=key)
        elif backend == "pymavlink":
            report = fly(plan, links, opt, recorder=recorder, signing_key=key)
        else:
            raise InputError(f"--backend: expected pymavlink or mavsdk, got {backend!r}")
    except FlightAborted as e:
        report = getattr(e, "report", None)
        raise
    finally:
        if recorder is not None:
            recorder.close()
        if report is not None:
            print(json.dumps(report.to_json(), indent=2) if as_json else report.format(), flush=True)
    return 0
