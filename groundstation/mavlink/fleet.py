"""The fleet of one flight: its vehicles, the backend that reaches them, and what the phases use.

``Fleet`` puts together, for one flight, the parts that each live in a module of their own: the
vehicles' state and its decoding (``telemetry.py``), the backend (``transport.Transport``:
``pymavlink_backend.PymavlinkTransport`` or ``mavsdk_backend.MavsdkTransport``), the setpoint
clock (``stream.py``), the watchdog (``watchdog.py``), the recording (``recorder_process.py``) and
the status on stderr (``status_view.py``). The phases of the flight (``flight.Flight``) are
written against what it offers the flight thread:

- ``call(fn)``: run ``fn`` in the I/O thread; every change to what is streamed goes through it;
- ``pause(s)`` and ``wait_until(cond, ...)``: wait, keeping the status fresh, and raise
  ``FlightAborted`` as soon as the watchdog has braked the fleet;
- ``run_commands(...)``: walk vehicles through their commands (``commands.py``) over the backend;
- ``event(...)``, ``say(...)``: the recording and the status; ``report()``: the report so far.

Threads: one ``link.LinkLoop`` thread (the backend's ``loop``) does all I/O for the fleet (receive,
GCS heartbeat at 1 Hz, setpoints at ``rate_hz`` on absolute deadlines, the watchdog every 100 ms);
the flight thread (the caller of ``flight.fly``) runs the phases, sends commands through the loop
and shows the status.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import IO, Any

from groundstation import clock
from groundstation.errors import FlightAborted, InputError
from groundstation.mavlink.autopilots import Command
from groundstation.mavlink.commands import run_commands
from groundstation.mavlink.options import FlightOptions, VehicleLink
from groundstation.mavlink.pymavlink_backend import PymavlinkTransport
from groundstation.mavlink.recorder_process import NullRecorder, QueuedRecorder, Recorder, RecorderProcess
from groundstation.mavlink.report import Check, FlightReport, StreamStats, flight_report
from groundstation.mavlink.setpoints import FleetSampler, FrameTransform
from groundstation.mavlink.status_view import StatusView
from groundstation.mavlink.stream import SEND_GROUP, SetpointStream
from groundstation.mavlink.telemetry import Telemetry, VehicleState
from groundstation.mavlink.transport import Transport
from groundstation.mavlink.watchdog import Watchdog
from groundstation.trajectory import Plan


class Fleet:
    """All vehicles of one flight, the backend and I/O loop serving them, and the services the
    phases use (see the module docstring).

    ``recorder``: a ``RecorderProcess`` (used as it is: it already ships records to its own
    process), any other recorder (its calls are handed to a writer thread, ``QueuedRecorder``) or
    None. ``transport``: the backend class. Opening the links may raise ``FlightAborted`` naming
    the vehicle that cannot be reached.
    """

    #: Vehicles per send group (``stream.SEND_GROUP``).
    SEND_GROUP = SEND_GROUP

    def __init__(
        self,
        plan: Plan,
        links: list[VehicleLink],
        options: FlightOptions,
        recorder: Any = None,
        signing_key: bytes | None = None,
        out: IO[str] | None = None,
        transport: type[Transport] = PymavlinkTransport,
    ):
        if len(links) != len(plan.ids):
            raise InputError("one connection per plan vehicle is needed")
        self.plan = plan
        self.mission = plan.mission
        self.opt = options
        self.rec: Recorder
        if recorder is None:
            self.rec = NullRecorder()
        elif isinstance(recorder, RecorderProcess):
            self.rec = recorder  # already non-blocking: records are shipped to its process
        else:
            self.rec = QueuedRecorder(recorder, self._next_deadline)
        self.out = out if out is not None else sys.stderr
        self.radius_m = float(getattr(self.mission, "radius_m", 0.0))
        self.vscale = float(getattr(self.mission, "vertical_scale", 1.0) or 1.0)
        self.origin = getattr(self.mission, "origin", None)
        self.signing = signing_key is not None
        self.vehicles = [VehicleState(i, link.vehicle_id, link.system_id, link.url) for i, link in enumerate(links)]
        self.stats = StreamStats()
        record_period_s = options.record_period_s(len(self.vehicles))
        self.stream = SetpointStream(self.vehicles, FleetSampler(plan), options.rate_hz, self.stats)
        self.watchdog = Watchdog(self.vehicles, self.stream, options, self.rec, record_period_s, self.vscale)
        self.telemetry = Telemetry(self.rec, self.origin, record_period_s, self.watchdog.on_position)
        self.transport = transport(self.vehicles, links, options, self.telemetry, self.rec, self.stats, signing_key)
        self.loop = self.transport.loop
        if self.origin is None:  # no geodetic origin: the mission frame is each vehicle's own, ENU
            for v in self.vehicles:
                v.transform = FrameTransform.swap()
        self.checks: list[Check] = []
        self._aborting = False  # the abort policy runs: pauses no longer raise
        self._status = StatusView(self.vehicles, self.stream, plan.duration_s, options.status, self.out)
        self._started = time.monotonic()

    # --- what the stream and the watchdog know ---------------------------------------------------
    @property
    def t0(self) -> float | None:
        """Monotonic s of plan time 0, once the start is set (``start_together``)."""
        return self.stream.t0

    @property
    def plan_end(self) -> float | None:
        return self.stream.plan_end

    @property
    def sampler(self) -> FleetSampler:
        return self.stream.sampler

    @property
    def group_grid(self) -> list[tuple[float, float, int]]:
        """Per send group ``(first deadline, period, size)``: its grid of deadlines."""
        return self.stream.group_grid

    @property
    def abort_reason(self) -> str | None:
        """Why the flight was aborted (the first reason only), or None."""
        return self.watchdog.abort_reason

    def _next_deadline(self) -> float | None:
        """The I/O loop's next deadline (monotonic s), read from any thread."""
        transport = getattr(self, "transport", None)
        return transport.loop.next_deadline() if transport is not None else None

    # --- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the I/O thread and its jobs: the backend's own, the watchdog, the setpoint clock."""
        self.loop.start()
        if self.opt.realtime:
            self.loop.call_and_wait(lambda: None)  # the thread has tried by now
            if self.loop.realtime_error:
                self.say(f"--realtime: not available ({self.loop.realtime_error}); normal priority")
        self.transport.start()
        self.watchdog.start(self.loop, self.transport.read_pending)
        self.stream.start(self.loop, self.transport, self.watchdog.between_ticks)

    def close(self) -> None:
        try:
            self._status.close()
            self.loop.stop()
            if isinstance(self.rec, QueuedRecorder):
                self.rec.close()
        finally:
            self.transport.close()

    # --- recording and status --------------------------------------------------------------------
    def event(self, kind: str, vehicle: VehicleState | None, message: str, **data: Any) -> None:
        """Record an event now; aborts and errors are also shown."""
        self.rec.event(clock.wall_ns(), kind, vehicle.id if vehicle else None, message, **data)
        if kind in ("abort", "error"):
            self.say(f"{kind}: {message}")

    def say(self, text: str) -> None:
        """A line of status (stderr)."""
        self._status.say(text)

    def report(self) -> FlightReport:
        """The flight's report as it stands (flown, aborted or a dry run)."""
        return flight_report(
            getattr(self.mission, "name", ""),
            self.vehicles,
            self.checks,
            self.abort_reason,
            self.opt.dry_run,
            self.stats,
            time.monotonic() - self._started,
            self.radius_m,
        )

    # --- the flight thread's services ------------------------------------------------------------
    def call(self, fn: Callable[[], object]) -> None:
        """Run ``fn`` in the I/O thread (changes to what is streamed go through here)."""
        try:
            self.loop.call_and_wait(fn, timeout_s=10.0)
        except TimeoutError:
            raise FlightAborted("the ground station's I/O thread stopped answering (overloaded?)") from None

    def pause(self, seconds: float) -> None:
        """Sleep in the flight thread, keeping the status fresh and noticing aborts."""
        end = time.monotonic() + seconds
        abort_event = self.watchdog.abort_event
        while True:
            self.loop.check()
            if self.abort_reason is not None and not self._aborting:
                raise FlightAborted(self.abort_reason)
            self._status.update()
            left = end - time.monotonic()
            if left <= 0:
                return
            if abort_event.is_set():
                time.sleep(min(left, 0.05))
            else:
                abort_event.wait(min(left, 0.05))

    def wait_until(
        self,
        cond: Callable[[], bool],
        timeout_s: float,
        what: str,
        pending: Callable[[], str],
        failed: Callable[[], str] | None = None,
    ) -> None:
        """Wait until ``cond()``; on timeout abort naming ``pending()`` (vehicles not there yet);
        at once when ``failed()`` says something (what can no longer come right)."""
        deadline = time.monotonic() + timeout_s
        while not cond():
            why = failed() if failed is not None else ""
            if why:
                raise FlightAborted(f"{what}: {why}")
            if time.monotonic() > deadline:
                raise FlightAborted(f"{what}: timed out after {timeout_s:.0f} s: {pending()}")
            self.pause(0.05)

    def run_commands(self, sequences: dict[VehicleState, list[Command]], timeout_s: float, what: str) -> None:
        """Walk each vehicle through its own commands until all have worked (``commands.run_commands``:
        retried every 0.7 s; one that has not after ``timeout_s`` aborts, naming it)."""
        run_commands(sequences, timeout_s, what, send=self.transport.send_command, pause=self.pause, event=self.event)

    def brake(self, reason: str) -> None:
        """Abort from the flight thread: the watchdog's brake, run in the I/O thread (idempotent)."""
        self.call(lambda: self.watchdog.brake(reason))
