"""Guidance: what a vehicle is doing, turned into setpoints of its row of ``FleetDynamics``.

Five autopilot-neutral behaviours (``types.Behaviour``); the dialects choose between them
(a PX4 mode, an ArduCopter mode, a failsafe) and give the speeds:

- ``HOLD``: brake to zero velocity within the acceleration limit, then hold that point
  (on the ground: stay there), or hold a given point (``at``: the takeoff target).
- ``SETPOINT``: track the ground station's latest SET_POSITION_TARGET_* (offboard / guided).
- ``TAKEOFF``: climb vertically to ``target_down`` on a trapezoidal profile at the dialect's
  takeoff speed (``trapezoid_step``), then tell the dialect (``on_takeoff_complete``).
- ``LAND``: descend at the dialect's landing speed, hold x/y, touch down.
- ``RTL``: climb to ``return_down``, fly above home, land.

Armed state, ground contact and position are read from the dynamics row (the vehicle keeps
``dyn.armed`` in step with its own ``armed``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from groundstation.sim.dynamics import FleetDynamics
from groundstation.sim.types import Behaviour, Dialect, Setpoint

#: m/s^2: how hard a takeoff climb starts and stops
TAKEOFF_ACCEL_MPS2 = 1.0


class Guidance:
    """The current behaviour of vehicle ``row`` and its parameters; drives ``dyn``'s setpoints."""

    def __init__(self, dyn: FleetDynamics, row: int, dialect: Dialect):
        self.dyn = dyn
        self.row = row
        self.dialect = dialect
        self.behaviour = Behaviour.HOLD
        self._kw: dict[str, Any] = {}

    # state of the row ------------------------------------------------------
    @property
    def armed(self) -> bool:
        return bool(self.dyn.armed[self.row])

    @property
    def on_ground(self) -> bool:
        return bool(self.dyn.on_ground[self.row])

    @property
    def ground_down_m(self) -> float:
        return float(self.dyn.ground_down_m[self.row])

    @property
    def height_m(self) -> float:
        """Height above the ground below the vehicle (positive up)."""
        return self.ground_down_m - float(self.dyn.p[self.row, 2])

    # switching -------------------------------------------------------------
    def set(self, behaviour: Behaviour, ext_sp: Setpoint | None, **kw: Any) -> None:
        """Switch to ``behaviour``; ``ext_sp`` is the setpoint SETPOINT starts from (if any).

        ``kw``: HOLD ``at`` (a point, else where it stops); TAKEOFF ``target_down``; RTL
        ``return_down``.
        """
        d, i = self.dyn, self.row
        p = d.p[i]
        self.behaviour = behaviour
        self._kw = kw
        d.clear_setpoint(i)
        if behaviour is Behaviour.HOLD:
            at = kw.pop("at", None)
            if at is not None:  # hold a given point (e.g. the takeoff target)
                d.p_sp[i] = at
                kw["latched"] = True
            else:
                kw["latched"] = False
                d.v_sp[i] = 0.0
                self._maybe_latch_hold()
        elif behaviour is Behaviour.SETPOINT:
            if ext_sp is not None:
                self.write_setpoint(ext_sp)
            else:
                d.v_sp[i] = 0.0
        elif behaviour is Behaviour.TAKEOFF:
            kw["xy"] = p[:2].copy()
            kw["ramp_down"], kw["ramp_v"] = float(p[2]), 0.0
            d.p_sp[i] = (p[0], p[1], p[2])
        elif behaviour is Behaviour.LAND:
            kw["xy"] = p[:2].copy()
            d.p_sp[i, :2] = p[:2]
        elif behaviour is Behaviour.RTL:
            kw["phase"] = "climb"
            kw["xy"] = p[:2].copy()
            kw["return_down"] = min(float(p[2]), float(kw.get("return_down", p[2])))

    def write_setpoint(self, sp: Setpoint) -> None:
        d, i = self.dyn, self.row
        d.p_sp[i] = sp.p
        d.v_sp[i] = sp.v
        d.a_sp[i] = sp.a
        d.yaw_sp[i] = sp.yaw
        d.yaw_rate_sp[i] = sp.yaw_rate

    def _maybe_latch_hold(self) -> None:
        d, i = self.dyn, self.row
        speed = float(np.abs(d.v[i]).max())
        if speed < 0.3 or self.on_ground or not self.armed:
            p = d.p[i]
            d.p_sp[i] = p
            if self.on_ground:
                d.p_sp[i, 2] = self.ground_down_m
            d.v_sp[i] = np.nan
            self._kw["latched"] = True

    # flying ------------------------------------------------------------------
    def step(self, dt: float, home_ned: np.ndarray) -> None:
        """Per physics step: advance the current behaviour (``home_ned``: where RTL returns to)."""
        b = self.behaviour
        if b is Behaviour.SETPOINT:
            return
        if b is Behaviour.HOLD:
            if not self._kw.get("latched"):
                self._maybe_latch_hold()
        elif b is Behaviour.TAKEOFF:
            self._step_takeoff(dt)
        elif b is Behaviour.LAND:
            self._step_land()
        elif b is Behaviour.RTL:
            self._step_rtl(home_ned)

    def _step_takeoff(self, dt: float) -> None:
        d, i, kw = self.dyn, self.row, self._kw
        if not self.armed:
            d.p_sp[i] = d.p[i]
            kw["ramp_down"], kw["ramp_v"] = float(d.p[i, 2]), 0.0
            return
        target = kw["target_down"]
        accel = min(TAKEOFF_ACCEL_MPS2, float(d.a_max[i, 2]))
        pos, vel, acc = trapezoid_step(
            kw["ramp_down"], kw.get("ramp_v", 0.0), target, self.dialect.takeoff_speed_mps(), accel, dt
        )
        kw["ramp_down"], kw["ramp_v"] = pos, vel
        d.p_sp[i] = (kw["xy"][0], kw["xy"][1], pos)
        d.v_sp[i, 2] = vel
        d.a_sp[i, 2] = acc
        if pos == target and abs(float(d.p[i, 2]) - target) < 0.05 and abs(float(d.v[i, 2])) < 0.2:
            self.dialect.on_takeoff_complete(np.array([kw["xy"][0], kw["xy"][1], target]))

    def _step_land(self) -> None:
        d, i = self.dyn, self.row
        if self.on_ground:
            d.p_sp[i] = (d.p[i, 0], d.p[i, 1], self.ground_down_m)
            d.v_sp[i] = np.nan
        else:
            d.p_sp[i, :2] = self._kw["xy"]
            d.p_sp[i, 2] = np.nan
            d.v_sp[i] = (np.nan, np.nan, self.dialect.land_speed_mps(self.height_m))

    def _step_rtl(self, home_ned: np.ndarray) -> None:
        d, i, kw = self.dyn, self.row, self._kw
        rd = kw["return_down"]
        if kw["phase"] == "climb":
            d.p_sp[i] = (kw["xy"][0], kw["xy"][1], rd)
            if abs(float(d.p[i, 2]) - rd) < 0.3:
                kw["phase"] = "return"
        if kw["phase"] == "return":
            d.p_sp[i] = (home_ned[0], home_ned[1], rd)
            horiz = math.hypot(float(d.p[i, 0]) - home_ned[0], float(d.p[i, 1]) - home_ned[1])
            if horiz < 0.3 and float(np.abs(d.v[i]).max()) < 0.3:
                self.set(Behaviour.LAND, None)


def trapezoid_step(
    pos: float, vel: float, target: float, v_max: float, a_max: float, dt: float
) -> tuple[float, float, float]:
    """One step of a 1-D reference moving to ``target`` with |v| <= v_max, |a| <= a_max, arriving at rest.

    Returns the new (position, velocity, acceleration): a dynamically consistent setpoint (exact
    for constant acceleration over the step), so a vehicle following it with feed-forward neither
    lags nor overshoots. The braking speed accounts for the distance covered during the step, so
    the profile reaches ``target`` with zero velocity instead of stopping abruptly.
    """
    dist = target - pos
    if abs(dist) < 1e-9 and abs(vel) < 1e-9:
        return target, 0.0, 0.0
    s = 1.0 if dist > 0 else -1.0
    d, u = abs(dist), vel * s  # distance left and speed towards the target
    rhs = d - 0.5 * u * dt
    half = 0.5 * a_max * dt
    v_stop = -half + math.sqrt(half * half + 2.0 * a_max * rhs) if rhs > 0 else 0.0
    acc = max(-a_max, min(a_max, (min(v_max, v_stop) - u) / dt))
    u_new = u + acc * dt
    d_new = d - 0.5 * (u + u_new) * dt
    if d_new <= 1e-6:
        return target, 0.0, 0.0
    return target - s * d_new, s * u_new, s * acc
