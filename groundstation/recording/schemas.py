"""The JSON schemas of every channel, embedded in the files (``jsonschema`` encoding).

The ``foxglove.*`` ones follow Foxglove's published message schemas (docs.foxglove.dev,
"Message schemas"): same titles, fields, types and enums; the ``groundstation.*`` ones are ours
(docs/recording.md). ``SCHEMAS`` maps each schema's title to it.

Why this module is long: it is data, one JSON schema literal per channel, kept together so that
the files' schemas can be read, and compared with Foxglove's, in one place.
"""

from __future__ import annotations

from groundstation.trajectory import PLAN_FORMAT

#: The kinds of ``/events`` (``groundstation.event``).
EVENT_KINDS = ("arm", "disarm", "mode", "takeoff", "start", "formation", "abort", "error", "land", "info", "rejected")


def _obj(title: str, description: str, properties: dict) -> dict:
    return {"title": title, "description": description, "type": "object", "properties": properties}


def _typed(kind: str, description: str, **extra) -> dict:
    return {"type": kind, "description": description, **extra}


def _array(items: dict, description: str, **extra) -> dict:
    return {"type": "array", "items": items, "description": description, **extra}


def _enum(title: str, description: str, names: list[str]) -> dict:
    return {
        "title": title,
        "description": description,
        "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)],
    }


def _time_schema(description: str) -> dict:
    return {
        "type": "object",
        "title": "time",
        "description": description,
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
    }


def _duration_schema(description: str) -> dict:
    return {
        "type": "object",
        "title": "duration",
        "description": description,
        "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
    }


def _vector3(description: str, title: str = "foxglove.Vector3") -> dict:
    return _obj(title, description, {a: _typed("number", f"{a} coordinate length") for a in "xyz"})


def _point3(description: str) -> dict:
    return _obj("foxglove.Point3", description, {a: _typed("number", f"{a} coordinate position") for a in "xyz"})


def _quaternion(description: str) -> dict:
    return _obj("foxglove.Quaternion", description, {a: _typed("number", f"{a} value") for a in "xyzw"})


def _pose(description: str) -> dict:
    return _obj(
        "foxglove.Pose",
        description,
        {
            "position": _vector3("Point denoting position in 3D space"),
            "orientation": _quaternion("Quaternion denoting orientation in 3D space"),
        },
    )


def _color(description: str) -> dict:
    return _obj(
        "foxglove.Color",
        description,
        {
            c: _typed("number", f"{name} value between 0 and 1")
            for c, name in (("r", "Red"), ("g", "Green"), ("b", "Blue"), ("a", "Alpha"))
        },
    )


def _scene_update_schema() -> dict:
    """``foxglove.SceneUpdate`` with every primitive type of ``foxglove.SceneEntity``."""
    indices = _array({"type": "integer", "minimum": 0}, "Indices into the `points` and `colors` arrays")
    primitives = {
        "arrows": _obj(
            "foxglove.ArrowPrimitive",
            "A primitive representing an arrow",
            {
                "pose": _pose("Position of the arrow's tail and orientation of the arrow"),
                "shaft_length": _typed("number", "Length of the arrow shaft"),
                "shaft_diameter": _typed("number", "Diameter of the arrow shaft"),
                "head_length": _typed("number", "Length of the arrow head"),
                "head_diameter": _typed("number", "Diameter of the arrow head"),
                "color": _color("Color of the arrow"),
            },
        ),
        "cubes": _obj(
            "foxglove.CubePrimitive",
            "A primitive representing a cube or rectangular prism",
            {
                "pose": _pose("Position of the center of the cube and orientation of the cube"),
                "size": _vector3("Size of the cube along each axis"),
                "color": _color("Color of the cube"),
            },
        ),
        "spheres": _obj(
            "foxglove.SpherePrimitive",
            "A primitive representing a sphere or ellipsoid",
            {
                "pose": _pose("Position of the center of the sphere and orientation of the sphere"),
                "size": _vector3("Size (diameter) of the sphere along each axis"),
                "color": _color("Color of the sphere"),
            },
        ),
        "cylinders": _obj(
            "foxglove.CylinderPrimitive",
            "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
            {
                "pose": _pose("Position of the center of the cylinder and orientation of the cylinder"),
                "size": _vector3("Size of the cylinder's bounding box"),
                "bottom_scale": _typed("number", "0-1, ratio of the bottom face diameter to the box's"),
                "top_scale": _typed("number", "0-1, ratio of the top face diameter to the box's"),
                "color": _color("Color of the cylinder"),
            },
        ),
        "lines": _obj(
            "foxglove.LinePrimitive",
            "A primitive representing a series of points connected by lines",
            {
                "type": _enum(
                    "foxglove.LineType", "Drawing primitive to use for lines", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]
                ),
                "pose": _pose("Origin of lines relative to reference frame"),
                "thickness": _typed("number", "Line thickness"),
                "scale_invariant": _typed(
                    "boolean", "Whether `thickness` is in screen pixels (true) or world units (false)"
                ),
                "points": _array(_point3("Point in 3D space"), "Points along the line"),
                "color": _color("Solid color to use for the whole line"),
                "colors": _array(_color("Color of one point"), "Per-point colors"),
                "indices": indices,
            },
        ),
        "triangles": _obj(
            "foxglove.TriangleListPrimitive",
            "A primitive representing a set of triangles or a surface tiled by triangles",
            {
                "pose": _pose("Origin of triangles relative to reference frame"),
                "points": _array(_point3("Point in 3D space"), "Vertices, as a list of triples"),
                "color": _color("Solid color to use for the whole shape"),
                "colors": _array(_color("Color of one vertex"), "Per-vertex colors"),
                "indices": indices,
            },
        ),
        "texts": _obj(
            "foxglove.TextPrimitive",
            "A primitive representing a text label",
            {
                "pose": _pose("Position of the center of the text box and orientation of the text"),
                "billboard": _typed("boolean", "Whether the text always faces the camera"),
                "font_size": _typed("number", "Font size (height of one line of text)"),
                "scale_invariant": _typed("boolean", "Whether `font_size` is in screen pixels"),
                "color": _color("Color of the text"),
                "text": _typed("string", "Text"),
            },
        ),
        "models": _obj(
            "foxglove.ModelPrimitive",
            "A primitive representing a 3D model file loaded from an external URL or embedded data",
            {
                "pose": _pose("Origin of model relative to reference frame"),
                "scale": _vector3("Scale factor to apply to the model along each axis"),
                "color": _color("Solid color to use for the whole model if `override_color` is true"),
                "override_color": _typed("boolean", "Whether to use `color` instead of the model's materials"),
                "url": _typed("string", "URL pointing to model file"),
                "media_type": _typed("string", "Media type of embedded model"),
                "data": _typed("string", "Embedded model", contentEncoding="base64"),
            },
        ),
    }
    entity = _obj(
        "foxglove.SceneEntity",
        "A visual element in a 3D scene. An entity may be composed "
        "of multiple primitives which all share the same frame of reference.",
        {
            "timestamp": _time_schema("Timestamp of the entity"),
            "frame_id": _typed("string", "Frame of reference"),
            "id": _typed("string", "Identifier for the entity; replaces any prior entity with the same id"),
            "lifetime": _duration_schema("Length of time after which the entity is removed (0: never)"),
            "frame_locked": _typed("boolean", "Whether the entity follows `frame_id` as it moves"),
            "metadata": _array(
                _obj(
                    "foxglove.KeyValuePair",
                    "A key with its associated value",
                    {"key": _typed("string", "Key"), "value": _typed("string", "Value")},
                ),
                "Additional user-provided metadata associated with the entity",
            ),
            **{name: _array(item, f"{name.capitalize()} primitives") for name, item in primitives.items()},
        },
    )
    deletion = _obj(
        "foxglove.SceneEntityDeletion",
        "Command to remove previously published entities",
        {
            "timestamp": _time_schema("Only matching entities earlier than this timestamp are deleted"),
            "type": _enum(
                "foxglove.SceneEntityDeletionType", "Type of deletion action to perform", ["MATCHING_ID", "ALL"]
            ),
            "id": _typed("string", "Identifier which must match if `type` is `MATCHING_ID`"),
        },
    )
    return _obj(
        "foxglove.SceneUpdate",
        "An update to the entities displayed in a 3D scene",
        {
            "deletions": _array(deletion, "Scene entities to delete"),
            "entities": _array(entity, "Scene entities to add or replace"),
        },
    )


def _pose_in_frame_schema() -> dict:
    return _obj(
        "foxglove.PoseInFrame",
        "A timestamped pose for an object or reference frame in 3D space",
        {
            "timestamp": _time_schema("Timestamp of pose"),
            "frame_id": _typed("string", "Frame of reference for pose position and orientation"),
            "pose": _pose("Pose in 3D space"),
        },
    )


def _poses_in_frame_schema() -> dict:
    return _obj(
        "foxglove.PosesInFrame",
        "An array of timestamped poses for an object or reference frame in 3D space",
        {
            "timestamp": _time_schema("Timestamp of pose"),
            "frame_id": _typed("string", "Frame of reference for pose position and orientation"),
            "poses": _array(_pose("Pose in 3D space"), "Poses in 3D space"),
        },
    )


def _location_fix_schema() -> dict:
    return _obj(
        "foxglove.LocationFix",
        "A navigation satellite fix for any Global Navigation Satellite System",
        {
            "timestamp": _time_schema("Timestamp of the message"),
            "frame_id": _typed("string", "Frame for the sensor"),
            "latitude": _typed("number", "Latitude in degrees"),
            "longitude": _typed("number", "Longitude in degrees"),
            "altitude": _typed("number", "Altitude in meters"),
            "position_covariance": _array(
                {"type": "number"}, "Position covariance (m^2), ENU, row-major", minItems=9, maxItems=9
            ),
            "position_covariance_type": _enum(
                "foxglove.PositionCovarianceType",
                "If `position_covariance` is available, `position_covariance_type` "
                "must be set to indicate the type of covariance.",
                ["UNKNOWN", "APPROXIMATED", "DIAGONAL_KNOWN", "KNOWN"],
            ),
        },
    )


def _log_schema() -> dict:
    return _obj(
        "foxglove.Log",
        "A log message",
        {
            "timestamp": _time_schema("Timestamp of log message"),
            "level": _enum("foxglove.LogLevel", "Log level", ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]),
            "message": _typed("string", "Log message"),
            "name": _typed("string", "Process or node name"),
            "file": _typed("string", "Filename"),
            "line": _typed("integer", "Line number in the file", minimum=0),
        },
    )


_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_VEC3_OR_NULL = {"oneOf": [_VEC3, {"type": "null"}]}
_SCALAR_OR_VEC3 = {"oneOf": [{"type": "number"}, _VEC3]}


def _mission_schema() -> dict:
    """The ``groundstation.mission.v1`` mapping (DESIGN.md) as JSON Schema."""
    vehicle = {
        "type": "object",
        "required": ["id", "start_m", "goal_m"],
        "additionalProperties": False,
        "properties": {"id": {"type": "string"}, "start_m": _VEC3, "goal_m": _VEC3, "connection": {"type": "string"}},
    }
    sphere = {"type": "object", "properties": {"center_m": _VEC3, "radius_m": {"type": "number"}}}
    cylinder = {
        "type": "object",
        "properties": {
            "center_m": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
            "radius_m": {"type": "number"},
            "z_min_m": {"type": "number"},
            "z_max_m": {"type": "number"},
        },
    }
    return {
        "title": "groundstation.mission.v1",
        "type": "object",
        "additionalProperties": False,
        "description": "A groundstation mission: vehicles with starts and goals at rest, duration, "
        "step, avoidance radius, limits, obstacles (local ENU metres, seconds)",
        "required": ["name", "duration_s", "avoidance", "vehicles"],
        "properties": {
            "name": {"type": "string"},
            "duration_s": {"type": "number"},
            "step_s": {"type": "number"},
            "avoidance": {
                "type": "object",
                "properties": {"radius_m": {"type": "number"}, "vertical_scale": {"type": "number"}},
            },
            "limits": {
                "type": "object",
                "properties": {
                    "position_min_m": _VEC3,
                    "position_max_m": _VEC3,
                    "velocity_max_mps": _SCALAR_OR_VEC3,
                    "acceleration_max_mps2": _SCALAR_OR_VEC3,
                    "jerk_max_mps3": _SCALAR_OR_VEC3,
                },
            },
            "obstacles": {
                "type": "array",
                "items": {"type": "object", "properties": {"sphere": sphere, "cylinder": cylinder}},
            },
            "origin": {
                "type": "object",
                "properties": {
                    "lat_deg": {"type": "number"},
                    "lon_deg": {"type": "number"},
                    "alt_m": {"type": "number"},
                },
            },
            "assign_goals": {"type": "boolean"},
            "vehicles": {"type": "array", "items": vehicle, "minItems": 1},
        },
    }


def _plan_schema() -> dict:
    """``groundstation.plan.v1`` (DESIGN.md, plan export) plus the goal ``assignment``."""
    samples = {"type": "array", "items": _VEC3}
    vehicle = {
        "type": "object",
        "required": ["id", "t_s", "position_m", "velocity_mps", "acceleration_mps2"],
        "properties": {
            "id": {"type": "string"},
            "t_s": {"type": "array", "items": {"type": "number"}},
            "position_m": samples,
            "velocity_mps": samples,
            "acceleration_mps2": samples,
        },
    }
    return {
        "title": PLAN_FORMAT,
        "type": "object",
        "description": "Samples every step_s from 0 to duration_s; acceleration_mps2[k] is held on "
        "[t_k, t_k+1); positions and velocities are its exact integrals (ENU, m, s)",
        "required": ["format", "mission", "frame", "step_s", "duration_s", "vehicles"],
        "properties": {
            "format": {"const": PLAN_FORMAT},
            "mission": {"type": "string"},
            "frame": {"const": "ENU"},
            "step_s": {"type": "number"},
            "duration_s": {"type": "number"},
            "vehicles": {"type": "array", "items": vehicle},
            "assignment": {
                "description": "assignment[i]: index of the mission goal vehicle i flies to",
                "oneOf": [{"type": "array", "items": {"type": "integer"}}, {"type": "null"}],
            },
            "formations": {
                "description": "a show's formations, in order: vehicle i holds point "
                "assignment[i] of the formation from arrive_s to leave_s",
                "type": "array",
                "items": _formation_span_schema(),
            },
        },
    }


def _formation_span_schema() -> dict:
    return {
        "type": "object",
        "required": ["name", "arrive_s", "leave_s", "assignment"],
        "properties": {
            "name": {"type": "string"},
            "arrive_s": {"type": "number"},
            "leave_s": {"type": "number"},
            "assignment": {"type": "array", "items": {"type": "integer"}},
        },
    }


def _show_schema() -> dict:
    """The ``groundstation.show.v1`` mapping (DESIGN.md) as JSON Schema."""
    mission = _mission_schema()["properties"]
    vehicle = {
        "type": "object",
        "required": ["id", "start_m"],
        "additionalProperties": False,
        "properties": {"id": {"type": "string"}, "start_m": _VEC3, "connection": {"type": "string"}},
    }
    formation = {
        "type": "object",
        "required": ["name", "transition_s", "points_m"],
        "additionalProperties": False,
        "properties": {
            "name": {"type": "string"},
            "transition_s": {"oneOf": [{"type": "number"}, {"const": "auto"}]},
            "hold_s": {"type": "number"},
            "assign": {"enum": ["free", "fixed"]},
            "points_m": {"type": "array", "items": _VEC3},
        },
    }
    return {
        "title": "groundstation.show.v1",
        "type": "object",
        "additionalProperties": False,
        "description": "A groundstation show: a fleet's start points, then formations flown in order, "
        "each reached in transition_s and held hold_s (local ENU metres, seconds)",
        "required": ["name", "avoidance", "vehicles", "formations"],
        "properties": {
            **{k: mission[k] for k in ("name", "step_s", "avoidance", "limits", "obstacles", "origin")},
            "vehicles": {"type": "array", "items": vehicle, "minItems": 1},
            "formations": {"type": "array", "items": formation, "minItems": 1},
        },
    }


def _formation_event_schema() -> dict:
    return {
        "title": "groundstation.formation",
        "type": "object",
        "description": "A show's fleet arrives at or leaves a formation (log time: plan time)",
        "required": ["event", "index", "name", "arrive_s", "leave_s", "assignment"],
        "properties": {
            "event": {"enum": ["arrive", "leave"]},
            "index": {"type": "integer"},
            **_formation_span_schema()["properties"],
        },
    }


def _stats_schema() -> dict:
    iteration = {
        "type": "object",
        "properties": {
            "iteration": {"type": "integer"},
            "objective": {"type": "number"},
            "max_violation_m": {"type": "number"},
            "trust_region_m": {"type": "number"},
            "time_s": {"type": "number"},
        },
    }
    return {
        "title": "groundstation.plan_stats",
        "type": "object",
        "description": "How the plan was found: solver, per-SCP-iteration progress, timings",
        "properties": {
            "solver": {"type": "string"},
            "solve_time_s": {"type": "number"},
            "iterations": {"type": "array", "items": iteration},
        },
    }


def _vehicle_state_schema() -> dict:
    return {
        "title": "groundstation.vehicle_state",
        "type": "object",
        "description": "A vehicle's decoded state, local ENU (m, m/s); null when not known",
        "required": ["vehicle_id", "position_m"],
        "properties": {
            "vehicle_id": {"type": "string"},
            "position_m": _VEC3,
            "velocity_mps": _VEC3_OR_NULL,
            "setpoint_m": _VEC3_OR_NULL,
        },
    }


def _event_schema() -> dict:
    return {
        "title": "groundstation.event",
        "type": "object",
        "description": "Something the ground station did or saw (arm, mode change, abort, error)",
        "required": ["kind", "message"],
        "properties": {
            "kind": {"enum": list(EVENT_KINDS)},
            "vehicle_id": {"type": ["string", "null"]},
            "message": {"type": "string"},
            "data": {"type": "object"},
        },
    }


def _recording_schema() -> dict:
    return {
        "title": "groundstation.recording",
        "type": "object",
        "description": "First message of a flight recording: what it is and when it started",
        "properties": {"format": {"const": "groundstation.flight.v1"}, "start_ns": {"type": "integer"}},
    }


SCHEMAS: dict[str, dict] = {
    s["title"]: s
    for s in (
        _scene_update_schema(),
        _pose_in_frame_schema(),
        _poses_in_frame_schema(),
        _location_fix_schema(),
        _log_schema(),
        _mission_schema(),
        _plan_schema(),
        _stats_schema(),
        _vehicle_state_schema(),
        _event_schema(),
        _recording_schema(),
        _show_schema(),
        _formation_event_schema(),
    )
}
