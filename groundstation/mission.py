"""Missions: the ``groundstation.mission.v1`` schema (DESIGN.md), loading and validation.

A mission is N vehicles, each with a start and a goal at rest, a duration ``T`` (``duration_s``),
a step ``h`` (``step_s``, ``K = T / h`` steps), a radius of avoidance ``R`` with a vertical scale
``s`` (two vehicles are separated when ``||(dx, dy, dz / s)|| >= R``), per-axis box limits and
static obstacles. All coordinates are local ENU metres.

The types here are plain frozen dataclasses; loading (``load_mission``) and validation live below
them and report every problem as a ``MissionError`` naming the field and the YAML line.
"""

from __future__ import annotations

import difflib
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from groundstation.errors import MissionError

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


# ---------------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------------

_TOP_REQUIRED = ("name", "duration_s", "avoidance", "vehicles")
_TOP_OPTIONAL = ("step_s", "limits", "obstacles", "origin", "assign_goals")
_AVOIDANCE_KEYS = (("radius_m",), ("vertical_scale",))
_LIMITS_KEYS = ((), ("position_min_m", "position_max_m", "velocity_max_mps",
                     "acceleration_max_mps2", "jerk_max_mps3"))
_SPHERE_KEYS = (("center_m", "radius_m"), ())
_CYLINDER_KEYS = (("center_m", "radius_m"), ("z_min_m", "z_max_m"))
_ORIGIN_KEYS = (("lat_deg", "lon_deg", "alt_m"), ())
_VEHICLE_KEYS = (("id", "start_m", "goal_m"), ("connection",))

#: Relative tolerance for "duration_s is a whole number of step_s" and for "exactly R apart".
_REL_TOL = 1e-9


def load_mission(path) -> Mission:
    """Read and validate a ``groundstation.mission.v1`` YAML file.

    Every problem raises ``MissionError(field_path, message, line)``: an unreadable or missing
    file and YAML syntax errors name the file (and the line where YAML gives one); schema errors
    name the field (``vehicles[1].goal_m``) and the line it is on. The rules are listed in
    ``mission_from_dict`` and docs/missions.md.
    """
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError(where, "file not found") from None
    except IsADirectoryError:
        raise MissionError(where, "is a directory, expected a mission YAML file") from None
    except UnicodeDecodeError:
        raise MissionError(where, "not a text file (expected UTF-8 YAML)") from None
    except OSError as e:
        raise MissionError(where, f"cannot read file: {e.strerror or e}") from None
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        problem = e.problem or e.context or "syntax error"
        raise MissionError(where, f"not valid YAML: {problem}",
                           mark.line + 1 if mark is not None else None) from None
    except yaml.YAMLError as e:
        raise MissionError(where, f"not valid YAML: {e}") from None
    if root is None:
        raise MissionError(where, "empty file, expected a mission mapping (name, duration_s, ...)")
    if not isinstance(root, yaml.MappingNode):
        raise MissionError(where, "expected a mapping of mission keys (name, duration_s, ...) "
                           "at the top level", root.start_mark.line + 1)
    lines: dict[str, int] = {"": root.start_mark.line + 1}
    data = _plain(root, "", lines, yaml.constructor.SafeConstructor(), set())
    return mission_from_dict(data, lines)


def _join(path: str, key) -> str:
    return f"{path}.{key}" if path else str(key)


def _plain(node, path: str, lines: dict[str, int], constructor, ancestors: set[int]):
    """A composed YAML node as plain dicts/lists/scalars, recording ``lines[field_path]``.

    A mapping entry's line is the line of its key; a list item's line is where the item starts.
    Duplicate keys (which PyYAML would silently overwrite) and recursive aliases are errors.
    """
    line = node.start_mark.line + 1
    if id(node) in ancestors:
        raise MissionError(path or "mission", "recursive YAML alias", line)
    if isinstance(node, yaml.ScalarNode):
        try:
            return constructor.construct_object(node, deep=True)
        except yaml.YAMLError as e:
            raise MissionError(path or "mission", f"unsupported YAML value ({e.problem})", line) from None
    ancestors = ancestors | {id(node)}
    if isinstance(node, yaml.SequenceNode):
        out = []
        for i, item in enumerate(node.value):
            child = f"{path}[{i}]"
            lines[child] = item.start_mark.line + 1
            out.append(_plain(item, child, lines, constructor, ancestors))
        return out
    # MappingNode
    try:
        constructor.flatten_mapping(node)  # YAML merge keys (<<: *anchor)
    except yaml.YAMLError as e:
        raise MissionError(path or "mission", f"bad YAML merge ({e.problem})", line) from None
    out = {}
    for key_node, value_node in node.value:
        if not isinstance(key_node, yaml.ScalarNode):
            raise MissionError(path or "mission", "keys must be plain names",
                               key_node.start_mark.line + 1)
        key = key_node.value
        child = _join(path, key)
        key_line = key_node.start_mark.line + 1
        if key in out:
            raise MissionError(child, f"duplicate key (first given on line {lines[child]})", key_line)
        lines[child] = key_line
        out[key] = _plain(value_node, child, lines, constructor, ancestors)
    return out


def _kind(value) -> str:
    """How a value reads in an error message: 'a string', 'a boolean', ..."""
    if value is None:
        return "null"
    if isinstance(value, (bool, np.bool_)):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, numbers.Real):
        return f"a number ({value})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a mapping"
    return f"a {type(value).__name__}"


def _fmt(x: float) -> str:
    return f"{float(x):.6g}"


def _fmt_vec(a) -> str:
    return "[" + ", ".join(_fmt(x) for x in np.asarray(a).ravel()) + "]"


class _Reader:
    """Typed reads from the plain mission mapping; each failure is a ``MissionError`` with the
    field path and, when the mission came from YAML, its line."""

    def __init__(self, lines: dict[str, int] | None):
        self.lines = lines or {}

    def fail(self, path: str, message: str, line_of: str | None = None):
        raise MissionError(path, message, self.lines.get(path if line_of is None else line_of))

    def mapping(self, value, path: str, keys: tuple[tuple[str, ...], tuple[str, ...]]) -> dict:
        """A mapping with exactly the allowed keys: all of ``keys[0]`` (required), any of ``keys[1]``."""
        required, optional = keys
        allowed = required + optional
        if not isinstance(value, dict):
            self.fail(path or "mission", f"expected a mapping with keys {', '.join(allowed)}; "
                      f"got {_kind(value)}", line_of=path)
        for key in value:
            if key not in allowed:
                message = f"unknown key {str(key)!r}"
                close = difflib.get_close_matches(str(key), allowed, n=1)
                if close:
                    message += f" (did you mean {close[0]!r}?)"
                self.fail(_join(path, key), f"{message}; allowed keys: {', '.join(allowed)}")
        for key in required:
            if key not in value:
                self.fail(_join(path, key), "required key is missing", line_of=path)
        return value

    def number(self, value, path: str) -> float:
        """A finite real number (booleans are not numbers)."""
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            hint = ""
            if isinstance(value, str):
                try:
                    float(value)
                    hint = " (YAML reads e.g. 1e3 as text: write 1.0e+3)"
                except ValueError:
                    pass
            self.fail(path, f"expected a number, got {_kind(value)}{hint}")
        x = float(value)
        if not math.isfinite(x):
            self.fail(path, f"must be finite, got {x}")
        return x

    def positive(self, value, path: str) -> float:
        x = self.number(value, path)
        if x <= 0:
            self.fail(path, f"must be > 0, got {_fmt(x)}")
        return x

    def vector(self, value, path: str, n: int) -> np.ndarray:
        """Exactly ``n`` finite numbers."""
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            self.fail(path, f"expected {n} numbers, got {_kind(value)}")
        if len(value) != n:
            self.fail(path, f"expected {n} numbers, got {len(value)}")
        return np.array([self.number(x, f"{path}[{i}]") for i, x in enumerate(value)], dtype=float)

    def per_axis_positive(self, value, path: str) -> np.ndarray:
        """A positive scalar (same for x, y, z) or three positive numbers ``[x, y, z]``."""
        if isinstance(value, (list, tuple, np.ndarray)):
            out = self.vector(value, path, 3)
            for i, x in enumerate(out):
                if x <= 0:
                    self.fail(f"{path}[{i}]", f"must be > 0, got {_fmt(x)}")
            return out
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            self.fail(path, f"expected a number or [x, y, z], got {_kind(value)}")
        return np.full(3, self.positive(value, path))

    def string(self, value, path: str) -> str:
        """A non-empty string."""
        if not isinstance(value, str):
            self.fail(path, f"expected a string, got {_kind(value)}")
        if not value.strip():
            self.fail(path, "must not be empty")
        return value

    def boolean(self, value, path: str) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            self.fail(path, f"expected true or false, got {_kind(value)}")
        return bool(value)


def mission_from_dict(data, lines: dict[str, int] | None = None) -> Mission:
    """Validate a plain mission mapping (parsed YAML, or JSON from a plan file) into a ``Mission``.

    ``lines`` maps field paths (``vehicles[1].goal_m``) to YAML line numbers for the messages;
    ``load_mission`` supplies it. Rules (each violation is a ``MissionError`` naming the field):

    - only the schema's keys, at every level; ``name``, ``duration_s``, ``avoidance.radius_m``,
      ``vehicles`` (a non-empty list) and each vehicle's ``id``, ``start_m``, ``goal_m`` are
      required; numbers are finite reals (not booleans, NaN or inf), vectors have 3 numbers
      (2 for a cylinder's ``center_m``);
    - ``duration_s``, ``step_s``, ``radius_m`` > 0; ``vertical_scale`` >= 1;
      ``K = duration_s / step_s`` is whole (relative tolerance 1e-9) and ``K >= 3``;
    - velocity / acceleration / jerk limits are a scalar or ``[x, y, z]``, all > 0;
      ``position_min_m < position_max_m`` on every axis; absent position limits mean unbounded;
    - an obstacle is exactly one of ``sphere`` / ``cylinder``, with ``radius_m > 0`` and
      ``z_min_m < z_max_m``;
    - ``origin``: ``lat_deg`` in [-90, 90], ``lon_deg`` in [-180, 180], ``alt_m`` finite;
    - vehicle ids are non-empty and unique; ``connection`` is a non-empty string;
    - every start and goal lies in the position box and outside every obstacle;
    - any two starts, and any two goals, are at least ``R`` apart in the mission's metric
      ``||(dx, dy, dz / vertical_scale)||`` (exactly ``R`` is allowed).

    ``mission_from_dict(mission_to_dict(m))`` rebuilds ``m``.
    """
    r = _Reader(lines)
    top = r.mapping(data, "", (_TOP_REQUIRED, _TOP_OPTIONAL))

    name = r.string(top["name"], "name")
    duration_s = r.positive(top["duration_s"], "duration_s")
    step_s = r.positive(top["step_s"], "step_s") if "step_s" in top else DEFAULT_STEP_S

    avoidance = r.mapping(top["avoidance"], "avoidance", _AVOIDANCE_KEYS)
    radius_m = r.positive(avoidance["radius_m"], "avoidance.radius_m")
    vertical_scale = 1.0
    if "vertical_scale" in avoidance:
        vertical_scale = r.number(avoidance["vertical_scale"], "avoidance.vertical_scale")
        if vertical_scale < 1:
            r.fail("avoidance.vertical_scale", f"must be >= 1, got {_fmt(vertical_scale)}")

    limits = _limits(r, top.get("limits", {}), "limits" in top)
    obstacles = _obstacles(r, top["obstacles"]) if "obstacles" in top else ()
    origin = _origin(r, top["origin"]) if "origin" in top else None
    assign_goals = r.boolean(top["assign_goals"], "assign_goals") if "assign_goals" in top else False
    vehicles = _vehicles(r, top["vehicles"])

    # K = T / h must be a whole number of steps, and at least 3.
    k_real = duration_s / step_s
    k = round(k_real)
    if abs(k_real - k) > _REL_TOL * max(1.0, k_real):
        r.fail("duration_s", f"{_fmt(duration_s)} s is not a whole multiple of step_s "
               f"{_fmt(step_s)} s: K = duration_s / step_s = {k_real:.6g} would not be whole")
    if k < 3:
        r.fail("duration_s", f"K = duration_s / step_s = {k} steps; at least 3 are needed "
               f"(make step_s smaller or duration_s longer)")

    for i, v in enumerate(vehicles):
        for what, p in (("start_m", v.start_m), ("goal_m", v.goal_m)):
            _check_point(r, f"vehicles[{i}].{what}", p, limits, obstacles)
    _check_spacing(r, vehicles, "start_m", radius_m, vertical_scale)
    _check_spacing(r, vehicles, "goal_m", radius_m, vertical_scale)

    return Mission(name=name, duration_s=duration_s, radius_m=radius_m, vehicles=tuple(vehicles),
                   step_s=step_s, vertical_scale=vertical_scale, limits=limits,
                   obstacles=tuple(obstacles), origin=origin, assign_goals=assign_goals)


def _limits(r: _Reader, value, given: bool) -> Limits:
    if not given:
        return Limits()
    d = r.mapping(value, "limits", _LIMITS_KEYS)
    kw = {}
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
            r.fail(path, f"position_min_m must be < position_max_m on every axis; on {'xyz'[axis]} "
                   f"{_fmt(lo)} >= {_fmt(hi)}")
    return lim


def _obstacles(r: _Reader, value) -> list[Obstacle]:
    if not isinstance(value, (list, tuple)):
        r.fail("obstacles", f"expected a list of obstacles, got {_kind(value)}")
    out: list[Obstacle] = []
    for i, item in enumerate(value):
        path = f"obstacles[{i}]"
        if not isinstance(item, dict) or len(item) != 1 or next(iter(item)) not in ("sphere", "cylinder"):
            got = _kind(item)
            if isinstance(item, dict):
                got = f"keys {', '.join(map(str, item))}" if item else "an empty mapping"
            if isinstance(item, dict) and len(item) == 1:
                r.mapping(item, path, ((), ("sphere", "cylinder")))  # names the unknown key
            r.fail(path, f"expected exactly one of 'sphere' or 'cylinder', got {got}")
        kind, spec = next(iter(item.items()))
        p = f"{path}.{kind}"
        if kind == "sphere":
            d = r.mapping(spec, p, _SPHERE_KEYS)
            out.append(Sphere(center_m=r.vector(d["center_m"], f"{p}.center_m", 3),
                              radius_m=r.positive(d["radius_m"], f"{p}.radius_m")))
        else:
            d = r.mapping(spec, p, _CYLINDER_KEYS)
            center = r.vector(d["center_m"], f"{p}.center_m", 2)
            radius = r.positive(d["radius_m"], f"{p}.radius_m")
            z_min = r.number(d["z_min_m"], f"{p}.z_min_m") if "z_min_m" in d else -math.inf
            z_max = r.number(d["z_max_m"], f"{p}.z_max_m") if "z_max_m" in d else math.inf
            if not z_min < z_max:
                r.fail(f"{p}.z_max_m" if "z_max_m" in d else f"{p}.z_min_m",
                       f"z_min_m must be < z_max_m, got {_fmt(z_min)} >= {_fmt(z_max)}")
            out.append(Cylinder(center_m=center, radius_m=radius, z_min_m=z_min, z_max_m=z_max))
    return out


def _origin(r: _Reader, value) -> Origin:
    d = r.mapping(value, "origin", _ORIGIN_KEYS)
    lat = r.number(d["lat_deg"], "origin.lat_deg")
    lon = r.number(d["lon_deg"], "origin.lon_deg")
    alt = r.number(d["alt_m"], "origin.alt_m")
    if not -90 <= lat <= 90:
        r.fail("origin.lat_deg", f"must be in [-90, 90], got {_fmt(lat)}")
    if not -180 <= lon <= 180:
        r.fail("origin.lon_deg", f"must be in [-180, 180], got {_fmt(lon)}")
    return Origin(lat_deg=lat, lon_deg=lon, alt_m=alt)


def _vehicles(r: _Reader, value) -> list[Vehicle]:
    if not isinstance(value, (list, tuple)):
        r.fail("vehicles", f"expected a list of vehicles, got {_kind(value)}")
    if not value:
        r.fail("vehicles", "must list at least one vehicle")
    out: list[Vehicle] = []
    first_index: dict[str, int] = {}
    for i, item in enumerate(value):
        path = f"vehicles[{i}]"
        d = r.mapping(item, path, _VEHICLE_KEYS)
        vid = r.string(d["id"], f"{path}.id")
        if vid in first_index:
            j = first_index[vid]
            r.fail(f"{path}.id", f"duplicate vehicle id {vid!r}: vehicles[{j}] and vehicles[{i}] "
                   f"both use it")
        first_index[vid] = i
        connection = r.string(d["connection"], f"{path}.connection") if "connection" in d else None
        out.append(Vehicle(id=vid, start_m=r.vector(d["start_m"], f"{path}.start_m", 3),
                           goal_m=r.vector(d["goal_m"], f"{path}.goal_m", 3), connection=connection))
    return out


def _check_point(r: _Reader, path: str, p: np.ndarray, limits: Limits, obstacles) -> None:
    """``p`` lies inside the position box (bounds inclusive) and not strictly inside any obstacle
    (on its surface is allowed, to a relative tolerance of 1e-9)."""
    for axis in range(3):
        if p[axis] < limits.position_min_m[axis]:
            r.fail(path, f"{_fmt_vec(p)} is outside the position box: {'xyz'[axis]} {_fmt(p[axis])} "
                   f"< limits.position_min_m {_fmt(limits.position_min_m[axis])}")
        if p[axis] > limits.position_max_m[axis]:
            r.fail(path, f"{_fmt_vec(p)} is outside the position box: {'xyz'[axis]} {_fmt(p[axis])} "
                   f"> limits.position_max_m {_fmt(limits.position_max_m[axis])}")
    for j, ob in enumerate(obstacles):
        if isinstance(ob, Sphere):
            inside = np.linalg.norm(p - ob.center_m) < ob.radius_m * (1 - _REL_TOL)
            what = f"sphere at {_fmt_vec(ob.center_m)}, radius {_fmt(ob.radius_m)} m"
        else:
            inside = (np.linalg.norm(p[:2] - ob.center_m) < ob.radius_m * (1 - _REL_TOL)
                      and ob.z_min_m <= p[2] <= ob.z_max_m)
            what = f"cylinder at {_fmt_vec(ob.center_m)}, radius {_fmt(ob.radius_m)} m"
        if inside:
            r.fail(path, f"{_fmt_vec(p)} is inside obstacles[{j}] ({what})")


def _check_spacing(r: _Reader, vehicles: list[Vehicle], what: str, radius_m: float,
                   vertical_scale: float) -> None:
    """No two starts (or goals) closer than R in ``||(dx, dy, dz / s)||``; exactly R is allowed."""
    if len(vehicles) < 2:
        return
    pts = np.array([getattr(v, what) for v in vehicles]) * np.array([1.0, 1.0, 1.0 / vertical_scale])
    diff = pts[:, None, :] - pts[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    dist[np.tril_indices(len(vehicles))] = np.inf
    i, j = np.unravel_index(np.argmin(dist), dist.shape)
    d = dist[i, j]
    if d < radius_m * (1 - _REL_TOL):
        metric = "" if vertical_scale == 1 else f", measured as ||(dx, dy, dz/{_fmt(vertical_scale)})||"
        noun = "starts" if what == "start_m" else "goals"
        r.fail(f"vehicles[{j}].{what}",
               f"{noun} of {vehicles[i].id} (vehicles[{i}]) and {vehicles[j].id} (vehicles[{j}]) are "
               f"{_fmt(d)} m apart, less than avoidance.radius_m {_fmt(radius_m)}{metric}")
