"""What the ground station sends: the plan sampled exactly, in each vehicle's own frame.

``FleetSampler`` evaluates ``Trajectory.sample`` for the whole fleet at one time (one numpy
operation per setpoint tick). ``FrameTransform`` converts the mission's ENU into a vehicle's
local NED exactly once, at the MAVLink edge: when the mission has an ``origin`` and the vehicle
reports its EKF origin (GPS_GLOBAL_ORIGIN), both local frames are Cartesian tangent frames of the
same WGS-84 ellipsoid, so mission ENU -> vehicle NED is an exact rigid motion
``p_ned = A p_enu + b`` (rotation and offset computed once per vehicle through ECEF with
pymap3d); velocities and accelerations rotate with ``A``. Without a mission origin the mission
frame *is* each vehicle's local frame (``FrameTransform.swap``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.trajectory import Plan


def _ecef_rotation(lat_deg: float, lon_deg: float) -> np.ndarray:
    """R with ``enu = R @ (ecef - ecef_origin)`` at a geodetic origin (WGS-84 tangent frame)."""
    phi, lam = math.radians(lat_deg), math.radians(lon_deg)
    sp, cp, sl, cl = math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)
    return np.array([[-sl, cl, 0.0], [-sp * cl, -sp * sl, cp], [cp * cl, cp * sl, sp]])


_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class FrameTransform:
    """Mission ENU -> one vehicle's local NED: ``p_ned = A @ p_enu + b``, vectors ``A @ v``.

    ``A`` is orthonormal, so the inverse is ``p_enu = A.T @ (p_ned - b)``. The identity swap
    (``north = y, east = x, down = -z``) when the mission frame is the vehicle's local frame.
    """

    A: np.ndarray
    b: np.ndarray

    @classmethod
    def swap(cls) -> FrameTransform:
        return cls(_ENU_TO_NED.copy(), np.zeros(3))

    @classmethod
    def between(cls, mission_origin, vehicle_origin) -> FrameTransform:
        """Exact on WGS-84: mission ENU about ``mission_origin`` -> NED about ``vehicle_origin``."""
        import pymap3d

        if (float(mission_origin.lat_deg), float(mission_origin.lon_deg), float(mission_origin.alt_m)) == (
            float(vehicle_origin.lat_deg),
            float(vehicle_origin.lon_deg),
            float(vehicle_origin.alt_m),
        ):
            return cls.swap()
        ra = _ecef_rotation(mission_origin.lat_deg, mission_origin.lon_deg)
        rb = _ecef_rotation(vehicle_origin.lat_deg, vehicle_origin.lon_deg)
        xa = np.array(pymap3d.geodetic2ecef(mission_origin.lat_deg, mission_origin.lon_deg, mission_origin.alt_m))
        xb = np.array(pymap3d.geodetic2ecef(vehicle_origin.lat_deg, vehicle_origin.lon_deg, vehicle_origin.alt_m))
        rot = rb @ ra.T
        return cls(_ENU_TO_NED @ rot, _ENU_TO_NED @ (rb @ (xa - xb)))

    def to_ned(self, p_enu) -> np.ndarray:
        return self.A @ np.asarray(p_enu, float) + self.b

    def vector_to_ned(self, v_enu) -> np.ndarray:
        return self.A @ np.asarray(v_enu, float)

    def to_enu(self, p_ned) -> np.ndarray:
        return self.A.T @ (np.asarray(p_ned, float) - self.b)

    def vector_to_enu(self, v_ned) -> np.ndarray:
        return self.A.T @ np.asarray(v_ned, float)


class FleetSampler:
    """``Trajectory.sample`` for every vehicle of a plan at one time, in one numpy operation.

    Same arithmetic as ``Trajectory.sample`` (``p = p_k + v_k tau + a_k tau^2 / 2``, ``v = v_k +
    a_k tau``, ``a = a_k``; at the goal after ``T``), so the results are identical to the
    per-vehicle call; the fleet call costs what one call does. Before 0 the vehicle is at rest at
    its start and the acceleration is zero too (plans have ``a_0 = 0`` anyway, DESIGN.md).
    """

    def __init__(self, plan: Plan):
        self.step_s = plan.step_s
        self.K = plan.trajectories[0].num_steps
        self.P = plan.positions_m()
        self.V = plan.velocities_mps()
        self.A_held = plan.accelerations_mps2().copy()  # held: zero at the goal (k = K)
        self.A_held[:, -1] = 0.0
        self._P, self._V, self._A = self.P.tolist(), self.V.tolist(), self.A_held.tolist()

    def _step(self, t_s: float) -> tuple[int, float]:
        """Step ``k`` holding ``t_s`` and the time ``tau`` into it (0 before the start and at the goal)."""
        h, K = self.step_s, self.K
        k = min(max(int(math.floor(t_s / h + 1e-12)), 0), K)
        tau = 0.0 if (t_s < 0 or k == K) else min(max(t_s - k * h, 0.0), h)
        return k, tau

    def position(self, row: int, t_s: float) -> tuple[float, float, float]:
        """Position only, of one vehicle, as Python floats (the same arithmetic, per axis)."""
        k, tau = self._step(t_s)
        p, v, a = self._P[row][k], self._V[row][k], self._A[row][k]
        return (
            p[0] + v[0] * tau + 0.5 * a[0] * tau * tau,
            p[1] + v[1] * tau + 0.5 * a[1] * tau * tau,
            p[2] + v[2] * tau + 0.5 * a[2] * tau * tau,
        )

    def sample(self, t_s: float, rows=slice(None)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k, tau = self._step(t_s)
        a = self.A_held[rows, k]
        v0 = self.V[rows, k]
        p = self.P[rows, k] + v0 * tau + 0.5 * a * tau * tau
        v = v0 + a * tau
        if t_s < 0:  # at rest at the start: no feed-forward before the plan begins
            return p, v, np.zeros_like(a)
        return p, v, a.copy()
