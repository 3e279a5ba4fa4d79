"""When each vehicle sends its next telemetry message: one heap of due streams for the whole fleet.

A vehicle's streams are its ``intervals`` (message id -> seconds, None = off), set by its dialect's
defaults at boot and by MAV_CMD_SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM. Each change bumps the
stream's generation (``vehicle.stream_gen``) and ``reschedule`` pushes a new entry; entries of an
older generation are dropped when they come due, so a change takes effect at once. At boot the
first message of each stream comes at a random phase within its period (at most 0.25 s), so a big
fleet does not send in bursts; after a change the first one follows within 0.05 s. A message is
sent on time, or, if it could not be (no client yet, not available yet, such as HOME_POSITION
before the position estimate), tried again within 0.5 s.
"""

from __future__ import annotations

import heapq
import random
from collections.abc import Sequence
from typing import TYPE_CHECKING

from groundstation.sim import telemetry

if TYPE_CHECKING:
    from groundstation.sim.vehicle import SimVehicle

#: the shortest interval a stream runs at (200 Hz)
MIN_INTERVAL_S = 0.005


class StreamScheduler:
    """The fleet's heap of (due time, vehicle row, message id, stream generation)."""

    def __init__(self, rng: random.Random):
        self._rng = rng  # the fleet's one generator (the loss draws share it)
        self._heap: list[tuple[float, int, int, int, int]] = []  # (due, push order, row, msgid, gen)
        self._pushed = 0

    def _push(self, due: float, row: int, msgid: int, gen: int) -> None:
        self._pushed += 1
        heapq.heappush(self._heap, (due, self._pushed, row, msgid, gen))

    def reschedule(self, vehicle: SimVehicle, msgid: int, now: float, booting: bool) -> None:
        """``vehicle``'s stream ``msgid`` changed: schedule its first message (none if it is off)."""
        interval = vehicle.intervals.get(msgid)
        if interval is None:
            return
        interval = max(interval, MIN_INTERVAL_S)
        spread = min(interval, 0.25) if booting else min(interval, 0.05)
        self._push(now + self._rng.random() * spread, vehicle.row, msgid, vehicle.stream_gen[msgid])

    def send_due(self, now: float, vehicles: Sequence[SimVehicle]) -> None:
        """Send every message due by ``now`` and schedule the next one of its stream."""
        heap = self._heap
        while heap and heap[0][0] <= now:
            due, _, row, msgid, gen = heapq.heappop(heap)
            v = vehicles[row]
            if v.stream_gen.get(msgid) != gen:
                continue
            interval = v.intervals.get(msgid)
            if interval is None:
                continue
            interval = max(interval, MIN_INTERVAL_S)
            if telemetry.emit(v, msgid, now):
                nxt = due + interval
                if nxt <= now:
                    nxt = now + interval
            else:
                nxt = now + min(interval, 0.5)
            self._push(nxt, row, msgid, gen)
