"""The loopback simulator: a fleet of MAVLink vehicles that behave like PX4 or ArduCopter SITLs.

``SimFleet`` runs every vehicle in ONE thread: a selector over all sockets, a fixed physics step
(``physics_rate_hz``, default 100 Hz) for the whole fleet at once (``sim_dynamics``), a heap of
due telemetry messages, and the fault injector (loss, latency, silence). It scales to a couple of
hundred vehicles on one core. Use it in-process::

    with SimFleet(mission, autopilot="px4") as fleet:      # starts a background thread
        url = fleet.endpoints()[0].url                     # "udpin:127.0.0.1:14540"
        ...                                                # fly it with pymavlink / MAVSDK
        fleet.snapshot()                                   # ground truth, in the mission's ENU

or from the command line (``gs sim``, ``sim_command``), which runs until Ctrl-C or ``--duration``.

Ports and ids (DESIGN.md): vehicle index ``k = instance_base + i``; PX4 sends to UDP
127.0.0.1:(14540+k) (from an ephemeral port); ArduPilot listens on TCP 127.0.0.1:(5760+10 k);
system id ``k + 1``, component 1. docs/sim.md describes what each dialect models.
"""

from __future__ import annotations



import heapq
import json
import math
import random
import re
import selectors
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

from groundstation import geo
from groundstation.errors import InputError
from groundstation.sim.dynamics import ControllerGains, FleetDynamics
from groundstation.sim.firmware import FIRMWARES
from groundstation.sim.transport import TcpServerLink, UdpLink
from groundstation.sim.vehicle import SimVehicle
from groundstation.mission import (DEFAULT_ACCELERATION_MAX_MPS2, DEFAULT_VELOCITY_MAX_MPS, Mission,
                                   Origin)
from groundstation.show import Show

#: PX4 SITL's default home, used when a mission has no ``origin``.
DEFAULT_ORIGIN = Origin(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)
PX4_GCS_PORT = 14540
ARDUPILOT_TCP_PORT = 5760
#: default time until the position estimate is ready (arming refused before), per dialect
DEFAULT_EKF_DELAY_S = {"px4": 0.0, "ardupilot": 3.0}
_MIN_INTERVAL_S = 0.005


@dataclass(frozen=True)
class Silence:
    """Fault: vehicle ``vehicle`` stops sending and receiving ``after_s`` after ``since``.

    ``since`` is ``"arm"`` (the first time it is armed) or ``"start"`` (the fleet's start).
    ``vehicle`` is a vehicle id, or a system id as a decimal string.
    """

    vehicle: str
    after_s: float
    since: str = "arm"

    @classmethod
    def parse(cls, text: str) -> "Silence":
        """``"uav3@4.0"`` (4 s after uav3 is first armed) or ``"uav3@start+4.0"`` (after the start)."""
        m = re.fullmatch(r"\s*([^@\s]+)@(start\+)?([0-9]*\.?[0-9]+)\s*", text)
        if m is None:
            raise InputError(f"--silence {text!r}: expected VEHICLE@SECONDS or VEHICLE@start+SECONDS")
        return cls(m.group(1), float(m.group(3)), "start" if m.group(2) else "arm")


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


@dataclass
class FleetStats:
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


class _ArrayOrigin:
    """Per-vehicle origins as arrays (pymap3d broadcasts them)."""

    def __init__(self, origins: Sequence):
        self.lat_deg = np.array([o.lat_deg for o in origins], dtype=float)
        self.lon_deg = np.array([o.lon_deg for o in origins], dtype=float)
        self.alt_m = np.array([o.alt_m for o in origins], dtype=float)

    def take(self, rows) -> "_ArrayOrigin":
        o = object.__new__(_ArrayOrigin)
        o.lat_deg, o.lon_deg, o.alt_m = self.lat_deg[rows], self.lon_deg[rows], self.alt_m[rows]
        return o


class SimFleet:
    """Simulated vehicles on the DESIGN.md loopback ports; one thread drives them all.

    ``mission`` (a mission or a show): vehicles start landed below each ``start_m``, limits and
    ``origin`` come from it.
    Without a mission (or with ``vehicles`` greater than its count) extra vehicles stand 2 m
    apart along east. ``vehicles`` caps or extends the count.

    Options: ``autopilot`` "px4" | "ardupilot"; ``loss`` probability each message in either
    direction is dropped (seeded by ``seed``); ``latency_ms`` one-way delay; ``silence``
    (``Silence`` or "uav3@4.0" strings); ``signing_key`` 32 bytes (MAVLink 2 signing: unsigned
    or badly signed input is ignored, output is signed); ``ekf_delay_s`` time until the position
    estimate is ready (default PX4 0 s, ArduPilot 3 s); ``ekf_origin`` "mission" (every vehicle's
    EKF origin is the mission origin, so LOCAL_POSITION_NED is the mission ENU frame in NED) or
    "home" (each vehicle's origin is its own home, like separate real SITLs); ``params``
    firmware parameter overrides by name (e.g. ``{"COM_OF_LOSS_T": 0.5}``); ``instance_base``
    shifts ports and system ids; ``log`` receives one-line event messages (STATUSTEXTs sent,
    faults applied).
    """

    def __init__(self, mission: Mission | Show | None = None, *, autopilot: str = "px4", vehicles: int | None = None,
                 loss: float = 0.0, latency_ms: float = 0.0, silence: Iterable[Silence | str] = (),
                 signing_key: bytes | None = None, seed: int = 0, ekf_delay_s: float | None = None,
                 ekf_origin: str = "mission", params: dict[str, float] | None = None, instance_base: int = 0,
                 physics_rate_hz: float = 100.0, gains: ControllerGains = ControllerGains(),
                 host: str = "127.0.0.1", log: Callable[[str], None] | None = None):
        if autopilot not in FIRMWARES:
            raise InputError(f"autopilot: expected one of {sorted(FIRMWARES)}, got {autopilot!r}")
        if not 0.0 <= loss < 1.0:
            raise InputError(f"loss: expected a probability in [0, 1), got {loss}")
        if latency_ms < 0:
            raise InputError(f"latency_ms: expected >= 0, got {latency_ms}")
        if signing_key is not None and len(signing_key) != 32:
            raise InputError("signing_key: expected 32 bytes")
        if ekf_origin not in ("mission", "home"):
            raise InputError(f"ekf_origin: expected 'mission' or 'home', got {ekf_origin!r}")
        self.autopilot = autopilot
        self.loss = float(loss)
        self.latency_s = float(latency_ms) / 1000.0
        self.signing_key = signing_key
        self.instance_base = int(instance_base)
        self.dt = 1.0 / float(physics_rate_hz)
        self.host = host
        self._log = log
        self._rng = random.Random(seed)
        self.stats = FleetStats()
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = False
        self._closed = False

        ids, starts_enu = _vehicle_layout(mission, vehicles)
        n = len(ids)
        if self.instance_base < 0 or self.instance_base + n > 255:
            raise InputError(f"instance_base {self.instance_base} with {n} vehicles: system ids must stay "
                             f"within 1..255 (instance_base + vehicles <= 255)")
        self.origin = mission.origin if mission is not None and mission.origin is not None else DEFAULT_ORIGIN
        home_enu = starts_enu.copy()
        home_enu[:, 2] = 0.0  # landed, directly below the start point
        lat, lon, alt = geo.enu_to_geodetic(home_enu, self.origin)
        homes = [(float(lat[i]), float(lon[i]), float(alt[i])) for i in range(n)]
        if ekf_origin == "mission":
            ekf_origins = [self.origin] * n
            home_ned = geo.enu_to_ned(home_enu)
        else:
            ekf_origins = [Origin(*h) for h in homes]
            home_ned = np.zeros((n, 3))
        self._same_origin = ekf_origin == "mission"
        self._origins = _ArrayOrigin(ekf_origins)
        limits = mission.limits if mission is not None else None
        v_max = _enu_axes_to_ned(limits.velocity_max_mps if limits is not None else DEFAULT_VELOCITY_MAX_MPS)
        a_max = _enu_axes_to_ned(limits.acceleration_max_mps2 if limits is not None
                                 else DEFAULT_ACCELERATION_MAX_MPS2)
        self.dyn = FleetDynamics(home_ned, velocity_max_mps=v_max, acceleration_max_mps2=a_max,
                                 ground_down_m=home_ned[:, 2], gains=gains)

        self._heap: list = []
        self._heap_seq = 0
        self._out_q: deque = deque()
        self._in_q: deque = deque()
        self._pending_global: list = []
        self._geo_tick = -1
        self._geo = None
        self._now = time.monotonic()
        self.start_time = self._now
        self._sel = selectors.DefaultSelector()

        fw_cls = FIRMWARES[autopilot]
        delay = DEFAULT_EKF_DELAY_S[autopilot] if ekf_delay_s is None else float(ekf_delay_s)
        overrides = dict(params or {})
        unknown = [k for k in overrides if k not in fw_cls.PARAMS]
        if unknown:
            raise InputError(f"param {unknown[0]}: not a {autopilot} parameter the sim models "
                             f"(known: {', '.join(sorted(fw_cls.PARAMS))})")
        self.vehicles: list[SimVehicle] = []
        self.links: list = []
        self._booting = True
        try:
            for i in range(n):
                k = self.instance_base + i
                v = SimVehicle(fleet=self, row=i, index=k, sysid=k + 1, vehicle_id=ids[i], dyn=self.dyn,
                               ekf_origin=ekf_origins[i], home_geodetic=homes[i], home_ned=home_ned[i],
                               firmware_cls=fw_cls, ekf_delay_s=delay, params=overrides,
                               signing_key=signing_key, now=self._now)
                if autopilot == "px4":
                    # PX4 SITL sends from 14580+k, which is also the ground-station port of
                    # vehicle k+40 (of this fleet or of another run on the machine): send from a
                    # free port instead; a udpin peer replies to wherever the packets come from
                    link = UdpLink(host, 0, PX4_GCS_PORT + k, v.new_parser)
                else:
                    link = TcpServerLink(host, ARDUPILOT_TCP_PORT + 10 * k, v.new_parser)
                    # ArduPilot SITL waits for its first TCP client before it boots: boot time
                    # and the position-estimate delay count from that connection
                    link.on_first_client = (lambda v=v: v.boot(self._now))
                link.attach(self._sel)
                link.owner = v
                v.has_peer = link.has_peer
                v.link = link
                self.vehicles.append(v)
                self.links.append(link)
        except OSError as e:
            self.close()
            raise InputError(f"cannot open the simulator's port for vehicle {len(self.vehicles)}: {e}") from None
        self._booting = False
        self._by_id = {v.vehicle_id: v for v in self.vehicles}
        self.silences = [self._resolve_silence(Silence.parse(s) if isinstance(s, str) else s) for s in silence]

    # ------------------------------------------------------------------ public API
    def endpoints(self) -> list[SimEndpoint]:
        """Connection strings for each vehicle, in vehicle order."""
        out = []
        for v in self.vehicles:
            k = v.index
            if self.autopilot == "px4":
                port = PX4_GCS_PORT + k
                bind = "0.0.0.0" if self.host == "127.0.0.1" else self.host  # DESIGN.md's MAVSDK URL
                out.append(SimEndpoint(v.vehicle_id, v.sysid, f"udpin:{self.host}:{port}", f"udpin://{bind}:{port}"))
            else:
                port = ARDUPILOT_TCP_PORT + 10 * k
                out.append(SimEndpoint(v.vehicle_id, v.sysid, f"tcp:{self.host}:{port}",
                                       f"tcpout://{self.host}:{port}"))
        return out

    def vehicle(self, key: str | int) -> SimVehicle:
        """A vehicle by id, or by system id."""
        if isinstance(key, str) and key in self._by_id:
            return self._by_id[key]
        for v in self.vehicles:
            if str(v.sysid) == str(key):
                return v
        raise KeyError(key)

    def snapshot(self) -> list[VehicleState]:
        """Thread-safe ground truth of every vehicle."""
        with self._lock:
            p_ned = self.dyn.p.copy()
            v_ned = self.dyn.v.copy()
            states = [(v.vehicle_id, v.sysid, v.fw.mode_name, v.armed, v.landed_state, v.behaviour.value,
                       v.battery.remaining, v.link_down) for v in self.vehicles]
        if self._same_origin:
            p_enu = geo.ned_to_enu(p_ned)
        else:  # through WGS-84, all vehicles in one call
            lat, lon, alt = geo.ned_to_geodetic(p_ned, self._origins)
            p_enu = geo.geodetic_to_enu(lat, lon, alt, self.origin).reshape(-1, 3)
        v_enu = geo.ned_to_enu(v_ned)  # tangent planes a few km apart differ by < 1e-3 rad
        return [VehicleState(s[0], s[1], s[2], s[3], s[4], s[5], p_enu[i], v_enu[i], p_ned[i], s[6], s[7])
                for i, s in enumerate(states)]

    def start(self) -> "SimFleet":
        """Run the fleet in a background (daemon) thread; returns self."""
        if self._started:
            return self
        self._started = True
        self._thread = threading.Thread(target=self._run_loop, name="gs-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close every socket (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self.close()

    def run(self, duration_s: float | None = None) -> None:
        """Run in the calling thread until ``stop()``, KeyboardInterrupt, or ``duration_s``."""
        self._started = True
        try:
            self._run_loop(duration_s)
        finally:
            self.close()

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for link in getattr(self, "links", []):
                link.close(self._sel)
            self._sel.close()

    def __enter__(self) -> "SimFleet":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ services for vehicles
    def now(self) -> float:
        return self._now

    def log_event(self, vehicle: SimVehicle, text: str) -> None:
        if self._log is not None:
            self._log(f"{vehicle.vehicle_id} (sysid {vehicle.sysid}): {text}")

    def geodetic(self, row: int) -> tuple[float, float, float]:
        """WGS-84 (lat, lon, alt) of vehicle ``row`` this tick (one vectorised conversion per tick)."""
        if self._geo_tick != self.stats.ticks or self._geo is None:
            origin = self.origin if self._same_origin else self._origins
            lat, lon, alt = geo.ned_to_geodetic(self.dyn.p, origin)
            self._geo = (np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt))
            self._geo_tick = self.stats.ticks
        lat, lon, alt = self._geo
        return float(lat[row]), float(lon[row]), float(alt[row])

    def geodetic_to_local_later(self, vehicle: SimVehicle, lat: float, lon: float, alt: float,
                                done: Callable[[np.ndarray], None]) -> None:
        """Convert to ``vehicle``'s local NED at the end of this receive pass (batched), then ``done(ned)``."""
        self._pending_global.append((vehicle.row, lat, lon, alt, done))

    def reschedule(self, vehicle: SimVehicle, msgid: int) -> None:
        interval = vehicle.intervals.get(msgid)
        if interval is None:
            return
        interval = max(interval, _MIN_INTERVAL_S)
        # at boot, spread every stream's phase over its period (no fleet-wide burst); later
        # (SET_MESSAGE_INTERVAL, reboot) the first message follows promptly
        spread = min(interval, 0.25) if self._booting else min(interval, 0.05)
        due = self._now + self._rng.random() * spread
        self._heap_seq += 1
        heapq.heappush(self._heap, (due, self._heap_seq, vehicle.row, msgid, vehicle.stream_gen[msgid]))

    def outbound(self, vehicle: SimVehicle, buf: bytes) -> None:
        """One encoded MAVLink frame leaving ``vehicle`` (faults applied here)."""
        if self.loss and self._rng.random() < self.loss:
            self.stats.packets_dropped_out += 1
            return
        self.stats.packets_out += 1
        if self.latency_s:
            self._out_q.append((self._now + self.latency_s, vehicle.link, buf))
        else:
            vehicle.link.queue(buf)

    # ------------------------------------------------------------------ the loop
    def _resolve_silence(self, s: Silence) -> tuple[SimVehicle, Silence]:
        try:
            return self.vehicle(s.vehicle), s
        except KeyError:
            raise InputError(f"--silence {s.vehicle}@...: no vehicle {s.vehicle!r} "
                             f"(vehicles: {', '.join(self._by_id)})") from None

    def _inbound(self, vehicle: SimVehicle, parser, data: bytes) -> None:
        if vehicle.link_down:
            return
        if self.latency_s:
            self._in_q.append((self._now + self.latency_s, vehicle, parser, data))
        else:
            self._deliver(vehicle, parser, data)

    def _deliver(self, vehicle: SimVehicle, parser, data: bytes) -> None:
        try:
            msgs = parser.parse_buffer(data) or ()
        except Exception:  # a parser must never take the fleet down
            self.stats.bad_messages_in += 1
            return
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.stats.bad_messages_in += 1
                continue
            if self.loss and self._rng.random() < self.loss:
                self.stats.messages_dropped_in += 1
                continue
            self.stats.messages_in += 1
            vehicle.handle(m, self._now)

    def _resolve_pending_global(self) -> None:
        pending, self._pending_global = self._pending_global, []
        if not pending:
            return
        rows = np.array([p[0] for p in pending])
        origin = self.origin if self._same_origin else self._origins.take(rows)
        ned = geo.geodetic_to_ned(np.array([p[1] for p in pending]), np.array([p[2] for p in pending]),
                                  np.array([p[3] for p in pending]), origin).reshape(-1, 3)
        for k, p in enumerate(pending):
            p[4](ned[k])

    def _apply_silences(self) -> None:
        for v, s in self.silences:
            if v.link_down:
                continue
            t0 = self.start_time if s.since == "start" else v.first_armed_at
            if t0 is not None and self._now >= t0 + s.after_s:
                v.link_down = True
                if self._log is not None:
                    self._log(f"{v.vehicle_id} (sysid {v.sysid}): silenced (--silence {s.vehicle}@"
                              f"{'start+' if s.since == 'start' else ''}{s.after_s:g})")

    def _tick(self) -> None:
        dt = self.dt
        self.dyn.step(dt)
        self.stats.ticks += 1
        now = self._now
        for v in self.vehicles:
            v.update(now, dt)
        if self.silences:
            self._apply_silences()

    def _send_due_telemetry(self) -> None:
        heap, now, vehicles = self._heap, self._now, self.vehicles
        while heap and heap[0][0] <= now:
            due, _, row, msgid, gen = heapq.heappop(heap)
            v = vehicles[row]
            if v.stream_gen.get(msgid) != gen:
                continue
            interval = v.intervals.get(msgid)
            if interval is None:
                continue
            interval = max(interval, _MIN_INTERVAL_S)
            if v.emit(msgid, now):
                nxt = due + interval
                if nxt <= now:
                    nxt = now + interval
            else:  # nobody connected yet, or not available yet (HOME_POSITION before the estimate)
                nxt = now + min(interval, 0.5)
            self._heap_seq += 1
            heapq.heappush(heap, (nxt, self._heap_seq, row, msgid, gen))

    def _release_delayed(self) -> None:
        now = self._now
        q = self._in_q
        while q and q[0][0] <= now:
            _, vehicle, parser, data = q.popleft()
            if not vehicle.link_down:
                self._deliver(vehicle, parser, data)
        q = self._out_q
        while q and q[0][0] <= now:
            _, link, buf = q.popleft()
            link.queue(buf)

    def _run_loop(self, duration_s: float | None = None) -> None:
        cpu0 = time.thread_time()
        wall0 = time.monotonic()
        dt = self.dt
        next_tick = wall0 + dt
        end = wall0 + duration_s if duration_s is not None else math.inf
        sel = self._sel
        try:
            while not self._stop.is_set():
                timeout = next_tick - time.monotonic()
                events = sel.select(timeout if timeout > 0 else 0)
                with self._lock:
                    if self._closed:
                        break
                    self._now = now = time.monotonic()
                    for key, _mask in events:
                        link, sock = key.data
                        vehicle = link.owner
                        for parser, data in link.on_readable(sock, sel):
                            self._inbound(vehicle, parser, data)
                    if self._in_q or self._out_q:
                        self._release_delayed()
                    if self._pending_global:
                        self._resolve_pending_global()
                    steps = 0
                    while now >= next_tick:
                        self._tick()
                        next_tick += dt
                        steps += 1
                        if steps > 1:
                            self.stats.late_ticks += 1
                        if now - next_tick > 0.25:  # far behind (suspended, overloaded): skip ahead
                            self.stats.resyncs += 1
                            next_tick = now + dt
                            break
                    self._send_due_telemetry()
                    for link in self.links:
                        if link.dirty:
                            link.flush()
                    took = time.monotonic() - now
                    if took > self.stats.longest_pass_s:
                        self.stats.longest_pass_s = took
                    if now >= end:
                        break
        finally:
            self.stats.loop_cpu_s = time.thread_time() - cpu0
            self.stats.wall_s = time.monotonic() - wall0


def _enu_axes_to_ned(value) -> np.ndarray:
    """A per-axis limit given for (x east, y north, z up) reordered to (north, east, down)."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return np.full(3, float(a))
    return a.reshape(3)[[1, 0, 2]]


def _vehicle_layout(mission: Mission | Show | None, count: int | None) -> tuple[list[str], np.ndarray]:
    ids: list[str] = []
    starts: list[np.ndarray] = []
    if mission is not None:
        for v in mission.vehicles:
            ids.append(v.id)
            starts.append(np.asarray(v.start_m, dtype=float).reshape(3))
    if count is not None:
        if count < 1:
            raise InputError(f"vehicles: expected at least 1, got {count}")
        ids, starts = ids[:count], starts[:count]
        taken = set(ids)
        k = 1
        while len(ids) < count:
            name = f"uav{k}"
            k += 1
            if name in taken:
                continue
            ids.append(name)
            starts.append(np.array([2.0 * (len(starts)), 0.0, 0.0]))
    if not ids:
        raise InputError("gs sim: give --mission or --vehicles")
    return ids, np.array(starts, dtype=float).reshape(-1, 3)


# ---------------------------------------------------------------------------------------------
# gs sim
# ---------------------------------------------------------------------------------------------

def parse_params(items: Iterable[str]) -> dict[str, float]:
    """``["COM_OF_LOSS_T=0.5", ...]`` -> ``{"COM_OF_LOSS_T": 0.5}``."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise InputError(f"--param {item!r}: expected NAME=NUMBER") from None
    return out


def sim_command(mission_file: str | None, *, autopilot: str = "px4", vehicles: int | None = None,
                loss: float = 0.0, latency_ms: float = 0.0, silence: Sequence[str] = (),
                signing_key_file: str | None = None, ekf_delay_s: float | None = None,
                gcs_failsafe_s: float | None = None, ekf_origin: str = "mission", params: Sequence[str] = (),
                instance_base: int = 0, seed: int = 0, duration_s: float | None = None,
                as_json: bool = False, host: str = "127.0.0.1") -> int:
    """``gs sim``: run a fleet until Ctrl-C / SIGTERM / ``duration_s``; endpoints go to stdout."""
    import signal

    mission = None
    if mission_file is not None:
        from groundstation.show import load_mission_or_show  # noqa: PLC0415 (kept lazy: the CLI stays fast)

        mission = load_mission_or_show(mission_file)  # a show's fleet stands below its start points
    key = None
    if signing_key_file is not None:
        from groundstation.signing_key import load_signing_key

        key = load_signing_key(signing_key_file)
    overrides = parse_params(params)
    if gcs_failsafe_s is not None:
        if autopilot != "ardupilot":
            raise InputError("--gcs-failsafe: only the ardupilot dialect has a GCS failsafe (PX4: --param NAV_DLL_ACT=...)")
        if gcs_failsafe_s == 0:
            overrides["FS_GCS_ENABLE"] = 0
        else:
            overrides["FS_GCS_TIMEOUT"] = gcs_failsafe_s

    def log(text: str) -> None:
        print(f"sim: {text}", file=sys.stderr, flush=True)

    fleet = SimFleet(mission, autopilot=autopilot, vehicles=vehicles, loss=loss, latency_ms=latency_ms,
                     silence=silence, signing_key=key, seed=seed, ekf_delay_s=ekf_delay_s, ekf_origin=ekf_origin,
                     params=overrides, instance_base=instance_base, host=host, log=log)
    eps = fleet.endpoints()
    if as_json:
        print(json.dumps({"autopilot": autopilot, "vehicles": [
            {"id": e.vehicle_id, "sysid": e.sysid, "url": e.url, "mavsdk_url": e.mavsdk_url} for e in eps]}),
            flush=True)
    else:
        for e in eps:
            print(f"{e.vehicle_id}\tsysid={e.sysid}\t{e.url}", flush=True)
    log(f"{len(eps)} {autopilot} vehicle(s) landed and ready"
        f"{' (signed)' if key else ''}; Ctrl-C stops")

    def on_term(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term) if threading.current_thread() is threading.main_thread() else None
    try:
        fleet.run(duration_s)
    except KeyboardInterrupt:
        pass
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
        fleet.close()
    s = fleet.stats
    log(f"stopped after {s.wall_s:.1f} s: {s.ticks} physics steps, {s.packets_out} packets out, "
        f"{s.messages_in} messages in, cpu {s.loop_cpu_s:.1f} s")
    return 0
