"""The recording's clock: wall-clock nanoseconds that never step.

A flight recording stamps every message with a wall-clock time, so that it can be lined up with
other logs; but the machine's wall clock can step (NTP, a suspended VM: seen here, several
seconds at once), and a recording whose times jump back or forward mid-flight tears: its
setpoints, states and events no longer line up. ``wall_ns`` is the wall clock read once, when
this module is first imported, advanced by the monotonic clock from then on:

    wall_ns() = wall_anchor_ns + (monotonic_ns() - monotonic_anchor_ns)

It agrees with ``time.time_ns()`` at the anchor and drifts from it only by the steps the wall
clock took since. ``wall_ns_at(mono_s)`` gives the same time for a ``time.monotonic()`` reading
(the setpoint clock keeps its deadlines in monotonic seconds). A child process that writes a
recording is handed the parent's time for its start (``start_ns``), so both stay on one clock.
"""

from __future__ import annotations

import time

_WALL_ANCHOR_NS = time.time_ns()
_MONO_ANCHOR_NS = time.monotonic_ns()
MONO_TO_WALL_NS = _WALL_ANCHOR_NS - _MONO_ANCHOR_NS
"""Add to ``time.monotonic_ns()`` to get ``wall_ns()``."""


def wall_ns() -> int:
    """Now, in wall-clock ns since the Unix epoch, advanced monotonically (module docstring)."""
    return time.monotonic_ns() + MONO_TO_WALL_NS


def wall_ns_at(mono_s: float) -> int:
    """The ``wall_ns`` of a ``time.monotonic()`` reading ``mono_s``."""
    return int(mono_s * 1e9) + MONO_TO_WALL_NS


def wall_s() -> float:
    """``wall_ns`` in seconds (MAVLink signing timestamps count from the wall clock)."""
    return wall_ns() / 1e9
