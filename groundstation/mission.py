"""Missions: the ``groundstation.mission.v1`` schema (DESIGN.md), loading and validation.

A mission is N vehicles, each with a start and a goal at rest, a duration ``T`` (``duration_s``),
a step ``h`` (``step_s``, ``K = T / h`` steps), a radius of avoidance ``R`` with a vertical scale
``s`` (two vehicles are separated when ``||(dx, dy, dz / s)|| >= R``), per-axis box limits and
static obstacles. All coordinates are local ENU metres.

The types here are plain frozen dataclasses; loading (``load_mission``) and validation live below
them and report every problem as a ``MissionError`` naming the field and the YAML line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SCHEMA = "groundstation.mission.v1"

#: Limits used when a mission leaves them out (documented in docs/missions.md).
DEFAULT_VELOCITY_MAX_MPS = 5.0
DEFAULT_ACCELERATION_MAX_MPS2 = 5.0
DEFAULT_JERK_MAX_MPS3 = 50.0
DEFAULT_STEP_S = 0.1


@dataclass(frozen=True)
class Limits:
    """Per-axis symmetric boxes (the seed report's inequality constraints, eqs. 19-26).

    ``position_min_m <= p <= position_max_m``, ``|v| <= velocity_max_mps``,
    ``|a| <= acceleration_max_mps2``, ``|a[k] - a[k-1]| / h <= jerk_max_mps3``, each per axis.
    An unbounded workspace has ``-inf`` / ``+inf`` position bounds.
    """

    position_min_m: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))
    position_max_m: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    velocity_max_mps: np.ndarray = field(default_factory=lambda: np.full(3, DEFAULT_VELOCITY_MAX_MPS))
    acceleration_max_mps2: np.ndarray = field(
        default_factory=lambda: np.full(3, DEFAULT_ACCELERATION_MAX_MPS2))
    jerk_max_mps3: np.ndarray = field(default_factory=lambda: np.full(3, DEFAULT_JERK_MAX_MPS3))

    @property
    def has_workspace(self) -> bool:
        return bool(np.all(np.isfinite(self.position_min_m)) or np.all(np.isfinite(self.position_max_m)))


@dataclass(frozen=True)
class Sphere:
    """Keep-out ball: ``||p - center_m|| >= radius_m``."""

    center_m: np.ndarray
    radius_m: float


@dataclass(frozen=True)
class Cylinder:
    """Vertical keep-out cylinder: ``||p_xy - center_m|| >= radius_m`` while ``z_min_m <= z <= z_max_m``."""

    center_m: np.ndarray  # (x, y)
    radius_m: float
    z_min_m: float = -math.inf
    z_max_m: float = math.inf


Obstacle = Sphere | Cylinder


@dataclass(frozen=True)
class Origin:
    """Geodetic position (WGS-84) of the mission's ENU origin."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class Vehicle:
    id: str
    start_m: np.ndarray  # (3,) ENU, at rest at t = 0
    goal_m: np.ndarray  # (3,) ENU, at rest at t = T
    connection: str | None = None


@dataclass(frozen=True)
class Mission:
    name: str
    duration_s: float
    radius_m: float
    vehicles: tuple[Vehicle, ...]
    step_s: float = DEFAULT_STEP_S
    vertical_scale: float = 1.0
    limits: Limits = field(default_factory=Limits)
    obstacles: tuple[Obstacle, ...] = ()
    origin: Origin | None = None
    assign_goals: bool = False

    @property
    def num_steps(self) -> int:
        """``K = T / h`` (validation guarantees it is a whole number)."""
        return int(round(self.duration_s / self.step_s))

    @property
    def starts_m(self) -> np.ndarray:
        return np.array([v.start_m for v in self.vehicles], dtype=float).reshape(-1, 3)

    @property
    def goals_m(self) -> np.ndarray:
        return np.array([v.goal_m for v in self.vehicles], dtype=float).reshape(-1, 3)

    @property
    def ids(self) -> list[str]:
        return [v.id for v in self.vehicles]


def _vec(a) -> list[float] | float:
    a = np.asarray(a, dtype=float)
    out = [float(x) if math.isfinite(x) else (None if math.isnan(x) else (math.inf if x > 0 else -math.inf)) for x in a.ravel()]
    return out


def mission_to_dict(m: Mission) -> dict:
    """The mission as a plain mapping in the ``groundstation.mission.v1`` schema (JSON/YAML-safe).

    Unbounded position limits are left out, so ``mission_from_dict(mission_to_dict(m))`` equals ``m``.
    """
    lim = m.limits
    limits: dict = {
        "velocity_max_mps": _vec(lim.velocity_max_mps),
        "acceleration_max_mps2": _vec(lim.acceleration_max_mps2),
        "jerk_max_mps3": _vec(lim.jerk_max_mps3),
    }
    if np.all(np.isfinite(lim.position_min_m)):
        limits["position_min_m"] = _vec(lim.position_min_m)
    if np.all(np.isfinite(lim.position_max_m)):
        limits["position_max_m"] = _vec(lim.position_max_m)
    obstacles = []
    for ob in m.obstacles:
        if isinstance(ob, Sphere):
            obstacles.append({"sphere": {"center_m": _vec(ob.center_m), "radius_m": float(ob.radius_m)}})
        else:
            cyl = {"center_m": _vec(ob.center_m), "radius_m": float(ob.radius_m)}
            if math.isfinite(ob.z_min_m):
                cyl["z_min_m"] = float(ob.z_min_m)
            if math.isfinite(ob.z_max_m):
                cyl["z_max_m"] = float(ob.z_max_m)
            obstacles.append({"cylinder": cyl})
    out: dict = {
        "name": m.name,
        "duration_s": float(m.duration_s),
        "step_s": float(m.step_s),
        "avoidance": {"radius_m": float(m.radius_m), "vertical_scale": float(m.vertical_scale)},
        "limits": limits,
    }
    if obstacles:
        out["obstacles"] = obstacles
    if m.origin is not None:
        out["origin"] = {"lat_deg": m.origin.lat_deg, "lon_deg": m.origin.lon_deg, "alt_m": m.origin.alt_m}
    if m.assign_goals:
        out["assign_goals"] = True
    vehicles = []
    for v in m.vehicles:
        d = {"id": v.id, "start_m": _vec(v.start_m), "goal_m": _vec(v.goal_m)}
        if v.connection:
            d["connection"] = v.connection
        vehicles.append(d)
    out["vehicles"] = vehicles
    return out
