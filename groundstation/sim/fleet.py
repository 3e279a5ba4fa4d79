"""The loopback simulator: a fleet of MAVLink vehicles that behave like PX4 or ArduCopter SITLs.

``SimFleet`` runs every vehicle in ONE thread: a selector over all sockets, a fixed physics step
(``physics_rate_hz``, default 100 Hz) for the whole fleet at once (``dynamics.FleetDynamics``),
a heap of due telemetry messages (``streams``), and the fault injector (``faults``: loss,
latency, silence). It scales to a couple of hundred vehicles on one core. Use it in-process::

    with SimFleet(mission, autopilot="px4") as fleet:      # starts a background thread
        url = fleet.endpoints()[0].url                     # "udpin:127.0.0.1:14540"
        ...                                                # fly it with pymavlink / MAVSDK
        fleet.snapshot()                                   # ground truth, in the mission's ENU

or from the command line (``gs sim``, ``sim_command``), which runs until Ctrl-C or ``--duration``.

Ports and ids (DESIGN.md): vehicle index ``k = instance_base + i``; PX4 sends to UDP
127.0.0.1:(14540+k) (from an ephemeral port); ArduPilot listens on TCP 127.0.0.1:(5760+10 k);
system id ``k + 1``, component 1. The dialect (``dialects.firmware_for``) opens the sockets and
names the URLs; docs/sim.md describes what each dialect models.
"""

from __future__ import annotations

import functools
import json
import math
import random
import selectors
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from groundstation import geo
from groundstation.errors import InputError
from groundstation.mission import Mission
from groundstation.show import Show
from groundstation.sim import handlers
from groundstation.sim.dialects import firmware_for
from groundstation.sim.dynamics import ControllerGains, FleetDynamics
from groundstation.sim.faults import LinkFaults, LinkShape, Silence
from groundstation.sim.geodesy import FleetGeodesy
from groundstation.sim.layout import DEFAULT_ORIGIN, stand
from groundstation.sim.streams import StreamScheduler
from groundstation.sim.transport import Link
from groundstation.sim.types import FleetStats, SimEndpoint, VehicleState
from groundstation.sim.vehicle import SimVehicle

__all__ = ["DEFAULT_ORIGIN", "FleetStats", "Silence", "SimEndpoint", "SimFleet", "VehicleState", "sim_command"]


class SimFleet:
    """Simulated vehicles on the DESIGN.md loopback ports; one thread drives them all.

    ``mission`` (a mission or a show): vehicles start landed below each ``start_m``, limits and
    ``origin`` come from it.
    Without a mission (or with ``vehicles`` greater than its count) extra vehicles stand 2 m
    apart along east. ``vehicles`` caps or extends the count.

    Options: ``autopilot`` "px4" | "ardupilot"; ``loss`` probability each message in either
    direction is dropped (seeded by ``seed``); ``latency_ms`` one-way delay; ``shape`` duplicates,
    reordering and latency spikes (``faults.LinkShape``); ``silence`` (``Silence`` or "uav3@4.0"
    strings); ``signing_key`` 32 bytes (MAVLink 2 signing: unsigned or badly signed input is
    ignored, output is signed); ``ekf_delay_s`` time until the position estimate is ready (default
    PX4 0 s, ArduPilot 3 s); ``ekf_origin`` "mission" (every vehicle's EKF origin is the mission
    origin, so LOCAL_POSITION_NED is the mission ENU frame in NED) or "home" (each vehicle's origin
    is its own home, like separate real SITLs); ``params`` firmware parameter overrides by name
    (e.g. ``{"COM_OF_LOSS_T": 0.5}``); ``baro_fails_on_arm`` ids whose barometer fails on arming
    ("No valid data from Baro 0": SYS_STATUS unhealthy, no lift-off); ``instance_base`` shifts
    ports and system ids; ``log`` receives one-line event messages (STATUSTEXTs sent, faults applied).
    """

    def __init__(
        self,
        mission: Mission | Show | None = None,
        *,
        autopilot: str = "px4",
        vehicles: int | None = None,
        loss: float = 0.0,
        latency_ms: float = 0.0,
        shape: LinkShape = LinkShape(),
        silence: Iterable[Silence | str] = (),
        signing_key: bytes | None = None,
        seed: int = 0,
        ekf_delay_s: float | None = None,
        ekf_origin: str = "mission",
        params: dict[str, float] | None = None,
        baro_fails_on_arm: Iterable[str] = (),
        instance_base: int = 0,
        physics_rate_hz: float = 100.0,
        gains: ControllerGains = ControllerGains(),
        host: str = "127.0.0.1",
        log: Callable[[str], None] | None = None,
    ):
        fw_cls = firmware_for(autopilot)
        if not 0.0 <= loss < 1.0:
            raise InputError(f"loss: expected a probability in [0, 1), got {loss}")
        if latency_ms < 0:
            raise InputError(f"latency_ms: expected >= 0, got {latency_ms}")
        if signing_key is not None and len(signing_key) != 32:
            raise InputError("signing_key: expected 32 bytes")
        if ekf_origin not in ("mission", "home"):
            raise InputError(f"ekf_origin: expected 'mission' or 'home', got {ekf_origin!r}")
        self.autopilot = autopilot
        self.fw_cls = fw_cls
        self.loss = float(loss)
        self.latency_s = float(latency_ms) / 1000.0
        self.signing_key = signing_key
        self.instance_base = int(instance_base)
        self.dt = 1.0 / float(physics_rate_hz)
        self.host = host
        self._log = log
        rng = random.Random(seed)  # one generator: stream phases and loss draws, in loop order
        self.stats = FleetStats()
        self.faults = LinkFaults(loss=self.loss, latency_s=self.latency_s, rng=rng, stats=self.stats, log=log)
        self.faults.set_shape(shape, random.Random(f"{seed}:shape"))  # its own generator: loss draws stay put
        self._streams = StreamScheduler(rng)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = False
        self._closed = False

        st = stand(mission, vehicles, ekf_origin)
        n = len(st.ids)
        if self.instance_base < 0 or self.instance_base + n > 255:
            raise InputError(f"instance_base {self.instance_base} + {n} vehicles: system ids must stay within 1..255")
        self.origin = st.origin
        self._geodesy = FleetGeodesy(st.origin, st.ekf_origins, st.same_origin)
        self.dyn = FleetDynamics(
            st.home_ned_m,
            velocity_max_mps=st.velocity_max_mps,
            acceleration_max_mps2=st.acceleration_max_mps2,
            ground_down_m=st.home_ned_m[:, 2],
            gains=gains,
        )

        self._now = time.monotonic()
        self.start_time = self._now
        self._sel = selectors.DefaultSelector()

        delay_s = fw_cls.EKF_DELAY_S if ekf_delay_s is None else float(ekf_delay_s)
        overrides = dict(params or {})
        unknown = [k for k in overrides if k not in fw_cls.PARAMS]
        if unknown:
            raise InputError(
                f"param {unknown[0]}: not a {autopilot} parameter the sim models "
                f"(known: {', '.join(sorted(fw_cls.PARAMS))})"
            )
        self.vehicles: list[SimVehicle] = []
        self.links: list[Link] = []
        self._booting = True
        try:
            for i in range(n):
                k = self.instance_base + i
                v = SimVehicle(
                    fleet=self,
                    row=i,
                    index=k,
                    sysid=k + 1,
                    vehicle_id=st.ids[i],
                    dyn=self.dyn,
                    ekf_origin=st.ekf_origins[i],
                    home_geodetic=st.homes_geodetic[i],
                    home_ned=st.home_ned_m[i],
                    firmware_cls=fw_cls,
                    ekf_delay_s=delay_s,
                    params=overrides,
                    signing_key=signing_key,
                    now=self._now,
                )
                link = fw_cls.open_link(host, k, v.new_parser, functools.partial(self._boot, v))
                link.attach(self._sel)
                link.owner = v
                v.has_peer = link.has_peer
                v.link = link
                v.baro_fails_on_arm = st.ids[i] in set(baro_fails_on_arm)
                self.vehicles.append(v)
                self.links.append(link)
        except OSError as e:
            self.close()
            raise InputError(f"cannot open the simulator's port for vehicle {len(self.vehicles)}: {e}") from None
        self._booting = False
        self._by_id = {v.vehicle_id: v for v in self.vehicles}
        self.faults.silences = [self._resolve_silence(Silence.parse(s) if isinstance(s, str) else s) for s in silence]

    # ------------------------------------------------------------------ public API
    def endpoints(self) -> list[SimEndpoint]:
        """Connection strings for each vehicle, in vehicle order."""
        out = []
        for v in self.vehicles:
            url, mavsdk_url = self.fw_cls.endpoint_urls(self.host, v.index)
            out.append(SimEndpoint(v.vehicle_id, v.sysid, url, mavsdk_url))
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
            states = [
                (
                    v.vehicle_id,
                    v.sysid,
                    v.fw.mode_name,
                    v.armed,
                    v.landed_state,
                    v.behaviour.value,
                    v.battery.remaining,
                    v.link_down,
                )
                for v in self.vehicles
            ]
        p_enu = self._geodesy.enu(p_ned)
        v_enu = geo.ned_to_enu(v_ned)  # tangent planes a few km apart differ by < 1e-3 rad
        return [
            VehicleState(vid, sysid, mode, armed, landed, behaviour, p_enu[i], v_enu[i], p_ned[i], battery, down)
            for i, (vid, sysid, mode, armed, landed, behaviour, battery, down) in enumerate(states)
        ]

    def start(self) -> SimFleet:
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

    def __enter__(self) -> SimFleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ services for vehicles
    def now(self) -> float:
        return self._now

    def log_event(self, vehicle: SimVehicle, text: str) -> None:
        if self._log is not None:
            self._log(f"{vehicle.vehicle_id} (sysid {vehicle.sysid}): {text}")

    def geodetic(self, row: int) -> tuple[float, float, float]:
        """WGS-84 (lat, lon, alt) of vehicle ``row`` this tick (one vectorised conversion per tick)."""
        return self._geodesy.geodetic(self.dyn.p, row, self.stats.ticks)

    def geodetic_to_local_later(
        self, vehicle: SimVehicle, lat: float, lon: float, alt: float, done: Callable[[np.ndarray], None]
    ) -> None:
        """Convert to ``vehicle``'s local NED at the end of this receive pass (batched), then ``done(ned)``."""
        self._geodesy.to_local_later(vehicle.row, lat, lon, alt, done)

    def reschedule(self, vehicle: SimVehicle, msgid: int) -> None:
        """``vehicle``'s stream ``msgid`` changed (``streams.StreamScheduler.reschedule``)."""
        self._streams.reschedule(vehicle, msgid, self._now, self._booting)

    def outbound(self, vehicle: SimVehicle, buf: bytes) -> None:
        """One encoded MAVLink frame leaving ``vehicle`` (faults applied here)."""
        self.faults.outbound(vehicle, buf, self._now)

    # ------------------------------------------------------------------ the loop
    def _boot(self, vehicle: SimVehicle) -> None:
        """Boot ``vehicle`` now (a dialect that boots on its first connection calls this)."""
        vehicle.boot(self._now)

    def _resolve_silence(self, s: Silence) -> tuple[SimVehicle, Silence]:
        try:
            return self.vehicle(s.vehicle), s
        except KeyError:
            raise InputError(
                f"--silence {s.vehicle}@...: no vehicle {s.vehicle!r} (vehicles: {', '.join(self._by_id)})"
            ) from None

    def _deliver(self, vehicle: SimVehicle, parser: Any, data: bytes) -> None:
        """Parse received bytes and hand each message that survives the loss to the vehicle."""
        try:
            msgs = parser.parse_buffer(data) or ()
        except Exception:  # a parser must never take the fleet down
            self.stats.bad_messages_in += 1
            return
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.stats.bad_messages_in += 1
                continue
            if self.faults.lose_inbound():
                continue
            self.stats.messages_in += 1
            handlers.handle(vehicle, m, self._now)

    def _tick(self) -> None:
        dt = self.dt
        self.dyn.step(dt)
        self.stats.ticks += 1
        now = self._now
        for v in self.vehicles:
            v.update(now, dt)
        if self.faults.silences:
            self.faults.apply_silences(now, self.start_time)

    def _run_loop(self, duration_s: float | None = None) -> None:
        cpu0 = time.thread_time()
        wall0 = time.monotonic()
        dt = self.dt
        next_tick = wall0 + dt
        end = wall0 + duration_s if duration_s is not None else math.inf
        sel = self._sel
        faults = self.faults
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
                            faults.inbound(vehicle, parser, data, now, self._deliver)
                    if faults.holding:
                        faults.release_due(now, self._deliver)
                    if self._geodesy.pending:
                        self._geodesy.resolve_pending()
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
                    self._streams.send_due(now, self.vehicles)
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


def sim_command(
    mission_file: str | None,
    *,
    autopilot: str = "px4",
    vehicles: int | None = None,
    loss: float = 0.0,
    latency_ms: float = 0.0,
    shape: LinkShape = LinkShape(),
    silence: Sequence[str] = (),
    signing_key_file: str | None = None,
    ekf_delay_s: float | None = None,
    gcs_failsafe_s: float | None = None,
    ekf_origin: str = "mission",
    params: Sequence[str] = (),
    instance_base: int = 0,
    seed: int = 0,
    duration_s: float | None = None,
    as_json: bool = False,
    host: str = "127.0.0.1",
) -> int:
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
        overrides.update(firmware_for(autopilot).gcs_failsafe_params(gcs_failsafe_s))

    def log(text: str) -> None:
        print(f"sim: {text}", file=sys.stderr, flush=True)

    fleet = SimFleet(
        mission,
        autopilot=autopilot,
        vehicles=vehicles,
        loss=loss,
        latency_ms=latency_ms,
        shape=shape,
        silence=silence,
        signing_key=key,
        seed=seed,
        ekf_delay_s=ekf_delay_s,
        ekf_origin=ekf_origin,
        params=overrides,
        instance_base=instance_base,
        host=host,
        log=log,
    )
    eps = fleet.endpoints()
    if as_json:
        print(
            json.dumps(
                {
                    "autopilot": autopilot,
                    "vehicles": [
                        {"id": e.vehicle_id, "sysid": e.sysid, "url": e.url, "mavsdk_url": e.mavsdk_url} for e in eps
                    ],
                }
            ),
            flush=True,
        )
    else:
        for e in eps:
            print(f"{e.vehicle_id}\tsysid={e.sysid}\t{e.url}", flush=True)
    log(f"{len(eps)} {autopilot} vehicle(s) landed and ready{' (signed)' if key else ''}; Ctrl-C stops")

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, on_term) if main_thread else None
    try:
        fleet.run(duration_s)
    except KeyboardInterrupt:
        pass
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
        fleet.close()
    s = fleet.stats
    log(
        f"stopped after {s.wall_s:.1f} s: {s.ticks} physics steps, {s.packets_out} packets out, "
        f"{s.messages_in} messages in, cpu {s.loop_cpu_s:.1f} s"
        + "".join(f", {n} {k.replace('_', ' ')}" for k, n in fleet.faults.counts.items() if fleet.faults.shaped)
    )
    return 0
