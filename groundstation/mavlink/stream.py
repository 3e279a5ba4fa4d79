"""The setpoint clock: what each vehicle is sent at each deadline, and when the deadlines are.

Plan time 0 (``t0``, monotonic s) is one instant for the whole fleet. The fleet is split into
send groups of at most ``SEND_GROUP`` vehicles whose deadlines are spread evenly over the period
(group g of G at ``t_first + (k + g / G) / rate_hz``), each an absolute deadline on the I/O
thread (``link.LinkLoop.every``), so nothing drifts and no setpoint waits behind 199 others (one
``sendto`` costs ~10 us). At a group's deadline the transport sends each of its vehicles
``targets(deadline, group)``: the plan sampled exactly at that deadline's plan time (before
``t0``: its start point, at rest), or its hold point at rest, converted into the vehicle's own
local NED (``setpoints.FrameTransform``). What each vehicle is streamed (``VehicleState.stream``:
nothing, the plan, a hold) changes only in the I/O thread, through the methods below, and each
change bumps ``generation`` so that a transport drops what it had prepared in advance.

The statistics (``report.StreamStats``) count what was sent: ticks, setpoints, failures, the
send-time error of each tick and the deadlines a group skipped because it was a whole period
late (only while it was streaming).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from groundstation.mavlink.link import LinkLoop
from groundstation.mavlink.report import StreamStats
from groundstation.mavlink.setpoints import FleetSampler
from groundstation.mavlink.telemetry import VehicleState

#: Vehicles per send group (see the module docstring).
SEND_GROUP = 20

#: One vehicle's setpoint in its own local NED: ``(vehicle, position, velocity, acceleration)``.
Target = tuple[VehicleState, np.ndarray, np.ndarray, np.ndarray]


class SetpointSender(Protocol):
    """The transport's half: send a group's setpoints at its deadline (I/O thread)."""

    def stream_tick(self, stream: SetpointStream, group: int, deadline: float) -> None: ...


class SetpointStream:
    """The fleet's setpoint schedule and what each vehicle is streamed (see the module docstring)."""

    SEND_GROUP = SEND_GROUP

    def __init__(self, vehicles: list[VehicleState], sampler: FleetSampler, rate_hz: float, stats: StreamStats):
        self.vehicles = vehicles
        self.sampler = sampler
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        self.stats = stats
        self.t0: float | None = None  # monotonic s of plan time 0
        self.plan_end: float | None = None
        self.generation = 0
        self.groups: list[list[VehicleState]] = []
        self.group_rows: list[np.ndarray] = []
        #: Per send group ``(first deadline, period, size)``: its grid of deadlines.
        self.group_grid: list[tuple[float, float, int]] = []
        self._jobs: list = []
        self._seen_missed: dict[int, int] = {}

    def start(self, loop: LinkLoop, sender: SetpointSender, between: Callable[[float], None]) -> None:
        """Put each send group's deadlines on ``loop``, to be served by ``sender``; ``between`` runs
        once a period, halfway between the groups' deadlines."""
        period = self.period_s
        n = len(self.vehicles)
        count = max(1, math.ceil(n / SEND_GROUP))
        size = math.ceil(n / count)
        self.groups = [self.vehicles[g * size : (g + 1) * size] for g in range(count)]
        self.group_rows = [np.array([v.index for v in grp]) for grp in self.groups]
        self._seen_missed = {}
        t_first = time.monotonic() + 0.01
        self.group_grid = [(t_first + g * period / count, period, len(grp)) for g, grp in enumerate(self.groups)]
        self._jobs = [
            loop.every(period, self._tick_of(sender, g), start_s=t_first + g * period / count, name=f"stream{g}")
            for g in range(count)
        ]
        loop.every(period, between, start_s=t_first + period / 2, name="fleet")

    def _tick_of(self, sender: SetpointSender, group: int) -> Callable[[float], None]:
        """The job of send group ``group``: ``sender`` serves each of its deadlines."""
        return lambda deadline: sender.stream_tick(self, group, deadline)

    # --- what to send (I/O thread) ----------------------------------------------------------------
    def targets(self, deadline: float, group: int = 0) -> list[Target]:
        """What each streamed vehicle of send group ``group`` should be doing at ``deadline``, in
        its own local NED: ``(vehicle, p, v, a)`` — the plan sampled exactly at plan time
        ``deadline - t0`` (its start point before the start), or its hold point at rest."""
        vehicles = self.groups[group]
        if not any(v.stream is not None for v in vehicles):
            return []
        t_plan = deadline - self.t0 if self.t0 is not None else -1.0
        p_all, v_all, a_all = self.sampler.sample(t_plan, self.group_rows[group])
        out: list[Target] = []
        zero = np.zeros(3)
        for j, v in enumerate(vehicles):
            if v.stream is None or v.autopilot is None or v.transform is None:
                continue
            if v.stream == "hold":
                if v.hold_ned is not None:
                    out.append((v, v.hold_ned, zero, zero))
            else:
                tf = v.transform
                out.append((v, tf.to_ned(p_all[j]), tf.vector_to_ned(v_all[j]), tf.vector_to_ned(a_all[j])))
        return out

    def setpoint_enu(self, v: VehicleState, now: float) -> tuple[float, float, float] | np.ndarray | None:
        """Where ``v`` is being sent at ``now``, in the mission frame (None: nowhere)."""
        if v.stream == "plan" and self.t0 is not None:
            return self.sampler.position(v.index, now - self.t0)
        if v.stream == "hold" and v.hold_ned is not None and v.transform is not None:
            return v.transform.to_enu(v.hold_ned)
        return None

    # --- accounting (I/O thread, called by the transport's ``stream_tick``) -----------------------
    def count_missed(self, group: int, streaming: bool) -> None:
        """Deadlines this group's job skipped since last time; they count only while streaming."""
        job = self._jobs[group] if group < len(self._jobs) else None
        if job is None:
            return
        new = job.missed - self._seen_missed.get(group, 0)
        self._seen_missed[group] = job.missed
        if streaming:
            self.stats.missed += new

    def record_tick(self, deadline: float, first: float | None, last: float | None, sent: int) -> None:
        """One tick served: ``sent`` setpoints, the first and the last sent at these times."""
        st = self.stats
        st.setpoints_sent += sent
        st.ticks += 1
        if first is not None and last is not None:
            st.deadlines_s.append(deadline)
            st.sent_per_tick.append(sent)
            st.first_error_s.append(first - deadline)
            st.last_error_s.append(last - deadline)

    # --- what each vehicle is streamed (I/O thread: the flight thread goes through ``call``) -------
    def restream(self) -> None:
        """What is streamed changed: whatever was prepared for the next deadline is stale."""
        self.generation += 1

    def stream_plan(self, vehicles: Sequence[VehicleState]) -> None:
        """Stream the plan to ``vehicles`` (before ``t0`` that is their start point, at rest)."""
        for v in vehicles:
            v.stream = "plan"
        self.restream()

    def hold_here(self, vehicles: Sequence[VehicleState]) -> None:
        """Brake ``vehicles``: stream each a hold at its current position, at rest."""
        for v in vehicles:
            if v.position_ned is not None:
                v.hold_ned, v.stream = v.position_ned.copy(), "hold"
        self.restream()

    def stop(self, vehicles: Sequence[VehicleState]) -> None:
        """Stream nothing more to ``vehicles`` (they are in the autopilot's hold or landing)."""
        for v in vehicles:
            v.stream = None
        self.restream()

    def start_at(self, t0: float, duration_s: float) -> None:
        """Plan time 0 is ``t0`` (monotonic s); the plan ends ``duration_s`` later."""
        self.t0 = t0
        self.plan_end = t0 + duration_s
        self.restream()
