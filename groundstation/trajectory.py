"""Plans and trajectories: piecewise-constant acceleration, exact integration and exact sampling.

A trajectory has K + 1 samples ``t_k = k h``. The acceleration ``a_k`` is held constant on
``[t_k, t_k+1)``; positions and velocities are its exact integrals (the seed report's eqs. 1-2)::

    v[k+1] = v[k] + h a[k]
    p[k+1] = p[k] + h v[k] + h^2 / 2 a[k]

so between samples the path is the quadratic ``p(t_k + tau) = p_k + v_k tau + a_k tau^2 / 2``,
``0 <= tau < h``, and can be sampled (or checked) exactly at any time. ``a[K]`` is stored as zero:
the vehicle hovers at its goal from ``t_K`` on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from groundstation.arrays import FloatArray, IntArray
from groundstation.mission import Mission
from groundstation.show import Show

PLAN_FORMAT = "groundstation.plan.v1"


def integrate(
    start_m: ArrayLike, velocity0_mps: ArrayLike, acceleration_mps2: ArrayLike, step_s: float
) -> tuple[FloatArray, FloatArray]:
    """Exact double-integrator rollout (eqs. 1-2) of one vehicle: ``integrate_fleet`` for a fleet
    of one. ``acceleration_mps2`` is (K, 3): one acceleration per interval. Returns positions and
    velocities, each (K + 1, 3)."""
    p, v = integrate_fleet(
        np.asarray(start_m, float)[None],
        np.asarray(acceleration_mps2, float)[None],
        step_s,
        np.asarray(velocity0_mps, float)[None],
    )
    return p[0], v[0]


def integrate_fleet(
    starts_m: ArrayLike, acceleration_mps2: ArrayLike, step_s: float, velocities0_mps: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray]:
    """Exact double-integrator rollout (eqs. 1-2) of every vehicle at once: ``acceleration_mps2``
    (N, K, 3), ``starts_m`` (N, 3), initial velocities (N, 3) or at rest. Returns positions and
    velocities, each (N, K + 1, 3). Uses cumulative sums along each vehicle, so it is exact up to
    float rounding."""
    a = np.asarray(acceleration_mps2, dtype=float)
    h = float(step_s)
    N, K, _ = a.shape
    v0 = np.zeros((N, 3)) if velocities0_mps is None else np.asarray(velocities0_mps, float)
    starts = np.asarray(starts_m, float)
    v = np.empty((N, K + 1, 3))
    v[:, 0] = v0
    v[:, 1:] = v0[:, None, :] + h * np.cumsum(a, axis=1)
    p = np.empty_like(v)
    p[:, 0] = starts
    p[:, 1:] = starts[:, None, :] + np.cumsum(h * v[:, :-1] + 0.5 * h * h * a, axis=1)
    return p, v


@dataclass
class Trajectory:
    """One vehicle's plan: samples at ``t_k = k * step_s``, ``k = 0..K`` (DESIGN.md plan schema)."""

    vehicle_id: str
    step_s: float
    position_m: FloatArray  # (K+1, 3) ENU
    velocity_mps: FloatArray  # (K+1, 3)
    acceleration_mps2: FloatArray  # (K+1, 3); row k held on [t_k, t_k+1), last row zero

    @property
    def num_steps(self) -> int:
        return int(self.position_m.shape[0]) - 1

    @property
    def duration_s(self) -> float:
        return self.num_steps * self.step_s

    @property
    def t_s(self) -> FloatArray:
        return np.arange(self.num_steps + 1, dtype=np.float64) * self.step_s

    @classmethod
    def from_accelerations(
        cls,
        vehicle_id: str,
        start_m: ArrayLike,
        acceleration_mps2: ArrayLike,
        step_s: float,
        velocity0_mps: ArrayLike = (0.0, 0.0, 0.0),
    ) -> Trajectory:
        """Build a trajectory from K interval accelerations by exact integration."""
        a = np.asarray(acceleration_mps2, dtype=float).reshape(-1, 3)
        p, v = integrate(np.asarray(start_m, float), np.asarray(velocity0_mps, float), a, step_s)
        acc = np.vstack([a, np.zeros((1, 3))])
        return cls(vehicle_id, float(step_s), p, v, acc)

    def sample(self, t_s: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Exact position, velocity and acceleration at time(s) ``t_s``.

        Within ``[t_k, t_k+1)``: ``p = p_k + v_k tau + a_k tau^2 / 2``, ``v = v_k + a_k tau``,
        ``a = a_k``. Before 0 the vehicle rests at its start, after ``T`` at its goal.
        Scalar ``t_s`` gives (3,) arrays; an array of n times gives (n, 3) arrays.
        """
        t = np.asarray(t_s, dtype=float)
        scalar = t.ndim == 0
        t = np.atleast_1d(t)
        h = self.step_s
        K = self.num_steps
        k: IntArray = np.clip(np.floor(t / h + 1e-12).astype(int), 0, K)
        tau = np.clip(t - k * h, 0.0, h)[:, None]
        tau[t < 0] = 0.0
        tau[k == K] = 0.0
        a = self.acceleration_mps2[k]
        v0 = self.velocity_mps[k]
        p = self.position_m[k] + v0 * tau + 0.5 * a * tau * tau
        v = v0 + a * tau
        a = a.copy()
        a[(k == K) | (t < 0)] = 0.0  # at rest: no feed-forward before the start or after the goal
        if scalar:
            return p[0], v[0], a[0]
        return p, v, a


@dataclass(frozen=True)
class FormationSpan:
    """When a show's fleet holds a formation: from ``arrive_s`` to ``leave_s``, vehicle ``i``
    (in file order) at rest at point ``assignment[i]`` of the formation's ``points_m``."""

    name: str
    arrive_s: float
    leave_s: float
    assignment: tuple[int, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "arrive_s": self.arrive_s,
            "leave_s": self.leave_s,
            "assignment": [int(i) for i in self.assignment],
        }


@dataclass
class Plan:
    """A fleet plan: one trajectory per mission vehicle, in mission order, plus how it was found.

    ``stats`` holds solver statistics (``iterations`` is a list of per-SCP-iteration dicts with
    ``iteration``, ``objective``, ``max_violation_m``, ``trust_region_m``, ``time_s``).
    ``assignment[i]`` is the index of the mission goal vehicle ``i`` flies to (identity unless the
    mission has ``assign_goals``).

    A show's plan (planning/show.py) is one plan over the whole show: ``show`` is the
    ``groundstation.show.Show``, ``formations`` when each formation is held, and ``mission`` the
    show as one mission (its starts, the last formation's points as goals, its whole duration).
    """

    mission: Mission
    trajectories: list[Trajectory]
    stats: dict[str, Any] = field(default_factory=dict)  # JSON-like: it goes into the plan file
    assignment: list[int] | None = None
    show: Show | None = None
    formations: list[FormationSpan] | None = None

    @property
    def step_s(self) -> float:
        return self.trajectories[0].step_s

    @property
    def duration_s(self) -> float:
        return self.trajectories[0].duration_s

    @property
    def ids(self) -> list[str]:
        return [tr.vehicle_id for tr in self.trajectories]

    def positions_m(self) -> FloatArray:
        """All sample positions, (N, K+1, 3)."""
        return np.stack([tr.position_m for tr in self.trajectories])

    def velocities_mps(self) -> FloatArray:
        return np.stack([tr.velocity_mps for tr in self.trajectories])

    def accelerations_mps2(self) -> FloatArray:
        return np.stack([tr.acceleration_mps2 for tr in self.trajectories])

    def effort(self) -> float:
        """Control effort ``sum_i sum_k ||a_i[k]||^2 * h`` (the integral of ``||a||^2`` over time)."""
        a = self.accelerations_mps2()[:, :-1]
        return float(np.sum(a * a) * self.step_s)

    def to_json(self) -> dict[str, Any]:
        """The ``groundstation.plan.v1`` export (DESIGN.md), with ``formations`` for a show."""
        t = [round(x, 9) for x in self.trajectories[0].t_s.tolist()]
        doc: dict[str, Any] = {
            "format": PLAN_FORMAT,
            "mission": self.mission.name,
            "frame": "ENU",
            "step_s": self.step_s,
            "duration_s": self.duration_s,
            "vehicles": [
                {
                    "id": tr.vehicle_id,
                    "t_s": t,
                    "position_m": tr.position_m.tolist(),
                    "velocity_mps": tr.velocity_mps.tolist(),
                    "acceleration_mps2": tr.acceleration_mps2.tolist(),
                }
                for tr in self.trajectories
            ],
        }
        if self.formations is not None:
            doc["formations"] = [f.to_json() for f in self.formations]
        return doc


def trajectories_from_json(data: dict[str, Any]) -> list[Trajectory]:
    """Trajectories from a ``groundstation.plan.v1`` mapping (inverse of ``Plan.to_json``)."""
    step = float(data["step_s"])
    return [
        Trajectory(
            vehicle_id=str(v["id"]),
            step_s=step,
            position_m=np.asarray(v["position_m"], dtype=float).reshape(-1, 3),
            velocity_mps=np.asarray(v["velocity_mps"], dtype=float).reshape(-1, 3),
            acceleration_mps2=np.asarray(v["acceleration_mps2"], dtype=float).reshape(-1, 3),
        )
        for v in data["vehicles"]
    ]
