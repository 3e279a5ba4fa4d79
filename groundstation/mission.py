"""Missions: the ``groundstation.mission.v1`` schema (DESIGN.md), loading and validation.

A mission is N vehicles, each with a start and a goal at rest, a duration ``T`` (``duration_s``),
a step ``h`` (``step_s``, ``K = T / h`` steps), a radius of avoidance ``R`` with a vertical scale
``s`` (two vehicles are separated when ``||(dx, dy, dz / s)|| >= R``), per-axis box limits and
static obstacles. All coordinates are local ENU metres.

The types here are plain frozen dataclasses; loading (``load_mission``) and validation live below
them and report every problem as a ``MissionError`` naming the field and the YAML line.

Why this module is long: it is the schema, its serialisation and every rule of docs/missions.md
with its message, in the order the rules are listed there; the pieces a show shares (avoidance,
limits, obstacles, origin, vehicles, spacing) are read by the same functions, so a rule is
written once. Reading YAML field by field, which nothing here needs to know, is in fields.py.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from groundstation.arrays import FloatArray
from groundstation.endpoints import parse_url
from groundstation.errors import InputError
from groundstation.fields import Reader, fmt, fmt_vec, kind_of, read_yaml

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

    position_min_m: FloatArray = field(default_factory=lambda: np.full(3, -np.inf))
    position_max_m: FloatArray = field(default_factory=lambda: np.full(3, np.inf))
    velocity_max_mps: FloatArray = field(default_factory=lambda: np.full(3, DEFAULT_VELOCITY_MAX_MPS))
    acceleration_max_mps2: FloatArray = field(default_factory=lambda: np.full(3, DEFAULT_ACCELERATION_MAX_MPS2))
    jerk_max_mps3: FloatArray = field(default_factory=lambda: np.full(3, DEFAULT_JERK_MAX_MPS3))

    @property
    def has_workspace(self) -> bool:
        return bool(np.all(np.isfinite(self.position_min_m)) or np.all(np.isfinite(self.position_max_m)))


@dataclass(frozen=True)
class Sphere:
    """Keep-out ball: ``||p - center_m|| >= radius_m``."""

    center_m: FloatArray  # (3,)
    radius_m: float


@dataclass(frozen=True)
class Cylinder:
    """Vertical keep-out cylinder: ``||p_xy - center_m|| >= radius_m`` while ``z_min_m <= z <= z_max_m``."""

    center_m: FloatArray  # (x, y)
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
    start_m: FloatArray  # (3,) ENU, at rest at t = 0
    goal_m: FloatArray  # (3,) ENU, at rest at t = T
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
    def starts_m(self) -> FloatArray:
        return np.array([v.start_m for v in self.vehicles], dtype=float).reshape(-1, 3)

    @property
    def goals_m(self) -> FloatArray:
        return np.array([v.goal_m for v in self.vehicles], dtype=float).reshape(-1, 3)

    @property
    def ids(self) -> list[str]:
        return [v.id for v in self.vehicles]


def _vec(a: ArrayLike) -> list[float | None]:
    """A vector as a JSON list: NaN as null, infinities kept."""
    values = np.asarray(a, dtype=float)
    out = [
        float(x) if math.isfinite(x) else (None if math.isnan(x) else (math.inf if x > 0 else -math.inf))
        for x in values.ravel()
    ]
    return out


def mission_to_dict(m: Mission) -> dict[str, Any]:
    """The mission as a plain mapping in the ``groundstation.mission.v1`` schema (JSON/YAML-safe).

    Unbounded position limits are left out, so ``mission_from_dict(mission_to_dict(m))`` equals ``m``.
    """
    lim = m.limits
    limits: dict[str, Any] = {
        "velocity_max_mps": _vec(lim.velocity_max_mps),
        "acceleration_max_mps2": _vec(lim.acceleration_max_mps2),
        "jerk_max_mps3": _vec(lim.jerk_max_mps3),
    }
    if np.all(np.isfinite(lim.position_min_m)):
        limits["position_min_m"] = _vec(lim.position_min_m)
    if np.all(np.isfinite(lim.position_max_m)):
        limits["position_max_m"] = _vec(lim.position_max_m)
    obstacles: list[dict[str, Any]] = []
    for ob in m.obstacles:
        if isinstance(ob, Sphere):
            obstacles.append({"sphere": {"center_m": _vec(ob.center_m), "radius_m": float(ob.radius_m)}})
        else:
            cyl: dict[str, Any] = {"center_m": _vec(ob.center_m), "radius_m": float(ob.radius_m)}
            if math.isfinite(ob.z_min_m):
                cyl["z_min_m"] = float(ob.z_min_m)
            if math.isfinite(ob.z_max_m):
                cyl["z_max_m"] = float(ob.z_max_m)
            obstacles.append({"cylinder": cyl})
    out: dict[str, Any] = {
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
        d: dict[str, Any] = {"id": v.id, "start_m": _vec(v.start_m), "goal_m": _vec(v.goal_m)}
        if v.connection:
            d["connection"] = v.connection
        vehicles.append(d)
    out["vehicles"] = vehicles
    return out


# ---------------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------------

_TOP_REQUIRED = ("name", "duration_s", "avoidance", "vehicles")
_TOP_OPTIONAL = ("step_s", "limits", "obstacles", "origin", "assign_goals")
_AVOIDANCE_KEYS = (("radius_m",), ("vertical_scale",))
_LIMITS_KEYS = ((), ("position_min_m", "position_max_m", "velocity_max_mps", "acceleration_max_mps2", "jerk_max_mps3"))
_SPHERE_KEYS = (("center_m", "radius_m"), ())
_CYLINDER_KEYS = (("center_m", "radius_m"), ("z_min_m", "z_max_m"))
_ORIGIN_KEYS = (("lat_deg", "lon_deg", "alt_m"), ())
_VEHICLE_KEYS = (("id", "start_m", "goal_m"), ("connection",))

#: Relative tolerance for "duration_s is a whole number of step_s" and for "exactly R apart".
_REL_TOL = 1e-9

#: The largest problem the planner takes: ``N`` vehicles times ``K`` steps per transition
#: (one mission, or one leg of a show). Planning memory grows with ``N K``: about 25 kB per
#: vehicle-step at the peak (a 200-vehicle, 100-step transition peaks at 0.58 GB, a two-vehicle
#: 20,000-step one at 0.61 GB), so the limit keeps a plan within about 12 GB of this 24 GB machine.
#: Checked before anything of that size is allocated (docs/missions.md, "Size").
MAX_VEHICLE_STEPS = 500_000
#: Validation compares every pair of points; more vehicles than this are refused outright.
MAX_VEHICLES = 5_000
#: A whole plan (a show: every transition and hold) holds at most this many vehicle-samples:
#: positions, velocities and accelerations are 72 bytes a sample, written as JSON text too.
MAX_PLAN_SAMPLES = 5_000_000


def load_mission(path: str | Path) -> Mission:
    """Read and validate a ``groundstation.mission.v1`` YAML file.

    Every problem raises ``MissionError(field_path, message, line)``: an unreadable or missing
    file and YAML syntax errors name the file (and the line where YAML gives one); schema errors
    name the field (``vehicles[1].goal_m``) and the line it is on. The rules are listed in
    ``mission_from_dict`` and docs/missions.md.
    """
    data, lines = read_yaml(path, "mission")
    return mission_from_dict(data, lines)


def mission_from_dict(data: object, lines: dict[str, int] | None = None) -> Mission:
    """Validate a plain mission mapping (parsed YAML, or JSON from a plan file) into a ``Mission``.

    ``lines`` maps field paths (``vehicles[1].goal_m``) to YAML line numbers for the messages;
    ``load_mission`` supplies it. Rules (each violation is a ``MissionError`` naming the field):

    - only the schema's keys, at every level; ``name``, ``duration_s``, ``avoidance.radius_m``,
      ``vehicles`` (a non-empty list) and each vehicle's ``id``, ``start_m``, ``goal_m`` are
      required; numbers are finite reals (not booleans, NaN or inf), vectors have 3 numbers
      (2 for a cylinder's ``center_m``); a show's ``formations`` is refused with a pointer;
    - ``duration_s``, ``step_s``, ``radius_m`` > 0; ``vertical_scale`` >= 1;
      ``K = duration_s / step_s`` is whole (relative tolerance 1e-9) and ``K >= 3``;
      ``N K <= MAX_VEHICLE_STEPS`` and ``N <= MAX_VEHICLES`` (checked before anything that size
      is allocated);
    - velocity / acceleration / jerk limits are a scalar or ``[x, y, z]``, all > 0;
      ``position_min_m < position_max_m`` on every axis; absent position limits mean unbounded;
    - an obstacle is exactly one of ``sphere`` / ``cylinder``, with ``radius_m > 0`` and
      ``z_min_m < z_max_m``;
    - ``origin``: ``lat_deg`` in [-90, 90], ``lon_deg`` in [-180, 180], ``alt_m`` finite;
    - ``name`` and ``connection`` are non-empty strings without control characters; vehicle ids
      are unique and follow ``fields.ID_PATTERN``; ``connection`` is a MAVLink URL
      (``endpoints.parse_url``);
    - every start and goal lies in the position box and outside every obstacle;
    - any two starts, and any two goals, are at least ``R`` apart in the mission's metric
      ``||(dx, dy, dz / vertical_scale)||`` (exactly ``R`` is allowed).

    ``mission_from_dict(mission_to_dict(m))`` rebuilds ``m``.
    """
    r = Reader(lines)
    top = r.mapping(
        data,
        "",
        (_TOP_REQUIRED, _TOP_OPTIONAL),
        foreign={
            "formations": "'formations' makes a file a show (groundstation.show.v1), which has no "
            "duration_s or goal_m: remove them, or remove formations (docs/missions.md)"
        },
    )

    name = r.string(top["name"], "name")
    duration_s = r.positive(top["duration_s"], "duration_s")
    step_s = r.positive(top["step_s"], "step_s") if "step_s" in top else DEFAULT_STEP_S
    radius_m, vertical_scale = read_avoidance(r, top["avoidance"])
    limits = read_limits(r, top.get("limits", {}), "limits" in top)
    obstacles = read_obstacles(r, top["obstacles"]) if "obstacles" in top else ()
    origin = read_origin(r, top["origin"]) if "origin" in top else None
    assign_goals = r.boolean(top["assign_goals"], "assign_goals") if "assign_goals" in top else False
    vehicles = read_vehicles(r, top["vehicles"], _VEHICLE_KEYS)
    starts = np.array([v.start_m for v in vehicles]).reshape(-1, 3)
    goals = np.array([r.vector(v.fields["goal_m"], f"vehicles[{i}].goal_m", 3) for i, v in enumerate(vehicles)])
    goals = goals.reshape(-1, 3)
    k = whole_steps(r, "duration_s", duration_s, step_s)
    check_size(r, "duration_s", len(vehicles), k, step_s)

    for i in range(len(vehicles)):
        for what, p in (("start_m", starts[i]), ("goal_m", goals[i])):
            check_point(r, f"vehicles[{i}].{what}", p, limits, obstacles)
    labels = [f"{v.id} (vehicles[{i}])" for i, v in enumerate(vehicles)]
    check_spacing(r, starts, labels, radius_m, vertical_scale, "vehicles[{}].start_m", "starts of")
    check_spacing(r, goals, labels, radius_m, vertical_scale, "vehicles[{}].goal_m", "goals of")

    return Mission(
        name=name,
        duration_s=duration_s,
        radius_m=radius_m,
        vehicles=tuple(Vehicle(v.id, starts[i], goals[i], v.connection) for i, v in enumerate(vehicles)),
        step_s=step_s,
        vertical_scale=vertical_scale,
        limits=limits,
        obstacles=tuple(obstacles),
        origin=origin,
        assign_goals=assign_goals,
    )


# ---------------------------------------------------------------------------------------------
# Pieces a show (show.py) shares with a mission
# ---------------------------------------------------------------------------------------------


def read_avoidance(r: Reader, value: object) -> tuple[float, float]:
    """``avoidance``: ``(radius_m > 0, vertical_scale >= 1)``."""
    avoidance = r.mapping(value, "avoidance", _AVOIDANCE_KEYS)
    radius_m = r.positive(avoidance["radius_m"], "avoidance.radius_m")
    vertical_scale = 1.0
    if "vertical_scale" in avoidance:
        vertical_scale = r.number(avoidance["vertical_scale"], "avoidance.vertical_scale")
        if vertical_scale < 1:
            r.fail("avoidance.vertical_scale", f"must be >= 1, got {fmt(vertical_scale)}")
    return radius_m, vertical_scale


def whole_steps(r: Reader, path: str, duration_s: float, step_s: float) -> int:
    """``K = duration_s / step_s``, which must be whole (relative 1e-9) and at least 3."""
    k_real = duration_s / step_s
    k = round(k_real)
    if abs(k_real - k) > _REL_TOL * max(1.0, k_real):
        r.fail(
            path,
            f"{fmt(duration_s)} s is not a whole multiple of step_s "
            f"{fmt(step_s)} s: K = {path.rsplit('.', 1)[-1]} / step_s = {k_real:.6g} would not be whole",
        )
    if k < 3:
        r.fail(
            path,
            f"K = {path.rsplit('.', 1)[-1]} / step_s = {k} steps; at least 3 are needed "
            f"(make step_s smaller or {path.rsplit('.', 1)[-1]} longer)",
        )
    return int(k)


def check_size(r: Reader, path: str, num_vehicles: int, num_steps: int, step_s: float) -> None:
    """Refuse a transition larger than the planner takes on this machine: ``N K`` vehicle-steps
    above ``MAX_VEHICLE_STEPS`` (``N <= MAX_VEHICLES`` is checked when the vehicles are read)."""
    size = num_vehicles * num_steps
    if size > MAX_VEHICLE_STEPS:
        gb = size * 25e3 / 1e9
        r.fail(
            path,
            f"too large to plan: {num_vehicles} vehicle(s) x K = {num_steps} steps of "
            f"{fmt(step_s)} s = {size:,} vehicle-steps, about {gb:,.0f} GB of memory; the limit is "
            f"{MAX_VEHICLE_STEPS:,} vehicle-steps per transition (make step_s larger or the "
            f"duration shorter)",
        )


def read_limits(r: Reader, value: object, given: bool) -> Limits:
    if not given:
        return Limits()
    d = r.mapping(value, "limits", _LIMITS_KEYS)
    kw: dict[str, FloatArray] = {}
    for key in ("velocity_max_mps", "acceleration_max_mps2", "jerk_max_mps3"):
        if key in d:
            kw[key] = r.per_axis_positive(d[key], f"limits.{key}")
    for key in ("position_min_m", "position_max_m"):
        if key in d:
            kw[key] = r.vector(d[key], f"limits.{key}", 3)
    lim = Limits(**kw)
    for axis, (lo, hi) in enumerate(zip(lim.position_min_m, lim.position_max_m)):
        if not lo < hi:
            path = "limits.position_max_m" if "position_max_m" in d else "limits.position_min_m"
            r.fail(
                path, f"position_min_m must be < position_max_m on every axis; on {'xyz'[axis]} {fmt(lo)} >= {fmt(hi)}"
            )
    return lim


def read_obstacles(r: Reader, value: object) -> list[Obstacle]:
    if not isinstance(value, (list, tuple)):
        r.fail("obstacles", f"expected a list of obstacles, got {kind_of(value)}")
    out: list[Obstacle] = []
    for i, item in enumerate(value):
        path = f"obstacles[{i}]"
        if not isinstance(item, dict) or len(item) != 1 or next(iter(item)) not in ("sphere", "cylinder"):
            got = kind_of(item)
            if isinstance(item, dict):
                got = f"keys {', '.join(map(str, item))}" if item else "an empty mapping"
            if isinstance(item, dict) and len(item) == 1:
                r.mapping(item, path, ((), ("sphere", "cylinder")))  # names the unknown key
            r.fail(path, f"expected exactly one of 'sphere' or 'cylinder', got {got}")
        kind, spec = next(iter(item.items()))
        p = f"{path}.{kind}"
        if kind == "sphere":
            d = r.mapping(spec, p, _SPHERE_KEYS)
            out.append(
                Sphere(
                    center_m=r.vector(d["center_m"], f"{p}.center_m", 3),
                    radius_m=r.positive(d["radius_m"], f"{p}.radius_m"),
                )
            )
        else:
            d = r.mapping(spec, p, _CYLINDER_KEYS)
            center = r.vector(d["center_m"], f"{p}.center_m", 2)
            radius = r.positive(d["radius_m"], f"{p}.radius_m")
            z_min = r.number(d["z_min_m"], f"{p}.z_min_m") if "z_min_m" in d else -math.inf
            z_max = r.number(d["z_max_m"], f"{p}.z_max_m") if "z_max_m" in d else math.inf
            if not z_min < z_max:
                r.fail(
                    f"{p}.z_max_m" if "z_max_m" in d else f"{p}.z_min_m",
                    f"z_min_m must be < z_max_m, got {fmt(z_min)} >= {fmt(z_max)}",
                )
            out.append(Cylinder(center_m=center, radius_m=radius, z_min_m=z_min, z_max_m=z_max))
    return out


def read_origin(r: Reader, value: object) -> Origin:
    d = r.mapping(value, "origin", _ORIGIN_KEYS)
    lat = r.number(d["lat_deg"], "origin.lat_deg")
    lon = r.number(d["lon_deg"], "origin.lon_deg")
    alt = r.number(d["alt_m"], "origin.alt_m")
    if not -90 <= lat <= 90:
        r.fail("origin.lat_deg", f"must be in [-90, 90], got {fmt(lat)}")
    if not -180 <= lon <= 180:
        r.fail("origin.lon_deg", f"must be in [-180, 180], got {fmt(lon)}")
    return Origin(lat_deg=lat, lon_deg=lon, alt_m=alt)


@dataclass(frozen=True)
class VehicleEntry:
    """One item of a file's ``vehicles`` as ``read_vehicles`` reads it: the keys every file
    shares, read, and the whole mapping (``fields``) for the caller's own keys (``goal_m``)."""

    id: str
    start_m: FloatArray  # (3,)
    connection: str | None
    fields: dict[str, object]


def read_vehicles(
    r: Reader, value: object, keys: tuple[tuple[str, ...], tuple[str, ...]], foreign: dict[str, str] | None = None
) -> list[VehicleEntry]:
    """The ``vehicles`` list: per vehicle a mapping with ``keys``, its ``id`` (unique,
    ``fields.ID_PATTERN``), ``start_m`` (3 numbers, as an array) and ``connection`` (a MAVLink
    URL, or None). Other keys are returned unread for the caller (``VehicleEntry.fields``)."""
    if not isinstance(value, (list, tuple)):
        r.fail("vehicles", f"expected a list of vehicles, got {kind_of(value)}")
    if not value:
        r.fail("vehicles", "must list at least one vehicle")
    if len(value) > MAX_VEHICLES:
        r.fail("vehicles", f"too many vehicles: {len(value):,}; the limit is {MAX_VEHICLES:,}")
    out: list[VehicleEntry] = []
    first_index: dict[str, int] = {}
    for i, item in enumerate(value):
        path = f"vehicles[{i}]"
        d = dict(r.mapping(item, path, keys, foreign))
        vid = r.identifier(d["id"], f"{path}.id")
        if vid in first_index:
            j = first_index[vid]
            r.fail(f"{path}.id", f"duplicate vehicle id {vid!r}: vehicles[{j}] and vehicles[{i}] both use it")
        first_index[vid] = i
        connection = None
        if "connection" in d:
            connection = r.string(d["connection"], f"{path}.connection")
            try:
                parse_url(connection)
            except InputError as e:
                r.fail(f"{path}.connection", f"{connection!r} is not a MAVLink URL: {str(e).split(': ', 1)[-1]}")
        out.append(VehicleEntry(vid, r.vector(d["start_m"], f"{path}.start_m", 3), connection, d))
    return out


def check_point(r: Reader, path: str, p: FloatArray, limits: Limits, obstacles: Sequence[Obstacle]) -> None:
    """``p`` lies inside the position box (bounds inclusive) and not strictly inside any obstacle
    (on its surface is allowed, to a relative tolerance of 1e-9)."""
    for axis in range(3):
        if p[axis] < limits.position_min_m[axis]:
            r.fail(
                path,
                f"{fmt_vec(p)} is outside the position box: {'xyz'[axis]} {fmt(p[axis])} "
                f"< limits.position_min_m {fmt(limits.position_min_m[axis])}",
            )
        if p[axis] > limits.position_max_m[axis]:
            r.fail(
                path,
                f"{fmt_vec(p)} is outside the position box: {'xyz'[axis]} {fmt(p[axis])} "
                f"> limits.position_max_m {fmt(limits.position_max_m[axis])}",
            )
    for j, ob in enumerate(obstacles):
        if isinstance(ob, Sphere):
            inside = np.linalg.norm(p - ob.center_m) < ob.radius_m * (1 - _REL_TOL)
            what = f"sphere at {fmt_vec(ob.center_m)}, radius {fmt(ob.radius_m)} m"
        else:
            inside = (
                np.linalg.norm(p[:2] - ob.center_m) < ob.radius_m * (1 - _REL_TOL) and ob.z_min_m <= p[2] <= ob.z_max_m
            )
            what = f"cylinder at {fmt_vec(ob.center_m)}, radius {fmt(ob.radius_m)} m"
        if inside:
            r.fail(path, f"{fmt_vec(p)} is inside obstacles[{j}] ({what})")


def closest_pair(points_m: ArrayLike, vertical_scale: float) -> tuple[float, int, int]:
    """The two closest of ``points_m`` (n, 3) in ``||(dx, dy, dz / s)||``: ``(d, i, j)``, ``i < j``
    (``(inf, -1, -1)`` for fewer than two). Compared in row blocks, so memory stays small."""
    pts = np.asarray(points_m, float) * np.array([1.0, 1.0, 1.0 / vertical_scale])
    best, bi, bj = math.inf, -1, -1
    block = 256
    for lo in range(0, len(pts) - 1, block):
        rows = pts[lo : lo + block]
        diff = rows[:, None, :] - pts[None, :, :]
        dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        dist[np.arange(len(rows))[:, None] + lo >= np.arange(len(pts))[None, :]] = np.inf  # j > i only
        k = int(np.argmin(dist))
        i, j = divmod(k, len(pts))
        if dist[i, j] < best:
            best, bi, bj = float(dist[i, j]), lo + i, j
    return best, bi, bj


def check_spacing(
    r: Reader, points_m: FloatArray, labels: list[str], radius_m: float, vertical_scale: float, path_of: str, noun: str
) -> None:
    """No two of ``points_m`` closer than R in ``||(dx, dy, dz / s)||``; exactly R is allowed.
    ``path_of.format(j)`` is the field of point ``j``, ``labels[j]`` how the message names it,
    after ``noun`` ("starts of")."""
    d, i, j = closest_pair(points_m, vertical_scale)
    if d < radius_m * (1 - _REL_TOL):
        metric = "" if vertical_scale == 1 else f", measured as ||(dx, dy, dz/{fmt(vertical_scale)})||"
        r.fail(
            path_of.format(j),
            f"{noun} {labels[i]} and {labels[j]} are {fmt(d)} m apart, less than "
            f"avoidance.radius_m {fmt(radius_m)}{metric}",
        )
