"""Fault injection: what a bad link does to the loopback simulator's MAVLink (``gs sim`` options).

- ``--loss P``: each MAVLink message, in either direction, is dropped with probability P (per
  message, not per datagram; one ``random.Random(--seed)`` for the whole fleet).
- ``--latency-ms L``: every message is delivered L ms later, in both directions, in order.
- ``--silence ID@S`` (``Silence``): S s after vehicle ID is first armed (or after the start,
  ``ID@start+S``) its link dies for good: it sends nothing and hears nothing, and flies on alone.

``LinkFaults`` sits between the sockets and the vehicles: the fleet hands it every frame a
vehicle sends (``outbound``) and every chunk of bytes that arrives (``inbound``), asks it per
parsed message whether the message is lost (``lose_inbound``), releases what latency held back
(``release_due``) and applies the silences after each physics step (``apply_silences``).
"""

from __future__ import annotations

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


class LinkFaults:
    """Loss and latency on every vehicle's link, and the silences (see the module docstring)."""

    def __init__(
        self, *, loss: float, latency_s: float, rng: random.Random, stats: FleetStats, log: Callable[[str], None] | None
    ):
        self.loss = loss
        self.latency_s = latency_s
        self.silences: list[tuple[SimVehicle, Silence]] = []  # set by the fleet once its vehicles exist
        self._rng = rng
        self._stats = stats
        self._log = log
        self._out_q: deque[tuple[float, Link, bytes]] = deque()  # (due, link, frame)
        self._in_q: deque[tuple[float, SimVehicle, Any, bytes]] = deque()  # (due, vehicle, parser, bytes)

    def outbound(self, vehicle: SimVehicle, buf: bytes, now: float) -> None:
        """One encoded MAVLink frame leaving ``vehicle``: lost, delayed, or queued on its link."""
        if self.loss and self._rng.random() < self.loss:
            self._stats.packets_dropped_out += 1
            return
        self._stats.packets_out += 1
        if self.latency_s:
            self._out_q.append((now + self.latency_s, vehicle.link, buf))
        else:
            vehicle.link.queue(buf)

    def inbound(self, vehicle: SimVehicle, parser: Any, data: bytes, now: float, deliver: Deliver) -> None:
        """Bytes that arrived for ``vehicle``: ignored if it is silenced, else delivered now or later."""
        if vehicle.link_down:
            return
        if self.latency_s:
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
        """Latency holds messages back."""
        return bool(self._in_q or self._out_q)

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
