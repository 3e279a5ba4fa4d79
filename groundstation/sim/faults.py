"""Fault injection: what a bad link does to the loopback simulator's MAVLink (``gs sim`` options).

- ``--loss P``: each MAVLink message, in either direction, is dropped with probability P (per
  message, not per datagram; one ``random.Random(--seed)`` for the whole fleet).
- ``--latency-ms L``: every message is delivered L ms later, in both directions, in order.
- ``--silence ID@S`` (``Silence``): S s after vehicle ID is first armed (or after the start,
  ``ID@start+S``) its link dies for good: it sends nothing and hears nothing, and flies on alone.
- ``--duplicate P``: each message a vehicle sends, and each datagram it receives, arrives twice
  with probability P (the copy one physics step later, so in a datagram of its own).
- ``--reorder P``: each message a vehicle sends, and each datagram it receives, is held back
  ``REORDER_HOLD_S`` with probability P, so that the ones after it overtake it.
- ``--latency-spike MS`` (with ``--spike-rate HZ``, default 0.5): each vehicle's link stalls for
  MS ms at random instants (a Poisson process of that rate, per vehicle), in both directions:
  what is sent during a stall is delivered, in order, when it ends (a Wi-Fi retry burst or a
  bufferbloated router), so the extra latency of a message reaches MS ms.

Duplicates and reordering of what a vehicle receives apply to datagram links only (PX4's UDP):
a TCP stream (ArduPilot's) neither duplicates nor reorders. The new faults draw from their own
generator (``random.Random(f"{seed}:shape")``), so ``--loss`` draws the same sequence with or
without them; with none of them set, the timing is exactly the loss/latency path's.

``LinkFaults`` sits between the sockets and the vehicles: the fleet hands it every frame a
vehicle sends (``outbound``) and every chunk of bytes that arrives (``inbound``), asks it per
parsed message whether the message is lost (``lose_inbound``), releases what latency held back
(``release_due``) and applies the silences after each physics step (``apply_silences``).
``counts`` says what it did (``duplicated``, ``reordered``, ``spikes``, ``held_by_spike``).
"""

from __future__ import annotations

import heapq
import itertools
import random
import re
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from groundstation.errors import InputError
from groundstation.sim.transport import Link
from groundstation.sim.types import FleetStats

if TYPE_CHECKING:
    from groundstation.sim.vehicle import SimVehicle

#: delivers one chunk of received bytes, parsed with its connection's parser, to a vehicle
Deliver = Callable[["SimVehicle", Any, bytes], None]

#: How long a reordered message is held back: longer than a physics step (so later messages
#: overtake it) and than a 20 Hz setpoint period, shorter than anything a link timeout notices.
REORDER_HOLD_S = 0.06
#: When the copy of a duplicated message follows it: one physics step at 100 Hz.
DUPLICATE_GAP_S = 0.01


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
    def parse(cls, text: str) -> Silence:
        """``"uav3@4.0"`` (4 s after uav3 is first armed) or ``"uav3@start+4.0"`` (after the start)."""
        m = re.fullmatch(r"\s*([^@\s]+)@(start\+)?([0-9]*\.?[0-9]+)\s*", text)
        if m is None:
            raise InputError(f"--silence {text!r}: expected VEHICLE@SECONDS or VEHICLE@start+SECONDS")
        return cls(m.group(1), float(m.group(3)), "start" if m.group(2) else "arm")

    def __str__(self) -> str:
        return f"{self.vehicle}@{'start+' if self.since == 'start' else ''}{self.after_s:g}"


@dataclass(frozen=True)
class LinkShape:
    """Faults that reorder or hold messages (module docstring): ``duplicate`` and ``reorder``
    probabilities, stalls of ``spike_ms`` at ``spike_rate_hz`` per vehicle. Bad values raise
    ``InputError`` naming the option."""

    duplicate: float = 0.0
    reorder: float = 0.0
    spike_ms: float = 0.0
    spike_rate_hz: float = 0.5

    def __post_init__(self) -> None:
        for name, p in (("duplicate", self.duplicate), ("reorder", self.reorder)):
            if not 0.0 <= p < 1.0:
                raise InputError(f"--{name}: expected a probability in [0, 1), got {p}")
        if self.spike_ms < 0:
            raise InputError(f"--latency-spike: expected >= 0 ms, got {self.spike_ms}")
        if self.spike_rate_hz <= 0:
            raise InputError(f"--spike-rate: expected > 0 Hz, got {self.spike_rate_hz}")

    def __bool__(self) -> bool:
        return bool(self.duplicate or self.reorder or self.spike_ms)


class LinkFaults:
    """Loss, latency, duplicates, reordering and spikes on every vehicle's link, and the silences
    (see the module docstring)."""

    def __init__(
        self,
        *,
        loss: float,
        latency_s: float,
        rng: random.Random,
        stats: FleetStats,
        log: Callable[[str], None] | None,
        shape: LinkShape = LinkShape(),
        shape_rng: random.Random | None = None,
    ):
        self.loss = loss
        self.latency_s = latency_s
        self.set_shape(shape, shape_rng)
        self.silences: list[tuple[SimVehicle, Silence]] = []  # set by the fleet once its vehicles exist
        self.counts = {"duplicated": 0, "reordered": 0, "spikes": 0, "held_by_spike": 0}
        self._rng = rng
        self._stats = stats
        self._log = log
        self._out_q: deque[tuple[float, Link, bytes]] = deque()  # (due, link, frame)
        self._in_q: deque[tuple[float, SimVehicle, Any, bytes]] = deque()  # (due, vehicle, parser, bytes)
        # with shaping: heaps in due order (ties in arrival order)
        self._seq = itertools.count()
        self._out_h: list[tuple[float, int, Link, bytes]] = []
        self._in_h: list[tuple[float, int, SimVehicle, Any, bytes]] = []
        self._next_spike: dict[int, float] = {}  # vehicle row -> when its next stall starts
        self._spike_end: dict[int, float] = {}  # vehicle row -> when its current stall ends

    # --- shaping ------------------------------------------------------------------------------
    def set_shape(self, shape: LinkShape, rng: random.Random | None = None) -> None:
        """Duplicates, reordering and spikes from now on, drawn from ``rng`` (not the loss generator)."""
        self.duplicate, self.reorder = float(shape.duplicate), float(shape.reorder)
        self.spike_s, self.spike_rate_hz = float(shape.spike_ms) / 1000.0, float(shape.spike_rate_hz)
        #: any of the faults that reorder or hold messages beyond a constant latency
        self.shaped = bool(shape)
        self._shape_rng = rng if rng is not None else random.Random(0)

    def _held_until(self, vehicle: SimVehicle, now: float) -> float:
        """When something ``vehicle``'s link carries at ``now`` may leave: ``now``, or the end of a stall."""
        if not self.spike_s:
            return now
        row = vehicle.row
        nxt = self._next_spike.get(row)
        if nxt is None:
            nxt = self._next_spike[row] = now + self._shape_rng.expovariate(self.spike_rate_hz)
        while now >= nxt:
            end = nxt + self.spike_s
            self._spike_end[row] = end
            if end > now:
                self.counts["spikes"] += 1
            nxt = self._next_spike[row] = end + self._shape_rng.expovariate(self.spike_rate_hz)
        end = self._spike_end.get(row, 0.0)
        if end > now:
            self.counts["held_by_spike"] += 1
            return end
        return now

    def _copies(self, now_due: float, datagrams: bool) -> list[float]:
        """The due times of one message's copies: reordered (held back) and/or duplicated."""
        rng = self._shape_rng
        due = now_due
        if datagrams and self.reorder and rng.random() < self.reorder:
            due += REORDER_HOLD_S
            self.counts["reordered"] += 1
        if datagrams and self.duplicate and rng.random() < self.duplicate:
            self.counts["duplicated"] += 1
            return [due, due + DUPLICATE_GAP_S]
        return [due]

    # --- the fleet's calls --------------------------------------------------------------------
    def outbound(self, vehicle: SimVehicle, buf: bytes, now: float) -> None:
        """One encoded MAVLink frame leaving ``vehicle``: lost, delayed, or queued on its link."""
        if self.loss and self._rng.random() < self.loss:
            self._stats.packets_dropped_out += 1
            return
        self._stats.packets_out += 1
        if self.shaped:
            # what was due by now was released just before the fleet's streams ran: queueing a
            # message due now keeps the order
            for due in self._copies(self._held_until(vehicle, now) + self.latency_s, True):
                if due <= now:
                    vehicle.link.queue(buf)
                else:
                    heapq.heappush(self._out_h, (due, next(self._seq), vehicle.link, buf))
        elif self.latency_s:
            self._out_q.append((now + self.latency_s, vehicle.link, buf))
        else:
            vehicle.link.queue(buf)

    def inbound(self, vehicle: SimVehicle, parser: Any, data: bytes, now: float, deliver: Deliver) -> None:
        """Bytes that arrived for ``vehicle``: ignored if it is silenced, else delivered now or later."""
        if vehicle.link_down:
            return
        if self.shaped:  # everything via the heap: ``release_due`` follows in the same pass
            datagrams = bool(getattr(vehicle.link, "DATAGRAMS", False))
            for due in self._copies(self._held_until(vehicle, now) + self.latency_s, datagrams):
                heapq.heappush(self._in_h, (due, next(self._seq), vehicle, parser, data))
        elif self.latency_s:
            self._in_q.append((now + self.latency_s, vehicle, parser, data))
        else:
            deliver(vehicle, parser, data)

    def lose_inbound(self) -> bool:
        """Whether the next parsed incoming message is lost (counted)."""
        if self.loss and self._rng.random() < self.loss:
            self._stats.messages_dropped_in += 1
            return True
        return False

    @property
    def holding(self) -> bool:
        """Latency (or shaping) holds messages back."""
        return bool(self._in_q or self._out_q or self._in_h or self._out_h)

    def release_due(self, now: float, deliver: Deliver) -> None:
        """Deliver (and send) what latency held back until ``now``."""
        q_in = self._in_q
        while q_in and q_in[0][0] <= now:
            _, vehicle, parser, data = q_in.popleft()
            if not vehicle.link_down:
                deliver(vehicle, parser, data)
        q_out = self._out_q
        while q_out and q_out[0][0] <= now:
            _, link, buf = q_out.popleft()
            link.queue(buf)
        h_in = self._in_h
        while h_in and h_in[0][0] <= now:
            _, _, vehicle, parser, data = heapq.heappop(h_in)
            if not vehicle.link_down:
                deliver(vehicle, parser, data)
        h_out = self._out_h
        while h_out and h_out[0][0] <= now:
            _, _, link, buf = heapq.heappop(h_out)
            link.queue(buf)

    def apply_silences(self, now: float, start_time: float) -> None:
        """Take down the link of every vehicle whose silence is due."""
        for v, s in self.silences:
            if v.link_down:
                continue
            t0 = start_time if s.since == "start" else v.first_armed_at
            if t0 is not None and now >= t0 + s.after_s:
                v.link_down = True
                if self._log is not None:
                    self._log(f"{v.vehicle_id} (sysid {v.sysid}): silenced (--silence {s})")
