"""``gs replay FLIGHT.mcap --live HOST:PORT [--speed X]``: a recording played into the live view.

``play_live`` serves a ``LiveServer`` (recording/live.py) with the recording's plan latched and
plays its decoded states (``/vehicles/<id>/state``), fixes and events into the same topics as a
live flight, in recorded order, ``speed`` times as fast as they were recorded. Messages keep
their recorded timestamps, so Foxglove shows the flight's own clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from groundstation.errors import InputError
from groundstation.recording import Flight
from groundstation.recording.live import LiveServer


def _timeline(flight: Flight) -> list[tuple[int, int, tuple]]:
    """Everything to play, sorted by time: (t_ns, kind, args); kind 0 state, 1 fix, 2 event."""
    start_ns = flight.start_ns or 0
    items: list[tuple[int, int, tuple]] = []
    for vid, tr in flight.vehicles.items():
        for k in range(tr.t_ns.size):
            v, sp = tr.velocity_mps[k], tr.setpoint_m[k]
            items.append(
                (
                    int(tr.t_ns[k]),
                    0,
                    (vid, tr.position_m[k], None if np.isnan(v).any() else v, None if np.isnan(sp).any() else sp),
                )
            )
        for k in range(tr.fix_t_s.size):
            items.append((start_ns + int(round(tr.fix_t_s[k] * 1e9)), 1, (vid, *tr.fix_lat_lon_alt[k])))
    for e in flight.events:
        items.append((int(e.t_ns), 2, (e.kind, e.vehicle_id, e.message, e.data)))
    items.sort(key=lambda item: (item[0], item[1]))
    return items


def open_live(live: tuple[str, int], flight: Flight) -> LiveServer:
    """The server, with the recording's plan latched at its start time."""
    return LiveServer(live[0], live[1], flight.plan, start_ns=flight.start_ns)


def play_live(
    flight: Flight, server: LiveServer, speed: float = 1.0, progress: Callable[[str], None] | None = None
) -> int:
    """Play ``flight`` into ``server`` at ``speed``; returns the number of messages played."""
    if not speed > 0:
        raise InputError(f"--speed: expected a factor > 0, got {speed}")
    items = _timeline(flight)
    if not items:
        return 0
    t_first = items[0][0]
    if progress:
        span_s = (items[-1][0] - t_first) / 1e9
        progress(f"playing {len(items)} messages ({span_s:.1f} s recorded) at {speed:g}x on {server.url}")
    wall0 = time.monotonic()
    for t_ns, kind, args in items:
        wait = wall0 + (t_ns - t_first) / 1e9 / speed - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        if kind == 0:
            server.position(args[0], t_ns, args[1], args[2], args[3])
        elif kind == 1:
            server.fix(args[0], t_ns, float(args[1]), float(args[2]), float(args[3]))
        else:
            server.event(t_ns, args[0], args[1], args[2], **args[3])
    time.sleep(2 * server.period_s)  # the last tick goes out before the server stops
    return len(items)
