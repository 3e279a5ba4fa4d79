"""Point-mass dynamics and the tracking controller of the loopback simulator, for a whole fleet.

Each vehicle is a double integrator in its own local NED frame (metres, about its EKF origin),
stepped with a fixed step ``dt``. The controller is the cascade of a multicopter position
controller (PX4 ``mc_pos_control`` / ArduPilot ``AC_PosControl`` in spirit), per axis:

    v_ref = sat_v( v_ff + K_p (p_sp - p) )          position loop  (skipped if p_sp unused)
    a     = sat_a( a_ff + K_v (v_ref - v) )         velocity loop  (skipped if p_sp and v_sp unused)
    v'    = sat_v( v + a dt ),   p' = p + (v + v') dt / 2

``sat_v`` / ``sat_a`` clip each axis to the mission's velocity / acceleration limits. A setpoint
component that is NaN is not used (MAVLink ``type_mask`` semantics), so a velocity-only setpoint
flies that velocity, an acceleration-only one is pure feed-forward, and a position + velocity +
acceleration setpoint tracks a dynamically consistent trajectory exactly between updates. An axis
with nothing set brakes to zero velocity. Constant ``a`` over a step integrates exactly, like the
plan's own ``p[k+1] = p[k] + h v[k] + h^2/2 a[k]``.

The ground is the plane ``down = ground_down_m`` of each vehicle: a vehicle on it that is not
commanded upwards stays put (no sliding); a disarmed vehicle has no thrust and falls.

All state is numpy arrays over the fleet (row i = vehicle i), so one step costs the same few
dozen array operations for 1 or 200 vehicles. Pure numerics: no I/O, no time source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class ControllerGains:
    """Cascaded P / P gains (1/s), defaults close to PX4's MPC_XY_P, MPC_XY_VEL_P_ACC, MPC_Z_*.

    Position-only setpoints therefore lag a moving target by about ``v / position_p`` (a real
    multicopter does too); feed-forward velocity and acceleration remove the lag.
    """

    position_p_xy: float = 0.95
    position_p_z: float = 1.0
    velocity_p_xy: float = 1.8
    velocity_p_z: float = 4.0
    yaw_p: float = 2.8
    yaw_rate_max_rad_s: float = math.radians(60.0)


def _per_axis(value, n: int) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(3, float(a))
    return np.broadcast_to(a, (n, 3)).astype(float)


class FleetDynamics:
    """State and setpoints of ``n`` vehicles (NED: column 0 north, 1 east, 2 down).

    Setpoint arrays (``p_sp``, ``v_sp``, ``a_sp``: (n, 3); ``yaw_sp``, ``yaw_rate_sp``: (n,))
    hold NaN where a component is not used. ``armed`` (n,) gates thrust.
    """

    def __init__(
        self,
        position_ned_m,
        *,
        velocity_max_mps,
        acceleration_max_mps2,
        ground_down_m=None,
        gains: ControllerGains = ControllerGains(),
    ):
        p = np.array(position_ned_m, dtype=float).reshape(-1, 3)
        n = p.shape[0]
        self.n = n
        self.gains = gains
        self.p = p
        self.v = np.zeros((n, 3))
        self.a = np.zeros((n, 3))
        self.yaw = np.zeros(n)
        self.yaw_rate = np.zeros(n)
        self.p_sp = np.full((n, 3), np.nan)
        self.v_sp = np.full((n, 3), np.nan)
        self.a_sp = np.full((n, 3), np.nan)
        self.yaw_sp = np.full(n, np.nan)
        self.yaw_rate_sp = np.full(n, np.nan)
        self.armed = np.zeros(n, dtype=bool)
        self.v_max = _per_axis(velocity_max_mps, n)
        self.a_max = _per_axis(acceleration_max_mps2, n)
        self.ground_down_m = (
            np.asarray(ground_down_m, dtype=float).reshape(n) if ground_down_m is not None else p[:, 2].copy()
        )
        self.on_ground = self.p[:, 2] >= self.ground_down_m - 1e-3
        self._kp = np.array([gains.position_p_xy, gains.position_p_xy, gains.position_p_z])
        self._kv = np.array([gains.velocity_p_xy, gains.velocity_p_xy, gains.velocity_p_z])

    def clear_setpoint(self, i: int) -> None:
        self.p_sp[i] = np.nan
        self.v_sp[i] = np.nan
        self.a_sp[i] = np.nan
        self.yaw_sp[i] = np.nan
        self.yaw_rate_sp[i] = np.nan

    def step(self, dt: float) -> None:
        """Advance every vehicle by ``dt`` seconds."""
        p, v = self.p, self.v
        use_p = ~np.isnan(self.p_sp)
        use_v = ~np.isnan(self.v_sp)
        use_a = ~np.isnan(self.a_sp)
        v_ref = np.where(use_p, self._kp * (np.where(use_p, self.p_sp, 0.0) - p), 0.0)
        v_ref += np.where(use_v, self.v_sp, 0.0)
        np.clip(v_ref, -self.v_max, self.v_max, out=v_ref)
        # velocity loop where a position or velocity is set, or where nothing at all is set (brake)
        vel_loop = use_p | use_v | ~use_a
        a = np.where(vel_loop, self._kv * (v_ref - v), 0.0)
        a += np.where(use_a, self.a_sp, 0.0)
        np.clip(a, -self.a_max, self.a_max, out=a)
        # no thrust when disarmed: free fall (horizontal velocity kept)
        if not self.armed.all():
            off = ~self.armed
            a[off] = 0.0
            a[off, 2] = GRAVITY_MPS2
        # keep |v| within the limit over the step: clip a so that v + a dt stays in the box
        armed_rows = self.armed[:, None]
        a = np.where(armed_rows, np.clip(a, (-self.v_max - v) / dt, (self.v_max - v) / dt), a)
        # on the ground and not climbing: stays put
        ground = self.ground_down_m
        resting = (p[:, 2] >= ground - 1e-6) & (a[:, 2] >= 0.0)
        if resting.any():
            a[resting] = 0.0
            v[resting] = 0.0
        v_new = v + a * dt
        p += (v + v_new) * (0.5 * dt)
        v[:] = v_new
        # ground contact
        below = p[:, 2] >= ground
        if below.any():
            p[below, 2] = ground[below]
            v[below] = 0.0
        self.a = a
        self.on_ground = p[:, 2] >= ground - 1e-3
        self._step_yaw(dt)

    def _step_yaw(self, dt: float) -> None:
        g = self.gains
        has_yaw = ~np.isnan(self.yaw_sp)
        err = np.where(
            has_yaw, np.remainder(np.where(has_yaw, self.yaw_sp, 0.0) - self.yaw + math.pi, 2 * math.pi) - math.pi, 0.0
        )
        rate = np.where(has_yaw, g.yaw_p * err, 0.0)
        rate += np.where(np.isnan(self.yaw_rate_sp), 0.0, np.nan_to_num(self.yaw_rate_sp))
        np.clip(rate, -g.yaw_rate_max_rad_s, g.yaw_rate_max_rad_s, out=rate)
        rate[self.on_ground | ~self.armed] = 0.0
        self.yaw_rate = rate
        self.yaw = np.remainder(self.yaw + rate * dt + math.pi, 2 * math.pi) - math.pi

    def attitude(self, i: int) -> tuple[float, float]:
        """(roll, pitch) in rad a multicopter would fly to produce the horizontal acceleration of row i."""
        an, ae = float(self.a[i, 0]), float(self.a[i, 1])
        c, s = math.cos(self.yaw[i]), math.sin(self.yaw[i])
        fwd, right = c * an + s * ae, -s * an + c * ae
        return math.atan2(right, GRAVITY_MPS2), -math.atan2(fwd, GRAVITY_MPS2)
