"""Flying a plan, phase by phase: ``fly`` reads as the flight.

``fly(plan, links, options)`` is the whole flight in one function, one phase per line:

1. ``connect``: a heartbeat from every vehicle (its autopilot picks the ``Autopilot`` dialect);
2. ``wait_for_telemetry``: ask for telemetry, wait until every vehicle has a usable position and
   is ready to arm;
3. ``preflight``: the checks (``--dry-run`` stops after them);
4. ``arm_and_take_off``: arm and climb to the start altitude;
5. ``go_to_starts``: stream the start points, enter offboard/guided, wait until all are there;
6. ``start_together``: plan time 0 is one instant for the whole fleet, a few seconds ahead;
7. ``follow_plan``: stream the plan to its end (the watchdog watches);
8. ``finish``: land at the goals (or hold), or else ``abort``.

Every ``FlightAborted`` (a silent vehicle, one that strays from its setpoint, Ctrl-C/SIGTERM, a
failed phase) and every unexpected error runs one abort policy: every vehicle brakes to a hold at
its current position (``watchdog.Watchdog.brake``), then the others land (or hold) in order
(``abort``), and the reason names the vehicle.

Each phase is a method of ``Flight`` below, in the order they run; its docstring says what it
waits for and what failure does. They are written once, for every backend: what differs
between pymavlink and MAVSDK is the ``transport.Transport`` the fleet was made with. Where the
rest lives: ``fleet.py`` (the fleet and the services the phases use), ``telemetry.py``,
``stream.py`` (the setpoint clock), ``watchdog.py``, ``preflight.py``, ``commands.py``,
``landing.py``, ``report.py``; ``upload.py`` is ``gs upload``.
"""

from __future__ import annotations

import gc
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import IO, Any

import numpy as np

from groundstation import clock
from groundstation.errors import FlightAborted
from groundstation.mavlink import preflight
from groundstation.mavlink.autopilots import Command
from groundstation.mavlink.backstops import set_backstops
from groundstation.mavlink.fleet import Fleet
from groundstation.mavlink.landing import hold_in_place, land_in_order, restore_after_landing
from groundstation.mavlink.options import FlightOptions, VehicleLink, resolve_links
from groundstation.mavlink.pymavlink_backend import PymavlinkTransport
from groundstation.mavlink.report import FlightReport
from groundstation.mavlink.telemetry import VehicleState
from groundstation.mavlink.transport import Transport
from groundstation.trajectory import Plan
from groundstation.wire import mavlink2 as M

__all__ = ["Flight", "FlightOptions", "VehicleLink", "fly", "resolve_links"]


def fly(
    plan: Plan,
    links: list[VehicleLink],
    options: FlightOptions,
    recorder: Any = None,
    signing_key: bytes | None = None,
    out: IO[str] | None = None,
    fleet_class: type[Flight] | None = None,
    transport: type[Transport] = PymavlinkTransport,
) -> FlightReport:
    """Fly ``plan`` with the vehicles at ``links``: the whole flight, phase by phase.

    Returns the report; raises ``FlightAborted`` (exit 4) with the reason after running the abort
    policy, or for failed preflight checks (also with ``dry_run``); the report rides on it as
    ``report``. ``transport`` is the backend: ``PymavlinkTransport`` (our sockets) or
    ``mavsdk_backend.MavsdkTransport``; ``fleet_class`` a ``Flight`` subclass (a benchmark's).
    """
    flight = (fleet_class or Flight)(plan, links, options, recorder, signing_key, out, transport=transport)
    with _signals_raise(), _prompt_switching() as settle_memory:
        flight.start()
        try:
            flight.connect()
            flight.wait_for_telemetry()
            flight.preflight()
            if options.dry_run:
                return flight.report()
            settle_memory()
            flight.arm_and_take_off()
            flight.go_to_starts()
            flight.start_together()
            flight.follow_plan()
            flight.finish()
            return flight.report()
        except (FlightAborted, KeyboardInterrupt, Exception) as why:
            if isinstance(why, FlightAborted):
                reason = str(why)
            elif isinstance(why, KeyboardInterrupt):
                reason = f"interrupted ({why.args[0] if why.args else 'SIGINT'})"
            else:  # a bug or an unexpected failure: the vehicles still get the abort policy
                reason = f"internal error: {type(why).__name__}: {why}"
            then = ""
            try:
                flight.abort(reason)
            except KeyboardInterrupt:
                then = "; the abort was interrupted: vehicles left to their fail-safes"
                flight.event("error", None, then[2:])
            except FlightAborted as e:
                then = f"; then {e}"
            error = FlightAborted((flight.abort_reason or reason) + then)
            error.report = flight.report()  # type: ignore[attr-defined]
            if not isinstance(why, (FlightAborted, KeyboardInterrupt)):
                raise error from why  # keep the traceback of what went wrong
            raise error from None
        finally:
            flight.close()


class Flight(Fleet):
    """The phases of a flight, in the order ``fly`` runs them, over a ``Fleet``."""

    def connect(self) -> None:
        """Phase 1: every vehicle is there. The links were opened with the fleet (a vehicle that
        cannot be reached aborted then); now each vehicle must send a heartbeat, whose autopilot
        field picks its dialect (``autopilots.autopilot_from_heartbeat``).

        Waits up to ``--heartbeat-timeout``. Failure: ``FlightAborted`` "no heartbeat from ...",
        naming the silent vehicles and what was heard on their links instead (other system ids,
        frames dropped for their signature); or the backend refuses an autopilot it cannot fly.
        From here on the watchdog aborts on a vehicle silent for ``--link-timeout``."""
        self.say(f"waiting for heartbeats from {len(self.vehicles)} vehicle(s)")

        def missing() -> list[VehicleState]:
            return [v for v in self.vehicles if v.last_heartbeat is None]

        try:
            self.wait_until(
                lambda: not missing(),
                self.opt.heartbeat_timeout_s,
                "heartbeats",
                lambda: "; ".join(self.transport.why_silent(v) for v in missing()),
            )
        except FlightAborted as e:
            raise FlightAborted(f"no heartbeat from {', '.join(v.id for v in missing())}: {e}") from None
        for v in self.vehicles:
            self.event(
                "info",
                v,
                f"{v.id}: {v.dialect.name} system {v.system_id} component {v.component_id} on {v.url}",
                autopilot=v.dialect.name,
            )
        self.watchdog.watch_links = True
        self.transport.check_heartbeats()

    def wait_for_telemetry(self) -> None:
        """Phase 2: ask every vehicle for the telemetry the flight watches (the backend's
        ``request_telemetry``: MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE), then wait
        until every vehicle is ready to arm (``preflight.readiness``: a fresh local position, a
        global position, a battery report, a landed state, its EKF origin when the mission has an
        origin, passing pre-arm checks). The requests are repeated every 3 s while waiting.

        Waits up to ``--ready-timeout``. Failure: ``FlightAborted`` "not ready after ...", with
        what each vehicle still lacks."""
        self.transport.request_telemetry()
        self.say("waiting for position estimates and pre-arm checks")
        last_request = last_say = time.monotonic()
        deadline = time.monotonic() + self.opt.ready_timeout_s
        while True:
            waiting = {v: self.readiness(v) for v in self.vehicles}
            waiting = {v: p for v, p in waiting.items() if p}
            if not waiting:
                return
            if time.monotonic() > deadline:
                raise FlightAborted(
                    "not ready after {:.0f} s: {}".format(
                        self.opt.ready_timeout_s, "; ".join(f"{v.id}: {', '.join(p)}" for v, p in waiting.items())
                    )
                )
            if time.monotonic() - last_request > 3.0:  # SITLs take a while; ask again
                last_request = time.monotonic()
                self.transport.request_telemetry()
                if time.monotonic() - last_say > 9.0:
                    last_say = time.monotonic()
                    v, p = next(iter(waiting.items()))
                    more = f" (and {len(waiting) - 1} more)" if len(waiting) > 1 else ""
                    self.say(f"not ready yet: {v.id}: {', '.join(p)}{more}")
            self.pause(0.1)

    def readiness(self, v: VehicleState) -> list[str]:
        """What keeps ``v`` from being ready to arm (empty: ready): its telemetry, then the backend's."""
        need_origin = self.origin is not None or (self.opt.fence and not self.opt.dry_run)
        return preflight.readiness(v, need_origin) + self.transport.readiness(v)

    def preflight(self) -> None:
        """Phase 3: the preflight checks (``preflight.preflight_checks``: ready, battery, landed
        and disarmed below its plan start, separation, landing in place), kept for the report;
        then the backstops (``backstops.set_backstops``: the geofence and the GCS-loss failsafe,
        set and read back; the vehicles' own values come back after a normal landing).

        Waits for nothing. Failure: ``FlightAborted`` "preflight failed: ..." with the failing
        checks (each also recorded as an error event)."""
        self.checks = preflight.preflight_checks(
            self.plan, self.vehicles, self.opt, self.radius_m, self.vscale, self.readiness
        )
        failed = [c for c in self.checks if not c.ok]
        for c in failed:
            self.event("error", None, f"preflight: {c}")
        if failed:
            raise FlightAborted("preflight failed: " + "; ".join(str(c)[5:] for c in failed))
        self.backstops = set_backstops(self)  # the geofence and the GCS-loss failsafe (backstops.py)

    def arm_and_take_off(self) -> None:
        """Phase 4: per vehicle, without idling (ArduPilot disarms a vehicle left armed on the
        ground after DISARM_DELAY, PX4 after COM_DISARM_PRFLT): [mode], arm, take off to its
        start altitude (``Autopilot.takeoff``: ArduPilot's param7 is above home, PX4's AMSL).

        Waits until each command has worked, then until every vehicle has climbed to within
        ``max(0.3, --start-tolerance)`` of its start altitude, each up to ``takeoff_timeout_s`` (60 s).
        Failure: ``FlightAborted`` naming the vehicle, the command and its last result, or the
        vehicles still low; at once (``climb_failure``) for a vehicle that disarmed, reports a
        flight sensor unhealthy, or is still on the ground 15 s after its take-off was accepted,
        each with what the vehicle last warned about."""
        sequences: dict[VehicleState, list[Command]] = {}
        for v in self.vehicles:
            climb, home_amsl = self._start_point_amsl(v)
            v.yaw_rad = v.heading_rad
            sequences[v] = [*v.dialect.before_arm(), v.dialect.arm(), v.dialect.takeoff(climb, home_amsl)]
        self.say("arming and taking off")
        self.run_commands(sequences, self.opt.takeoff_timeout_s, "arm and take off")
        accepted = time.monotonic()
        starts = self.plan.positions_m()[:, 0]

        def low() -> list[VehicleState]:
            return [
                v
                for v in self.vehicles
                if v.position_enu is None
                or v.position_enu[2] < starts[v.index, 2] - max(0.3, self.opt.start_tolerance_m)
            ]

        def failed() -> str:
            return "; ".join(f"{v.id}: {why}" for v in low() if (why := climb_failure(v, accepted)))

        self.wait_until(
            lambda: not low(),
            self.opt.takeoff_timeout_s,
            "climb to the start altitude",
            lambda: ", ".join(f"{v.id} at z {_z(v)}{preflight.said(v)}" for v in low()),
            failed,
        )

    def _start_point_amsl(self, v: VehicleState) -> tuple[float, float]:
        """Climb above home and AMSL altitude of ``v``'s plan start (takeoff targets)."""
        start = self.plan.positions_m()[v.index, 0]
        if self.origin is not None:
            from groundstation.geo import enu_to_geodetic

            amsl = float(enu_to_geodetic(start, self.origin)[2])
        else:
            assert v.position_enu is not None  # ready: it has a position, in its own frame
            amsl = (v.global_position.alt_m if v.global_position else 0.0) + (start[2] - v.position_enu[2])
        home_amsl = (
            v.home.alt_m if v.home is not None else (v.global_position.alt_m if v.global_position else amsl - start[2])
        )
        return amsl - home_amsl, home_amsl

    def go_to_starts(self) -> None:
        """Phase 5: stream the plan's start points (the plan before t = 0 is its start, at rest),
        and after the dialect's ``offboard_lead_s`` (PX4 wants a setpoint stream before it accepts
        OFFBOARD) enter the setpoint-following mode (PX4 OFFBOARD; ArduCopter is in GUIDED).

        Waits up to ``takeoff_timeout_s`` (60 s) for the mode, then as long again until every vehicle is
        within ``--start-tolerance`` of its start and slower than 0.3 m/s. Failure:
        ``FlightAborted`` naming the vehicles and how far each still is."""
        self.say("flying to the start points")
        self.call(lambda: self.stream.stream_plan(self.vehicles))
        self.pause(max(v.dialect.offboard_lead_s for v in self.vehicles))
        self.run_commands(
            {v: [v.dialect.enter_offboard()] for v in self.vehicles}, self.opt.takeoff_timeout_s, "enter offboard"
        )
        starts = self.plan.positions_m()[:, 0]

        def away() -> list[VehicleState]:
            return [
                v
                for v in self.vehicles
                if v.position_enu is None
                or v.velocity_enu is None
                or np.linalg.norm(v.position_enu - starts[v.index]) > self.opt.start_tolerance_m
                or np.linalg.norm(v.velocity_enu) > 0.3
            ]

        self.wait_until(
            lambda: not away(),
            self.opt.takeoff_timeout_s,
            "reach the start points",
            lambda: ", ".join(f"{v.id} {_dist(v, starts[v.index])} from its start" for v in away()),
        )

    def start_together(self) -> float:
        """Phase 6: plan time 0 is one common instant ``--start-lead`` ahead (monotonic s, returned);
        from then on every setpoint is the plan sampled at its deadline's plan time.

        Waits for nothing (``follow_plan`` waits for the start); recorded as the ``start`` event."""
        t0 = time.monotonic() + self.opt.start_lead_s
        self.call(lambda: self.stream.start_at(t0, self.plan.duration_s))
        self.event(
            "start",
            None,
            f"synchronised start in {self.opt.start_lead_s:.1f} s",
            t0_ns=clock.wall_ns_at(t0),
            rate_hz=self.opt.rate_hz,
            duration_s=self.plan.duration_s,
            settle_s=self.opt.settle_s,
        )
        self.say(f"start in {self.opt.start_lead_s:.1f} s; flying {self.plan.duration_s:.1f} s")
        return t0

    def follow_plan(self) -> None:
        """Phase 7: stream the plan until its end plus ``settle_s`` (1 s; the vehicles hold at their
        goals), then measure each vehicle's goal error. A show's formations are announced and
        recorded as the plan reaches and leaves each one.

        Waits the plan's duration. Failure: the watchdog aborts (silent vehicle, tracking error
        beyond ``--max-tracking-error``) and the next pause raises its ``FlightAborted``."""
        t0, plan_end = self.t0, self.plan_end
        assert t0 is not None and plan_end is not None, "start_together first"
        self.pause(max(0.0, t0 - time.monotonic()))
        self.watchdog.watch_tracking = True
        spans = self.plan.formations or []
        for f, span in enumerate(spans):
            for event, t_s in (("arrive", span.arrive_s), ("leave", span.leave_s)):
                self.pause(max(0.0, t0 + t_s - time.monotonic()))
                verb = "at" if event == "arrive" else "leaving"
                text = f"{verb} formation {f + 1} of {len(spans)}: {span.name}"
                self.rec.event(
                    clock.wall_ns_at(t0 + t_s),
                    "formation",
                    None,
                    text,
                    event=event,
                    index=f,
                    name=span.name,
                    plan_time_s=t_s,
                )
                self.say(text)
        self.pause(max(0.0, plan_end + self.opt.settle_s - time.monotonic()))
        self.watchdog.watch_tracking = False
        goals = self.plan.positions_m()[:, -1]
        for v in self.vehicles:
            if v.position_enu is not None:
                v.goal_error_m = float(np.linalg.norm(v.position_enu - goals[v.index]))
        self.event("info", None, "plan flown", goal_errors_m={v.id: v.goal_error_m for v in self.vehicles})

    def finish(self) -> None:
        """Phase 8: ``--on-finish land`` lands everyone in order (``landing.land_in_order``),
        ``hold`` leaves them at the goals in the autopilot's own hold (``landing.hold_in_place``).

        Waits until landed (``land_timeout_s``, 60 s) or holding. Failure: ``FlightAborted`` naming who
        did not land or hold."""
        if self.opt.on_finish == "land":
            land_in_order(self, self.vehicles)
            restore_after_landing(self)  # the vehicles' own parameters and fence again
        else:
            hold_in_place(self, self.vehicles, at_setpoint=True)

    def abort(self, reason: str) -> None:
        """Or else, the abort policy (the flight thread's half): everyone was braked to a hold at
        their position (by the watchdog, or now with ``reason``); after 1 s to settle, the vehicles
        in the air land in order (``--abort land``) or stay in the autopilot's hold (``hold``).

        Waits until they have landed or hold. Failure: ``FlightAborted`` (``fly`` appends it to
        the reason); Ctrl-C here leaves the vehicles to their fail-safes."""
        self._aborting = True
        if self.abort_reason is None:
            self.brake(reason)
        self.say(f"ABORT: {self.abort_reason}")
        airborne = [v for v in self.vehicles if v.armed and not v.landed and not v.lost]
        if not airborne:
            return
        self.pause(1.0)  # brake and settle at the hold points
        if self.opt.abort == "land":
            land_in_order(self, airborne)
        else:
            hold_in_place(self, airborne, at_setpoint=True)


#: How long a vehicle may stay on the ground after its take-off was accepted (PX4 and ArduCopter
#: leave the ground within a few seconds when they can; the take-off timeout is 60 s).
GROUND_AFTER_TAKEOFF_S = 15.0


def climb_failure(v: VehicleState, accepted: float, now: float | None = None) -> str:
    """Why ``v``, still below its start altitude, will not get there ('' while it may): disarmed,
    a flight sensor unhealthy, or on the ground ``GROUND_AFTER_TAKEOFF_S`` after the take-off was
    accepted (monotonic ``accepted``); with what the vehicle last warned about."""
    now = time.monotonic() if now is None else now
    if not v.armed:
        why = "disarmed before reaching its start altitude"
    elif sick := preflight.unhealthy_sensors(v):
        why = f"{' and '.join(sick)} unhealthy (SYS_STATUS) during the take-off"
    elif v.landed_state == M.MAV_LANDED_STATE_ON_GROUND and now - accepted > GROUND_AFTER_TAKEOFF_S:
        why = f"still on the ground {now - accepted:.0f} s after the take-off was accepted"
    else:
        return ""
    return why + preflight.said(v)


def _z(v: VehicleState) -> str:
    return "?" if v.position_enu is None else f"{v.position_enu[2]:.2f} m"


def _dist(v: VehicleState, p: np.ndarray) -> str:
    return "?" if v.position_enu is None else f"{np.linalg.norm(v.position_enu - p):.2f} m"


@contextmanager
def _signals_raise() -> Iterator[None]:
    """SIGTERM and SIGINT raise KeyboardInterrupt in the flight thread, so either runs the abort
    policy. SIGINT is set explicitly: a process started with SIGINT ignored (a background job of a
    shell without job control, e.g. ``nohup gs upload … &`` from a script) inherits SIG_IGN, and
    Python then leaves it ignored: ``kill -INT`` would not stop the flight."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_signal(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    old_term = signal.signal(signal.SIGTERM, on_signal)
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)


@contextmanager
def _prompt_switching() -> Iterator[Callable[[], None]]:
    """Hand the GIL over within 0.5 ms so the I/O thread keeps its deadlines; and keep the
    garbage collector's full passes short: everything that exists once the fleet is set up is
    moved out of its sight (``gc.freeze``), so a full collection in flight (it holds the
    interpreter for its whole length: 30 ms with 100 vehicles) only looks at what is new."""

    def settle_memory() -> None:
        gc.collect()
        gc.freeze()

    old = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    try:
        yield settle_memory
    finally:
        sys.setswitchinterval(old)
        gc.unfreeze()
