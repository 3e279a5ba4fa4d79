"""Shows: the ``groundstation.show.v1`` schema (DESIGN.md), loading and validation.

A show is a fleet that flies a sequence of formations and is at rest at each one: the vehicles'
start points (at rest at ``t = 0``), then per formation the time to reach it from the one before
(``transition_s``, or ``auto``: the shortest safe one), the time held there (``hold_s``), whether
any vehicle may take any point (``assign: free``) or vehicle ``i`` takes ``points_m[i]``
(``fixed``), and one point per vehicle. Avoidance, limits, obstacles and origin are those of a
mission (mission.py), and so is every rule they follow; each problem is one ``MissionError``
naming the field path and the YAML line (exit 2). ``gs plan`` tells a show from a mission by its
``formations`` key (``load_mission_or_show``).

Planning a show (assignments, legs, stitching) is in ``planning/show.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.arrays import FloatArray
from groundstation.fields import Reader, fmt, kind_of, read_yaml
from groundstation.mission import (
    DEFAULT_STEP_S,
    MAX_PLAN_SAMPLES,
    MAX_VEHICLE_STEPS,
    Limits,
    Mission,
    Obstacle,
    Origin,
    Vehicle,
    _vec,
    check_point,
    check_size,
    check_spacing,
    mission_from_dict,
    mission_to_dict,
    read_avoidance,
    read_limits,
    read_obstacles,
    read_origin,
    read_vehicles,
    whole_steps,
)

SCHEMA = "groundstation.show.v1"
ASSIGN_CHOICES = ("free", "fixed")
#: ``transition_s: auto``: the shortest safe transition, found on a grid of this resolution
#: (rounded up to a whole number of steps).
AUTO = "auto"
AUTO_RESOLUTION_S = 0.1


@dataclass(frozen=True)
class ShowVehicle:
    id: str
    start_m: FloatArray  # (3,) ENU, at rest at t = 0
    connection: str | None = None


@dataclass(frozen=True)
class Formation:
    """One formation: ``points_m[j]`` (n, 3) for the n vehicles; reached ``transition_s`` after
    the previous formation is left (None: ``auto``), held ``hold_s``."""

    name: str
    points_m: FloatArray  # (n, 3)
    transition_s: float | None
    hold_s: float = 0.0
    assign: str = "free"

    @property
    def auto(self) -> bool:
        return self.transition_s is None


@dataclass(frozen=True)
class Show:
    name: str
    radius_m: float
    vehicles: tuple[ShowVehicle, ...]
    formations: tuple[Formation, ...]
    step_s: float = DEFAULT_STEP_S
    vertical_scale: float = 1.0
    limits: Limits = field(default_factory=Limits)
    obstacles: tuple[Obstacle, ...] = ()
    origin: Origin | None = None

    @property
    def ids(self) -> list[str]:
        return [v.id for v in self.vehicles]

    @property
    def starts_m(self) -> FloatArray:
        return np.array([v.start_m for v in self.vehicles], dtype=float).reshape(-1, 3)

    def mission(self, name: str, starts_m: FloatArray, goals_m: FloatArray, duration_s: float) -> Mission:
        """A mission with this show's fleet, avoidance, limits, obstacles and origin: one leg
        (starts and goals of a transition), or the whole show as one mission (its starts, the
        last formation's points as goals, its whole duration), as plan files store it."""
        vehicles = tuple(
            Vehicle(v.id, np.asarray(s, float), np.asarray(g, float), v.connection)
            for v, s, g in zip(self.vehicles, starts_m, goals_m)
        )
        return Mission(
            name=name,
            duration_s=float(duration_s),
            radius_m=self.radius_m,
            vehicles=vehicles,
            step_s=self.step_s,
            vertical_scale=self.vertical_scale,
            limits=self.limits,
            obstacles=self.obstacles,
            origin=self.origin,
        )


def show_to_dict(show: Show) -> dict[str, Any]:
    """The show as a plain mapping in the ``groundstation.show.v1`` schema (JSON/YAML-safe);
    ``show_from_dict(show_to_dict(s))`` equals ``s``."""
    common = mission_to_dict(show.mission(show.name, show.starts_m, show.starts_m, 3 * show.step_s))
    out: dict[str, Any] = {
        key: common[key] for key in ("name", "step_s", "avoidance", "limits", "obstacles", "origin") if key in common
    }
    out["vehicles"] = [
        {"id": v.id, "start_m": _vec(v.start_m), **({"connection": v.connection} if v.connection else {})}
        for v in show.vehicles
    ]
    out["formations"] = [
        {
            "name": f.name,
            "transition_s": AUTO if f.transition_s is None else float(f.transition_s),
            "hold_s": float(f.hold_s),
            "assign": f.assign,
            "points_m": [_vec(p) for p in f.points_m],
        }
        for f in show.formations
    ]
    return out


def load_show(path: str | Path) -> Show:
    """Read and validate a ``groundstation.show.v1`` YAML file (rules: ``show_from_dict``)."""
    data, lines = read_yaml(path, "show")
    return show_from_dict(data, lines)


def load_mission_or_show(path: str | Path) -> Mission | Show:
    """A mission or a show, told apart by the ``formations`` key (DESIGN.md)."""
    data, lines = read_yaml(path, "mission or show")
    if isinstance(data, dict) and "formations" in data:
        return show_from_dict(data, lines)
    return mission_from_dict(data, lines)


_TOP_REQUIRED = ("name", "avoidance", "vehicles", "formations")
_TOP_OPTIONAL = ("step_s", "limits", "obstacles", "origin")
_VEHICLE_KEYS = (("id", "start_m"), ("connection",))
_FORMATION_KEYS = (("name", "transition_s", "points_m"), ("hold_s", "assign"))
_MISSION_ONLY = {
    "duration_s": "duration_s is a mission key: a show's timing is each formation's transition_s and hold_s",
    "assign_goals": "assign_goals is a mission key: in a show each formation says 'assign: free' or 'assign: fixed'",
}
_GOAL_IN_SHOW = {
    "goal_m": "goal_m is a mission key: in a show the formations give every vehicle's points (formations[i].points_m)"
}


def show_from_dict(data: object, lines: dict[str, int] | None = None) -> Show:
    """Validate a plain show mapping (parsed YAML, or JSON from a plan file) into a ``Show``.

    Rules, each violation one ``MissionError`` naming the field (and line, from YAML):

    - keys: ``name``, ``avoidance``, ``vehicles``, ``formations`` required; ``step_s``,
      ``limits``, ``obstacles``, ``origin`` optional, read exactly as in a mission; a mission's
      ``duration_s``, ``assign_goals`` and a vehicle's ``goal_m`` are refused with a pointer;
    - vehicles: ``id`` (unique, ``fields.ID_PATTERN``), ``start_m``, optional ``connection``
      (a MAVLink URL); starts in the box, outside obstacles, pairwise at least R apart;
    - ``formations``: a non-empty list; names non-empty and unique; ``transition_s`` ``auto``
      or > 0 and a whole multiple of ``step_s`` with at least 3 steps; ``hold_s`` >= 0 and a
      whole multiple of ``step_s``; ``assign`` ``free`` or ``fixed``; ``points_m`` exactly one
      point per vehicle, each in the box and outside every obstacle, pairwise at least R apart;
    - every transition within ``MAX_VEHICLE_STEPS`` (N K), checked before planning allocates.
    """
    r = Reader(lines)
    top = r.mapping(data, "", (_TOP_REQUIRED, _TOP_OPTIONAL), foreign=_MISSION_ONLY)
    name = r.string(top["name"], "name")
    step_s = r.positive(top["step_s"], "step_s") if "step_s" in top else DEFAULT_STEP_S
    radius_m, vertical_scale = read_avoidance(r, top["avoidance"])
    limits = read_limits(r, top.get("limits", {}), "limits" in top)
    obstacles = tuple(read_obstacles(r, top["obstacles"])) if "obstacles" in top else ()
    origin = read_origin(r, top["origin"]) if "origin" in top else None
    vehicles = read_vehicles(r, top["vehicles"], _VEHICLE_KEYS, foreign=_GOAL_IN_SHOW)
    starts = np.array([v.start_m for v in vehicles]).reshape(-1, 3)
    for i in range(len(vehicles)):
        check_point(r, f"vehicles[{i}].start_m", starts[i], limits, obstacles)
    labels = [f"{v.id} (vehicles[{i}])" for i, v in enumerate(vehicles)]
    check_spacing(r, starts, labels, radius_m, vertical_scale, "vehicles[{}].start_m", "starts of")

    value = top["formations"]
    if not isinstance(value, (list, tuple)):
        r.fail("formations", f"expected a list of formations, got {kind_of(value)}")
    if not value:
        r.fail("formations", "must list at least one formation")
    formations: list[Formation] = []
    first_index: dict[str, int] = {}
    for f, item in enumerate(value):
        path = f"formations[{f}]"
        d = r.mapping(
            item,
            path,
            _FORMATION_KEYS,
            foreign={
                "goal_m": "goal_m is a mission key: a formation's points are points_m",
                "duration_s": "duration_s is a mission key: a formation is reached in transition_s",
            },
        )
        fname = r.string(d["name"], f"{path}.name")
        if fname in first_index:
            r.fail(
                f"{path}.name",
                f"duplicate formation name {fname!r}: formations[{first_index[fname]}] and formations[{f}] both use it",
            )
        first_index[fname] = f
        transition_s = None
        if d["transition_s"] != AUTO:
            if isinstance(d["transition_s"], str):
                r.fail(f"{path}.transition_s", f"expected a number of seconds or 'auto', got {d['transition_s']!r}")
            transition_s = r.positive(d["transition_s"], f"{path}.transition_s")
            k = whole_steps(r, f"{path}.transition_s", transition_s, step_s)
            check_size(r, f"{path}.transition_s", len(vehicles), k, step_s)
        hold_s = 0.0
        if "hold_s" in d:
            hold_s = r.number(d["hold_s"], f"{path}.hold_s")
            if hold_s < 0:
                r.fail(f"{path}.hold_s", f"must be >= 0, got {fmt(hold_s)}")
            if hold_s > 0:
                k_real = hold_s / step_s
                if abs(k_real - round(k_real)) > 1e-9 * max(1.0, k_real):
                    r.fail(f"{path}.hold_s", f"{fmt(hold_s)} s is not a whole multiple of step_s {fmt(step_s)} s")
        assign = "free"
        if "assign" in d:
            assign = r.string(d["assign"], f"{path}.assign")
            if assign not in ASSIGN_CHOICES:
                r.fail(f"{path}.assign", f"expected free or fixed, got {assign!r}")
        points = _points(r, d["points_m"], f"{path}.points_m", len(vehicles))
        for j, p in enumerate(points):
            check_point(r, f"{path}.points_m[{j}]", p, limits, obstacles)
        check_spacing(
            r,
            points,
            [f"points_m[{j}]" for j in range(len(points))],
            radius_m,
            vertical_scale,
            f"{path}.points_m[{{}}]",
            f"formation {fname!r}:",
        )
        formations.append(Formation(fname, points, transition_s, hold_s, assign))

    total = sum(
        round(f.hold_s / step_s)
        + (MAX_VEHICLE_STEPS // len(vehicles) if f.transition_s is None else round(f.transition_s / step_s))
        for f in formations
    )
    if len(vehicles) * total > MAX_PLAN_SAMPLES:
        r.fail(
            "formations",
            f"too large a show: {len(vehicles)} vehicle(s) x {total:,} steps (auto transitions "
            f"counted at their longest) = {len(vehicles) * total:,} vehicle-samples; the limit is "
            f"{MAX_PLAN_SAMPLES:,} for the whole plan (shorten the holds or the transitions, or make "
            f"step_s larger)",
        )
    return Show(
        name=name,
        radius_m=radius_m,
        vehicles=tuple(ShowVehicle(v.id, starts[i], v.connection) for i, v in enumerate(vehicles)),
        formations=tuple(formations),
        step_s=step_s,
        vertical_scale=vertical_scale,
        limits=limits,
        obstacles=obstacles,
        origin=origin,
    )


def _points(r: Reader, value: object, path: str, count: int) -> FloatArray:
    """Exactly ``count`` points of 3 numbers each."""
    if not isinstance(value, (list, tuple)):
        r.fail(path, f"expected a list of {count} points [x, y, z], got {kind_of(value)}")
    if len(value) != count:
        r.fail(path, f"expected one point per vehicle: {count} points, got {len(value)}")
    return np.array([r.vector(p, f"{path}[{j}]", 3) for j, p in enumerate(value)]).reshape(-1, 3)
