"""The watchdog and the first half of the abort policy: what the I/O thread watches while flying.

It aborts (``brake``) when

- a vehicle has sent nothing for more than ``--link-timeout`` (checked every 100 ms from the
  first heartbeat on, ``watch_links``): before declaring it silent the socket is read once more,
  since frames waiting there mean this thread is behind, not the vehicle;
- a vehicle is more than ``--max-tracking-error`` from its setpoint (its position against the
  plan sampled at the time the position arrived) while the plan is flown (``watch_tracking``).

``brake`` is the abort's first half, in the same tick: every vehicle that is streamed or flying
is streamed a hold at its current position, at rest (the silent one too, at its last known
position, in case it still hears us), and ``abort_event`` wakes the flight thread, whose
``flight.Flight.abort`` then lands the others or leaves them in the autopilot's hold (``landing.py``).

It also keeps what the report says of the flight: each vehicle's tracking error (max, RMS) and
its closest approach to any other (mission metric, vertical scale included), and hands every
decoded position to the recording with the setpoint it was measured against.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from groundstation import clock
from groundstation.mavlink.link import LinkLoop
from groundstation.mavlink.options import FlightOptions
from groundstation.mavlink.recorder_process import Recorder
from groundstation.mavlink.stream import SetpointStream
from groundstation.mavlink.telemetry import VehicleState


class Watchdog:
    """Watches the fleet from the I/O thread (see the module docstring)."""

    def __init__(
        self,
        vehicles: list[VehicleState],
        stream: SetpointStream,
        options: FlightOptions,
        recorder: Recorder,
        record_period_s: float,
        vertical_scale: float = 1.0,
    ):
        self.vehicles = vehicles
        self.stream = stream
        self.opt = options
        self.rec = recorder
        self.record_period_s = record_period_s
        self.vscale = vertical_scale
        self.watch_links = False
        self.watch_tracking = False
        self.abort_reason: str | None = None
        self.abort_event = threading.Event()
        self._read_pending: Callable[[VehicleState], bool] = lambda v: False
        n = len(vehicles)
        self._pos_enu = np.full((n, 3), np.nan)  # latest estimates, row = vehicle index
        self._vel_enu = np.zeros((n, 3))
        self._pos_t = np.zeros(n)

    def start(self, loop: LinkLoop, read_pending: Callable[[VehicleState], bool]) -> None:
        """Check the links every 100 ms on ``loop``; ``read_pending(v)`` reads what waits for ``v``."""
        self._read_pending = read_pending
        loop.every(0.1, self.check_links, name="watchdog")

    # --- I/O thread -------------------------------------------------------------------------------
    def on_position(self, v: VehicleState, now: float, t_ns: int) -> None:
        """A new position of ``v`` (mission frame): its tracking error against the plan (aborts
        beyond ``--max-tracking-error``), kept for the closest approach, and recorded with its
        setpoint (decimated to ``record_period_s``)."""
        p = v.position_enu
        assert p is not None and v.velocity_enu is not None
        i = v.index
        self._pos_enu[i], self._vel_enu[i], self._pos_t[i] = p, v.velocity_enu, now
        sp = self.stream.setpoint_enu(v, now)
        t0 = self.stream.t0
        if self.watch_tracking and sp is not None and v.stream == "plan" and t0 is not None and now - t0 >= 0.0:
            err = math.dist(p, sp)
            v.err_max_m = max(v.err_max_m, err)
            v.err_sum_sq += err * err
            v.err_n += 1
            if err > self.opt.max_tracking_error_m:
                self.brake(
                    f"{v.id} strayed {err:.2f} m from its setpoint (more than "
                    f"--max-tracking-error {self.opt.max_tracking_error_m} m)",
                    v,
                )
        if now >= v.next_record_t:
            v.next_record_t = now + self.record_period_s
            self.rec.position(v.id, t_ns, p, v.velocity_enu, sp)

    def check_links(self, deadline: float) -> None:
        """Every 100 ms: a vehicle silent for more than ``--link-timeout`` aborts the flight."""
        if not self.watch_links:
            return
        now = time.monotonic()
        for v in self.vehicles:
            if v.lost or v.last_rx is None:
                continue
            silent = now - v.last_rx
            # the socket is the truth: if frames are waiting, this loop is behind, not the vehicle
            if silent > self.opt.link_timeout_s and self._read_pending(v):
                silent = time.monotonic() - v.last_rx
            if silent > self.opt.link_timeout_s:
                v.lost = True
                self.rec.event(
                    clock.wall_ns(), "error", v.id, f"{v.id}: link lost (silent for {silent:.1f} s)", silent_s=silent
                )
                self.brake(
                    f"{v.id} went silent for {silent:.1f} s (more than --link-timeout {self.opt.link_timeout_s} s)", v
                )

    def between_ticks(self, deadline: float) -> None:
        """Once a period, between the groups' deadlines: the closest approach."""
        if self.watch_tracking:
            self.closest_approach()

    def closest_approach(self) -> None:
        """Every vehicle's nearest neighbour now (mission metric), kept if it is the closest yet."""
        if len(self.vehicles) < 2:
            return
        # everyone at the same instant: each estimate moved on by its velocity since it arrived
        p = self._pos_enu + self._vel_enu * (time.monotonic() - self._pos_t)[:, None]
        for v in self.vehicles:
            if v.lost:
                p[v.index] = np.nan
        d = p[:, None, :] - p[None, :, :]
        d[..., 2] /= self.vscale
        dist = np.sqrt(np.einsum("ijk,ijk->ij", d, d))
        np.fill_diagonal(dist, np.inf)
        dist[np.isnan(dist)] = np.inf
        j = np.argmin(dist, axis=1)
        best = dist[np.arange(len(j)), j]
        for i in np.flatnonzero(best < np.array([v.closest_m for v in self.vehicles])):
            v = self.vehicles[i]
            v.closest_m, v.closest_to = float(best[i]), self.vehicles[j[i]].id

    def brake(self, reason: str, culprit: VehicleState | None = None) -> None:
        """Abort: brake everyone to a hold at their current position (I/O thread). Idempotent."""
        if self.abort_reason is not None:
            return
        self.abort_reason = reason
        self.watch_tracking = False
        self.stream.hold_here(
            [v for v in self.vehicles if v.stream is not None or (v.armed and not v.landed and not v.land_sent)]
        )
        self.rec.event(clock.wall_ns(), "abort", culprit.id if culprit else None, reason)
        self.abort_event.set()
