"""MCAP plan files and flight recordings: the only module that touches the ``mcap`` library.

Every channel uses the JSON message encoding with a ``jsonschema`` schema (no protobuf), except
the raw MAVLink channels, which carry the frames' bytes unchanged (message encoding
``mavlink2``, no schema). Topics and schemas are documented in docs/recording.md.

A **plan file** (``write_plan_mcap`` / ``read_plan_mcap``) holds, at log time 0:

- ``/mission``     the mission (``mission_to_dict``), schema ``groundstation.mission.v1``;
- ``/plan``        the ``groundstation.plan.v1`` document plus ``assignment``;
- ``/plan/stats``  the solver statistics (``Plan.stats``);
- ``/plan/paths``  a ``foxglove.SceneUpdate``: each path as a line strip, start/goal spheres,
  the obstacles;

and a timeline with log time = plan time, so scrubbing Foxglove's timeline flies the plan:

- ``/plan/poses``     ``foxglove.PosesInFrame``, every vehicle (mission order) at ``rate_hz``;
- ``/plan/vehicles``  ``foxglove.SceneUpdate``, one ellipsoid per vehicle whose size is the
  avoidance volume (two vehicles touch exactly when they are ``R`` apart).

A **flight recording** (``FlightRecorder`` / ``read_flight``) holds the plan it flew (the four
plan topics above, at the start time), every MAVLink frame on ``/mavlink/<id>/rx|tx``, decoded
vehicle states on ``/vehicles/<id>/...`` and the ground station's events on ``/events``. It is
written in chunks that are closed and fsync'ed at least once per ``flush_interval_s``, so after a
crash or ``kill -9`` ``read_flight`` still reads everything up to the last flush.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import RecordLengthLimitExceeded
from mcap.records import Channel, Chunk, Footer, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from groundstation.errors import InputError, MissionError
from groundstation.mission import Sphere, mission_from_dict, mission_to_dict
from groundstation.show import show_from_dict, show_to_dict
from groundstation.trajectory import PLAN_FORMAT, FormationSpan, Plan, trajectories_from_json

MCAP_MAGIC = b"\x89MCAP0\r\n"
FRAME_ID = "world"
MAVLINK_ENCODING = "mavlink2"
EVENT_KINDS = ("arm", "disarm", "mode", "takeoff", "start", "formation", "abort", "error", "land", "info")

#: Matplotlib's "tab10" palette, so Foxglove and ``gs show`` colour vehicle i alike.
PALETTE_RGB = [(0.122, 0.467, 0.706), (1.000, 0.498, 0.055), (0.173, 0.627, 0.173),
               (0.839, 0.153, 0.157), (0.580, 0.404, 0.741), (0.549, 0.337, 0.294),
               (0.890, 0.467, 0.761), (0.498, 0.498, 0.498), (0.737, 0.741, 0.133),
               (0.090, 0.745, 0.812)]


# =============================================================================================
# JSON schemas. The foxglove.* ones follow the published Foxglove message schemas
# (docs.foxglove.dev, "Message schemas"): same titles, fields, types and enums.
# =============================================================================================

def _obj(title: str, description: str, properties: dict) -> dict:
    return {"title": title, "description": description, "type": "object", "properties": properties}


def _typed(kind: str, description: str, **extra) -> dict:
    return {"type": kind, "description": description, **extra}


def _array(items: dict, description: str, **extra) -> dict:
    return {"type": "array", "items": items, "description": description, **extra}


def _enum(title: str, description: str, names: list[str]) -> dict:
    return {"title": title, "description": description,
            "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


def _time_schema(description: str) -> dict:
    return {"type": "object", "title": "time", "description": description,
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _duration_schema(description: str) -> dict:
    return {"type": "object", "title": "duration", "description": description,
            "properties": {"sec": {"type": "integer"},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _vector3(description: str, title: str = "foxglove.Vector3") -> dict:
    return _obj(title, description, {a: _typed("number", f"{a} coordinate length") for a in "xyz"})


def _point3(description: str) -> dict:
    return _obj("foxglove.Point3", description, {a: _typed("number", f"{a} coordinate position")
                                                 for a in "xyz"})


def _quaternion(description: str) -> dict:
    return _obj("foxglove.Quaternion", description, {a: _typed("number", f"{a} value") for a in "xyzw"})


def _pose(description: str) -> dict:
    return _obj("foxglove.Pose", description, {
        "position": _vector3("Point denoting position in 3D space"),
        "orientation": _quaternion("Quaternion denoting orientation in 3D space"),
    })


def _color(description: str) -> dict:
    return _obj("foxglove.Color", description, {
        c: _typed("number", f"{name} value between 0 and 1")
        for c, name in (("r", "Red"), ("g", "Green"), ("b", "Blue"), ("a", "Alpha"))})


def _scene_update_schema() -> dict:
    """``foxglove.SceneUpdate`` with every primitive type of ``foxglove.SceneEntity``."""
    indices = _array({"type": "integer", "minimum": 0}, "Indices into the `points` and `colors` arrays")
    primitives = {
        "arrows": _obj("foxglove.ArrowPrimitive", "A primitive representing an arrow", {
            "pose": _pose("Position of the arrow's tail and orientation of the arrow"),
            "shaft_length": _typed("number", "Length of the arrow shaft"),
            "shaft_diameter": _typed("number", "Diameter of the arrow shaft"),
            "head_length": _typed("number", "Length of the arrow head"),
            "head_diameter": _typed("number", "Diameter of the arrow head"),
            "color": _color("Color of the arrow")}),
        "cubes": _obj("foxglove.CubePrimitive", "A primitive representing a cube or rectangular prism", {
            "pose": _pose("Position of the center of the cube and orientation of the cube"),
            "size": _vector3("Size of the cube along each axis"),
            "color": _color("Color of the cube")}),
        "spheres": _obj("foxglove.SpherePrimitive", "A primitive representing a sphere or ellipsoid", {
            "pose": _pose("Position of the center of the sphere and orientation of the sphere"),
            "size": _vector3("Size (diameter) of the sphere along each axis"),
            "color": _color("Color of the sphere")}),
        "cylinders": _obj("foxglove.CylinderPrimitive", "A primitive representing a cylinder, elliptic "
                          "cylinder, or truncated cone", {
            "pose": _pose("Position of the center of the cylinder and orientation of the cylinder"),
            "size": _vector3("Size of the cylinder's bounding box"),
            "bottom_scale": _typed("number", "0-1, ratio of the bottom face diameter to the box's"),
            "top_scale": _typed("number", "0-1, ratio of the top face diameter to the box's"),
            "color": _color("Color of the cylinder")}),
        "lines": _obj("foxglove.LinePrimitive", "A primitive representing a series of points connected "
                      "by lines", {
            "type": _enum("foxglove.LineType", "Drawing primitive to use for lines",
                          ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]),
            "pose": _pose("Origin of lines relative to reference frame"),
            "thickness": _typed("number", "Line thickness"),
            "scale_invariant": _typed("boolean", "Whether `thickness` is in screen pixels (true) or "
                                      "world units (false)"),
            "points": _array(_point3("Point in 3D space"), "Points along the line"),
            "color": _color("Solid color to use for the whole line"),
            "colors": _array(_color("Color of one point"), "Per-point colors"),
            "indices": indices}),
        "triangles": _obj("foxglove.TriangleListPrimitive", "A primitive representing a set of "
                          "triangles or a surface tiled by triangles", {
            "pose": _pose("Origin of triangles relative to reference frame"),
            "points": _array(_point3("Point in 3D space"), "Vertices, as a list of triples"),
            "color": _color("Solid color to use for the whole shape"),
            "colors": _array(_color("Color of one vertex"), "Per-vertex colors"),
            "indices": indices}),
        "texts": _obj("foxglove.TextPrimitive", "A primitive representing a text label", {
            "pose": _pose("Position of the center of the text box and orientation of the text"),
            "billboard": _typed("boolean", "Whether the text always faces the camera"),
            "font_size": _typed("number", "Font size (height of one line of text)"),
            "scale_invariant": _typed("boolean", "Whether `font_size` is in screen pixels"),
            "color": _color("Color of the text"),
            "text": _typed("string", "Text")}),
        "models": _obj("foxglove.ModelPrimitive", "A primitive representing a 3D model file loaded "
                       "from an external URL or embedded data", {
            "pose": _pose("Origin of model relative to reference frame"),
            "scale": _vector3("Scale factor to apply to the model along each axis"),
            "color": _color("Solid color to use for the whole model if `override_color` is true"),
            "override_color": _typed("boolean", "Whether to use `color` instead of the model's materials"),
            "url": _typed("string", "URL pointing to model file"),
            "media_type": _typed("string", "Media type of embedded model"),
            "data": _typed("string", "Embedded model", contentEncoding="base64")}),
    }
    entity = _obj("foxglove.SceneEntity", "A visual element in a 3D scene. An entity may be composed "
                  "of multiple primitives which all share the same frame of reference.", {
        "timestamp": _time_schema("Timestamp of the entity"),
        "frame_id": _typed("string", "Frame of reference"),
        "id": _typed("string", "Identifier for the entity; replaces any prior entity with the same id"),
        "lifetime": _duration_schema("Length of time after which the entity is removed (0: never)"),
        "frame_locked": _typed("boolean", "Whether the entity follows `frame_id` as it moves"),
        "metadata": _array(_obj("foxglove.KeyValuePair", "A key with its associated value", {
            "key": _typed("string", "Key"), "value": _typed("string", "Value")}),
            "Additional user-provided metadata associated with the entity"),
        **{name: _array(item, f"{name.capitalize()} primitives") for name, item in primitives.items()},
    })
    deletion = _obj("foxglove.SceneEntityDeletion", "Command to remove previously published entities", {
        "timestamp": _time_schema("Only matching entities earlier than this timestamp are deleted"),
        "type": _enum("foxglove.SceneEntityDeletionType", "Type of deletion action to perform",
                      ["MATCHING_ID", "ALL"]),
        "id": _typed("string", "Identifier which must match if `type` is `MATCHING_ID`")})
    return _obj("foxglove.SceneUpdate", "An update to the entities displayed in a 3D scene", {
        "deletions": _array(deletion, "Scene entities to delete"),
        "entities": _array(entity, "Scene entities to add or replace")})


def _pose_in_frame_schema() -> dict:
    return _obj("foxglove.PoseInFrame", "A timestamped pose for an object or reference frame in 3D space", {
        "timestamp": _time_schema("Timestamp of pose"),
        "frame_id": _typed("string", "Frame of reference for pose position and orientation"),
        "pose": _pose("Pose in 3D space")})


def _poses_in_frame_schema() -> dict:
    return _obj("foxglove.PosesInFrame", "An array of timestamped poses for an object or reference "
                "frame in 3D space", {
        "timestamp": _time_schema("Timestamp of pose"),
        "frame_id": _typed("string", "Frame of reference for pose position and orientation"),
        "poses": _array(_pose("Pose in 3D space"), "Poses in 3D space")})


def _location_fix_schema() -> dict:
    return _obj("foxglove.LocationFix", "A navigation satellite fix for any Global Navigation "
                "Satellite System", {
        "timestamp": _time_schema("Timestamp of the message"),
        "frame_id": _typed("string", "Frame for the sensor"),
        "latitude": _typed("number", "Latitude in degrees"),
        "longitude": _typed("number", "Longitude in degrees"),
        "altitude": _typed("number", "Altitude in meters"),
        "position_covariance": _array({"type": "number"}, "Position covariance (m^2), ENU, row-major",
                                      minItems=9, maxItems=9),
        "position_covariance_type": _enum("foxglove.PositionCovarianceType",
                                          "If `position_covariance` is available, `position_covariance_type` "
                                          "must be set to indicate the type of covariance.",
                                          ["UNKNOWN", "APPROXIMATED", "DIAGONAL_KNOWN", "KNOWN"])})


def _log_schema() -> dict:
    return _obj("foxglove.Log", "A log message", {
        "timestamp": _time_schema("Timestamp of log message"),
        "level": _enum("foxglove.LogLevel", "Log level",
                       ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]),
        "message": _typed("string", "Log message"),
        "name": _typed("string", "Process or node name"),
        "file": _typed("string", "Filename"),
        "line": _typed("integer", "Line number in the file", minimum=0)})


_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_VEC3_OR_NULL = {"oneOf": [_VEC3, {"type": "null"}]}
_SCALAR_OR_VEC3 = {"oneOf": [{"type": "number"}, _VEC3]}


def _mission_schema() -> dict:
    """The ``groundstation.mission.v1`` mapping (DESIGN.md) as JSON Schema."""
    vehicle = {"type": "object", "required": ["id", "start_m", "goal_m"], "additionalProperties": False,
               "properties": {"id": {"type": "string"}, "start_m": _VEC3, "goal_m": _VEC3,
                              "connection": {"type": "string"}}}
    sphere = {"type": "object", "properties": {"center_m": _VEC3, "radius_m": {"type": "number"}}}
    cylinder = {"type": "object", "properties": {
        "center_m": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
        "radius_m": {"type": "number"}, "z_min_m": {"type": "number"}, "z_max_m": {"type": "number"}}}
    return {
        "title": "groundstation.mission.v1", "type": "object", "additionalProperties": False,
        "description": "A groundstation mission: vehicles with starts and goals at rest, duration, "
                       "step, avoidance radius, limits, obstacles (local ENU metres, seconds)",
        "required": ["name", "duration_s", "avoidance", "vehicles"],
        "properties": {
            "name": {"type": "string"},
            "duration_s": {"type": "number"},
            "step_s": {"type": "number"},
            "avoidance": {"type": "object", "properties": {"radius_m": {"type": "number"},
                                                          "vertical_scale": {"type": "number"}}},
            "limits": {"type": "object", "properties": {
                "position_min_m": _VEC3, "position_max_m": _VEC3,
                "velocity_max_mps": _SCALAR_OR_VEC3, "acceleration_max_mps2": _SCALAR_OR_VEC3,
                "jerk_max_mps3": _SCALAR_OR_VEC3}},
            "obstacles": {"type": "array", "items": {"type": "object", "properties": {
                "sphere": sphere, "cylinder": cylinder}}},
            "origin": {"type": "object", "properties": {"lat_deg": {"type": "number"},
                                                       "lon_deg": {"type": "number"},
                                                       "alt_m": {"type": "number"}}},
            "assign_goals": {"type": "boolean"},
            "vehicles": {"type": "array", "items": vehicle, "minItems": 1},
        },
    }


def _plan_schema() -> dict:
    """``groundstation.plan.v1`` (DESIGN.md, plan export) plus the goal ``assignment``."""
    samples = {"type": "array", "items": _VEC3}
    vehicle = {"type": "object", "required": ["id", "t_s", "position_m", "velocity_mps", "acceleration_mps2"],
               "properties": {"id": {"type": "string"},
                              "t_s": {"type": "array", "items": {"type": "number"}},
                              "position_m": samples, "velocity_mps": samples, "acceleration_mps2": samples}}
    return {
        "title": PLAN_FORMAT, "type": "object",
        "description": "Samples every step_s from 0 to duration_s; acceleration_mps2[k] is held on "
                       "[t_k, t_k+1); positions and velocities are its exact integrals (ENU, m, s)",
        "required": ["format", "mission", "frame", "step_s", "duration_s", "vehicles"],
        "properties": {
            "format": {"const": PLAN_FORMAT}, "mission": {"type": "string"}, "frame": {"const": "ENU"},
            "step_s": {"type": "number"}, "duration_s": {"type": "number"},
            "vehicles": {"type": "array", "items": vehicle},
            "assignment": {"description": "assignment[i]: index of the mission goal vehicle i flies to",
                           "oneOf": [{"type": "array", "items": {"type": "integer"}}, {"type": "null"}]},
            "formations": {"description": "a show's formations, in order: vehicle i holds point "
                                          "assignment[i] of the formation from arrive_s to leave_s",
                           "type": "array", "items": _formation_span_schema()},
        },
    }


def _formation_span_schema() -> dict:
    return {"type": "object", "required": ["name", "arrive_s", "leave_s", "assignment"],
            "properties": {"name": {"type": "string"}, "arrive_s": {"type": "number"},
                           "leave_s": {"type": "number"},
                           "assignment": {"type": "array", "items": {"type": "integer"}}}}


def _show_schema() -> dict:
    """The ``groundstation.show.v1`` mapping (DESIGN.md) as JSON Schema."""
    mission = _mission_schema()["properties"]
    vehicle = {"type": "object", "required": ["id", "start_m"], "additionalProperties": False,
               "properties": {"id": {"type": "string"}, "start_m": _VEC3, "connection": {"type": "string"}}}
    formation = {"type": "object", "required": ["name", "transition_s", "points_m"], "additionalProperties": False,
                 "properties": {"name": {"type": "string"},
                                "transition_s": {"oneOf": [{"type": "number"}, {"const": "auto"}]},
                                "hold_s": {"type": "number"}, "assign": {"enum": ["free", "fixed"]},
                                "points_m": {"type": "array", "items": _VEC3}}}
    return {
        "title": "groundstation.show.v1", "type": "object", "additionalProperties": False,
        "description": "A groundstation show: a fleet's start points, then formations flown in order, "
                       "each reached in transition_s and held hold_s (local ENU metres, seconds)",
        "required": ["name", "avoidance", "vehicles", "formations"],
        "properties": {**{k: mission[k] for k in ("name", "step_s", "avoidance", "limits", "obstacles", "origin")},
                       "vehicles": {"type": "array", "items": vehicle, "minItems": 1},
                       "formations": {"type": "array", "items": formation, "minItems": 1}},
    }


def _formation_event_schema() -> dict:
    return {"title": "groundstation.formation", "type": "object",
            "description": "A show's fleet arrives at or leaves a formation (log time: plan time)",
            "required": ["event", "index", "name", "arrive_s", "leave_s", "assignment"],
            "properties": {"event": {"enum": ["arrive", "leave"]}, "index": {"type": "integer"},
                           **_formation_span_schema()["properties"]}}


def _stats_schema() -> dict:
    iteration = {"type": "object", "properties": {
        "iteration": {"type": "integer"}, "objective": {"type": "number"},
        "max_violation_m": {"type": "number"}, "trust_region_m": {"type": "number"},
        "time_s": {"type": "number"}}}
    return {"title": "groundstation.plan_stats", "type": "object",
            "description": "How the plan was found: solver, per-SCP-iteration progress, timings",
            "properties": {"solver": {"type": "string"}, "solve_time_s": {"type": "number"},
                           "iterations": {"type": "array", "items": iteration}}}


def _vehicle_state_schema() -> dict:
    return {"title": "groundstation.vehicle_state", "type": "object",
            "description": "A vehicle's decoded state, local ENU (m, m/s); null when not known",
            "required": ["vehicle_id", "position_m"],
            "properties": {"vehicle_id": {"type": "string"}, "position_m": _VEC3,
                           "velocity_mps": _VEC3_OR_NULL, "setpoint_m": _VEC3_OR_NULL}}


def _event_schema() -> dict:
    return {"title": "groundstation.event", "type": "object",
            "description": "Something the ground station did or saw (arm, mode change, abort, error)",
            "required": ["kind", "message"],
            "properties": {"kind": {"enum": list(EVENT_KINDS)},
                           "vehicle_id": {"type": ["string", "null"]},
                           "message": {"type": "string"}, "data": {"type": "object"}}}


def _recording_schema() -> dict:
    return {"title": "groundstation.recording", "type": "object",
            "description": "First message of a flight recording: what it is and when it started",
            "properties": {"format": {"const": "groundstation.flight.v1"},
                           "start_ns": {"type": "integer"}}}


SCHEMAS: dict[str, dict] = {s["title"]: s for s in (
    _scene_update_schema(), _pose_in_frame_schema(), _poses_in_frame_schema(), _location_fix_schema(),
    _log_schema(), _mission_schema(), _plan_schema(), _stats_schema(), _vehicle_state_schema(),
    _event_schema(), _recording_schema(), _show_schema(), _formation_event_schema())}


# =============================================================================================
# Writing
# =============================================================================================

def _json_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def _dumps(obj) -> bytes:
    # float repr is the shortest string that round-trips, so numbers come back bit for bit.
    return json.dumps(obj, separators=(",", ":"), default=_json_default).encode()


def _library() -> str:
    try:
        from importlib.metadata import version
        return f"groundstation {version('groundstation')}"
    except Exception:  # not installed (running from a checkout)
        return "groundstation"


class _Out:
    """An ``mcap.writer.Writer`` whose schemas and channels are registered on first use."""

    def __init__(self, stream, chunk_size: int):
        self.writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library=_library())
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[int, int] = {}

    def _channel(self, topic: str, encoding: str, schema_name: str | None, metadata: dict) -> int:
        if topic not in self._channel_ids:
            schema_id = 0
            if schema_name is not None:
                if schema_name not in self._schema_ids:
                    self._schema_ids[schema_name] = self.writer.register_schema(
                        schema_name, "jsonschema", _dumps(SCHEMAS[schema_name]))
                schema_id = self._schema_ids[schema_name]
            self._channel_ids[topic] = self.writer.register_channel(topic, encoding, schema_id, metadata)
        return self._channel_ids[topic]

    def _add(self, channel_id: int, t_ns: int, data: bytes) -> None:
        seq = self._sequence.get(channel_id, 0)
        self._sequence[channel_id] = seq + 1
        self.writer.add_message(channel_id, log_time=t_ns, publish_time=t_ns, data=data, sequence=seq)

    def json(self, topic: str, schema_name: str, message: dict, t_ns: int) -> None:
        self._add(self._channel(topic, "json", schema_name, {}), int(t_ns), _dumps(message))

    def raw_json(self, topic: str, schema_name: str, text: str, t_ns: int) -> None:
        """A message already encoded as JSON text (``_Template``)."""
        self._add(self._channel(topic, "json", schema_name, {}), int(t_ns), text.encode())

    def raw(self, topic: str, encoding: str, data: bytes, t_ns: int, metadata: dict) -> None:
        self._add(self._channel(topic, encoding, None, metadata), int(t_ns), bytes(data))


def _stamp(t_ns: int) -> dict:
    return {"sec": int(t_ns) // 1_000_000_000, "nsec": int(t_ns) % 1_000_000_000}


def _vec3(p) -> dict:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _pose_msg(p) -> dict:
    return {"position": _vec3(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _rgba(i: int, a: float = 1.0) -> dict:
    r, g, b = PALETTE_RGB[i % len(PALETTE_RGB)]
    return {"r": r, "g": g, "b": b, "a": a}


def _sphere(p, diameter_m, color: dict, vertical_scale: float = 1.0) -> dict:
    d = float(diameter_m)
    return {"pose": _pose_msg(p), "size": {"x": d, "y": d, "z": d * vertical_scale}, "color": color}


def _entity(entity_id: str, t_ns: int, **primitives) -> dict:
    return {"timestamp": _stamp(t_ns), "frame_id": FRAME_ID, "id": entity_id,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [], **primitives}


def _label(p, text: str, dz_m: float = 0.25) -> dict:
    return {"pose": _pose_msg([p[0], p[1], p[2] + dz_m]), "billboard": True, "font_size": 14.0,
            "scale_invariant": True, "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": text}


def _obstacle_entity(plan: Plan, t_ns: int) -> dict:
    """Obstacles as grey translucent spheres and vertical cylinders (unbounded ones clipped to
    the workspace box, or to the paths' height range plus a metre)."""
    mission = plan.mission
    z = plan.positions_m()[:, :, 2]
    z_lo = mission.limits.position_min_m[2] if np.isfinite(mission.limits.position_min_m[2]) else z.min() - 1
    z_hi = mission.limits.position_max_m[2] if np.isfinite(mission.limits.position_max_m[2]) else z.max() + 1
    grey = {"r": 0.6, "g": 0.6, "b": 0.65, "a": 0.45}
    spheres, cylinders = [], []
    for ob in mission.obstacles:
        if isinstance(ob, Sphere):
            spheres.append(_sphere(ob.center_m, 2 * ob.radius_m, grey))
        else:
            lo, hi = max(ob.z_min_m, z_lo), min(ob.z_max_m, z_hi)
            centre = [ob.center_m[0], ob.center_m[1], (lo + hi) / 2]
            d = 2 * float(ob.radius_m)
            cylinders.append({"pose": _pose_msg(centre), "size": {"x": d, "y": d, "z": float(hi - lo)},
                              "bottom_scale": 1.0, "top_scale": 1.0, "color": grey})
    return _entity("obstacles", t_ns, spheres=spheres, cylinders=cylinders)


def _paths_scene(plan: Plan, t_ns: int, subsamples: int = 4) -> str:
    """One entity per vehicle (path line strip, start and goal spheres, a label) plus obstacles
    and a show's formations, as JSON text (the line strips' points through ``_Template``)."""
    t = np.linspace(0.0, plan.duration_s, plan.trajectories[0].num_steps * subsamples + 1)
    texts = []
    point = _Template(_vec3([_Template.NUM] * 3))
    for i, tr in enumerate(plan.trajectories):
        p = tr.sample(t)[0]
        line = {"type": 0, "pose": _pose_msg([0, 0, 0]), "thickness": 0.03, "scale_invariant": False,
                "points": [_Template.LIST], "color": _rgba(i), "colors": [], "indices": []}
        ends = [_sphere(tr.position_m[0], 0.15, _rgba(i)), _sphere(tr.position_m[-1], 0.25, _rgba(i, 0.5))]
        entity = _Template(_entity(f"path/{tr.vehicle_id}", t_ns, lines=[line], spheres=ends,
                                   texts=[_label(tr.position_m[0], tr.vehicle_id)]))
        texts.append(entity % ",".join(point % tuple(q) for q in p.tolist()))
    entities = []
    if plan.mission.obstacles:
        entities.append(_obstacle_entity(plan, t_ns))
    for f, formation in enumerate(getattr(plan.show, "formations", None) or ()):
        grey = {"r": 0.85, "g": 0.85, "b": 0.85, "a": 0.5}
        centre = formation.points_m.mean(axis=0)
        entities.append(_entity(f"formation/{formation.name}", t_ns,
                                spheres=[_sphere(p, 0.12, grey) for p in formation.points_m],
                                texts=[_label(centre + [0, 0, np.ptp(formation.points_m[:, 2]) / 2],
                                              f"{f + 1}. {formation.name}", 0.5)]))
    texts += [_dumps(e).decode() for e in entities]
    return _Template({"deletions": [], "entities": [_Template.LIST]}) % ",".join(texts)


def _write_plan_topics(out: _Out, plan: Plan, t_ns: int) -> None:
    """``/mission``, ``/show`` (a show's plan), ``/plan``, ``/plan/stats`` and ``/plan/paths``,
    all at log time ``t_ns``, in this order (``read_plan_mcap`` stops after ``/plan/stats``)."""
    doc = plan.to_json()
    doc["assignment"] = None if plan.assignment is None else [int(i) for i in plan.assignment]
    out.json("/mission", "groundstation.mission.v1", mission_to_dict(plan.mission), t_ns)
    if plan.show is not None:
        out.json("/show", "groundstation.show.v1", show_to_dict(plan.show), t_ns)
    out.json("/plan", PLAN_FORMAT, doc, t_ns)
    out.json("/plan/stats", "groundstation.plan_stats", plan.stats or {}, t_ns)
    out.raw_json("/plan/paths", "foxglove.SceneUpdate", _paths_scene(plan, t_ns), t_ns)


class _Template:
    """A JSON message written once, with the numbers that change from message to message left
    as slots, then filled with ``%`` formatting: the timeline repeats the same entities every
    tenth of a second, and for big fleets encoding them dict by dict was most of ``gs plan``'s time
    (200 vehicles, 880 frames: 15 s of a 44 s run). The message is built by the same helpers as
    every other (``_entity``, ``_sphere``, ...) with sentinel values where the slots go:
    ``NUM`` becomes a coordinate written to 0.1 mm (``%.4f``: these messages only draw),
    ``TIME`` (as ``t_ns``) a timestamp's ``sec`` and ``nsec`` (``%d``), ``LIST`` raw JSON text
    (``[LIST]``: the items of a list, comma-separated)."""

    NUM = 9.87654321e+299
    TIME = 987654321_987654321
    LIST = "\x00list\x00"

    def __init__(self, message: dict):
        text = _dumps(message).decode().replace("%", "%%")
        sec, nsec = (f'"{key}":{value}' for key, value in _stamp(self.TIME).items())
        self.text = (text.replace(repr(self.NUM), "%.4f").replace(sec, '"sec":%d').replace(nsec, '"nsec":%d')
                     .replace(json.dumps(self.LIST), "%s"))

    def __mod__(self, values: tuple) -> str:
        return self.text % values


def _write_plan_timeline(out: _Out, plan: Plan, rate_hz: float) -> None:
    """``/plan/poses`` and ``/plan/vehicles`` every ``1 / rate_hz`` s, log time = plan time."""
    T = plan.duration_s
    n = int(math.floor(T * rate_hz + 1e-9))
    t = np.arange(n + 1) / rate_hz
    if T - t[-1] > 1e-9:
        t = np.append(t, T)
    p = np.stack([tr.sample(t)[0] for tr in plan.trajectories])  # (N, n, 3)
    R, s = float(plan.mission.radius_m), float(plan.mission.vertical_scale)
    X, TIME, LIST = [_Template.NUM] * 3, _Template.TIME, _Template.LIST
    poses = _Template({"timestamp": _stamp(TIME), "frame_id": FRAME_ID, "poses": [LIST]})
    pose = _Template(_pose_msg(X))
    scene = _Template({"deletions": [], "entities": [LIST]})
    dz = 0.5 * R * s + 0.15  # labels above the avoidance ellipsoids
    entities = [_Template(_entity(f"vehicle/{tr.vehicle_id}", TIME, spheres=[_sphere(X, R, _rgba(i, 0.6), s)],
                                  texts=[_label(X, tr.vehicle_id, 0.0)]))
                for i, tr in enumerate(plan.trajectories)]
    for k, tk in enumerate(t):
        t_ns = int(round(tk * 1e9))
        sec, nsec = divmod(t_ns, 1_000_000_000)
        here = p[:, k].tolist()
        text = poses % (sec, nsec, ",".join(pose % tuple(q) for q in here))
        out.raw_json("/plan/poses", "foxglove.PosesInFrame", text, t_ns)
        text = scene % ",".join(e % (sec, nsec, x, y, z, x, y, z + dz) for e, (x, y, z) in zip(entities, here))
        out.raw_json("/plan/vehicles", "foxglove.SceneUpdate", text, t_ns)
    _write_formation_events(out, plan)


def _write_formation_events(out: _Out, plan: Plan) -> None:
    """A show's ``/plan/formations`` and ``/plan/log`` (foxglove.Log) at each formation's
    arrival and departure, log time = plan time: the formations on Foxglove's timeline."""
    for f, span in enumerate(plan.formations or ()):
        for event, t_s in (("arrive", span.arrive_s), ("leave", span.leave_s)):
            t_ns = int(round(t_s * 1e9))
            out.json("/plan/formations", "groundstation.formation",
                     {"event": event, "index": f, **span.to_json()}, t_ns)
            verb = "arrive at" if event == "arrive" else "leave"
            out.json("/plan/log", "foxglove.Log",
                     {"timestamp": _stamp(t_ns), "level": 2, "name": "plan", "file": "", "line": 0,
                      "message": f"{verb} formation {f + 1} of {len(plan.formations)}: {span.name}"}, t_ns)


def write_plan_mcap(path, plan: Plan, rate_hz: float = 10.0) -> None:
    """Write ``plan`` as an MCAP plan file (module docstring; docs/recording.md).

    The file is written next to ``path`` and renamed into place, so a reader never sees half a
    plan. Raises ``InputError`` when the file cannot be written.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    try:
        with open(tmp, "wb") as f:
            out = _Out(f, chunk_size=1024 * 1024)
            _write_plan_topics(out, plan, 0)
            _write_plan_timeline(out, plan, rate_hz)
            out.writer.finish()
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise InputError(f"{path}: cannot write the plan file: {e.strerror or e}") from None


# =============================================================================================
# Reading
# =============================================================================================

@dataclass
class _Scan:
    """Reads an MCAP file record by record, up to its end or to the first damaged record.

    Iterating yields ``(topic, message_encoding, log_time_ns, data)``. A chunk's messages are
    yielded only once the whole chunk has been read and its CRC checked. Afterwards
    ``complete`` tells whether the footer was reached, ``bytes_read`` where the intact part
    ends, and ``damage`` what stopped the scan.
    """

    path: Path
    bytes_total: int = 0
    bytes_read: int = 0
    complete: bool = False
    damage: str | None = None

    def __iter__(self):
        try:
            f = open(self.path, "rb")
        except FileNotFoundError:
            raise InputError(f"{self.path}: no such file") from None
        except IsADirectoryError:
            raise InputError(f"{self.path}: is a directory, not an MCAP file") from None
        except OSError as e:
            raise InputError(f"{self.path}: cannot read: {e.strerror or e}") from None
        with f:
            self.bytes_total = os.fstat(f.fileno()).st_size
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise InputError(f"{self.path}: not an MCAP file (it does not start with the MCAP magic bytes)")
            f.seek(0)
            channels: dict[int, Channel] = {}
            reader = StreamReader(f, emit_chunks=True, validate_crcs=True,
                                  record_size_limit=max(self.bytes_total, 1))
            records = reader.records
            while True:
                try:
                    record = next(records)
                    inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
                except StopIteration:
                    break
                except Exception as e:  # truncated or corrupt: anything can fail; stop at the damage
                    if f.tell() >= self.bytes_total or isinstance(e, RecordLengthLimitExceeded):
                        self.damage = (f"cut off after byte {self.bytes_read} of {self.bytes_total} "
                                       f"(it ends early, without a footer)")
                    else:
                        self.damage = (f"damaged after byte {self.bytes_read} of {self.bytes_total} "
                                       f"({type(e).__name__}: {e})")
                    break
                self.bytes_read = f.tell()
                for r in inner:
                    if isinstance(r, Channel):
                        channels[r.id] = r
                    elif isinstance(r, Message) and r.channel_id in channels:
                        ch = channels[r.channel_id]
                        yield ch.topic, ch.message_encoding, r.log_time, r.data
                    elif isinstance(r, Footer):
                        self.complete = True
            if self.complete and self.damage is None:
                self.bytes_read = self.bytes_total

    def where(self) -> str:
        return "" if self.damage is None else f"; the file is {self.damage}"


def _loads(path, topic: str, data: bytes):
    try:
        return json.loads(data)
    except ValueError as e:
        raise InputError(f"{path}: {topic}: message is not valid JSON ({e})") from None


def _plan_from_messages(path, mission_doc, plan_doc, stats, show_doc=None) -> Plan:
    """Rebuild a ``Plan`` from the ``/mission``, ``/plan``, ``/plan/stats`` (and a show's
    ``/show``) messages."""
    try:
        mission = mission_from_dict(mission_doc)
    except MissionError as e:
        raise InputError(f"{path}: /mission: {e}") from None
    if not isinstance(plan_doc, dict) or plan_doc.get("format") != PLAN_FORMAT:
        got = plan_doc.get("format") if isinstance(plan_doc, dict) else type(plan_doc).__name__
        raise InputError(f"{path}: /plan: expected format {PLAN_FORMAT!r}, got {got!r}")
    try:
        trajectories = trajectories_from_json(plan_doc)
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"{path}: /plan: not a valid {PLAN_FORMAT} document ({type(e).__name__}: {e})") from None
    if not trajectories:
        raise InputError(f"{path}: /plan: the plan has no vehicles")
    assignment = plan_doc.get("assignment")
    show = formations = None
    if show_doc is not None:
        try:
            show = show_from_dict(show_doc)
        except MissionError as e:
            raise InputError(f"{path}: /show: {e}") from None
    if plan_doc.get("formations") is not None:
        try:
            formations = [FormationSpan(str(f["name"]), float(f["arrive_s"]), float(f["leave_s"]),
                                        tuple(int(i) for i in f["assignment"])) for f in plan_doc["formations"]]
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{path}: /plan: bad formations ({type(e).__name__}: {e})") from None
    return Plan(mission, trajectories, stats if isinstance(stats, dict) else {},
                None if assignment is None else [int(i) for i in assignment], show=show, formations=formations)


def read_plan_mcap(path) -> Plan:
    """Read a plan file written by ``write_plan_mcap`` (a flight recording works too).

    Raises ``InputError`` naming the file and what is wrong: missing, not MCAP, no ``/plan``,
    invalid JSON or an invalid mission. Numbers come back exactly as written.
    """
    wanted = ("/mission", "/show", "/plan", "/plan/stats")
    found: dict[str, object] = {}
    scan = _Scan(Path(path))
    for topic, _enc, _t, data in scan:
        if topic in wanted and topic not in found:
            found[topic] = _loads(path, topic, data)
            if topic == "/plan/stats":  # the last of them (``_write_plan_topics``)
                break
    for topic in ("/plan", "/mission"):
        if topic not in found:
            raise InputError(f"{path}: no {topic} message: not a groundstation plan file{scan.where()}")
    return _plan_from_messages(path, found["/mission"], found["/plan"], found.get("/plan/stats", {}),
                               found.get("/show"))


# =============================================================================================
# Flight recordings
# =============================================================================================

class FlightRecorder:
    """Records a flight to MCAP, crash-safely: chunks are closed and fsync'ed every
    ``flush_interval_s`` by a background thread (and whenever a chunk reaches ``chunk_size``
    bytes), so a crash or ``kill -9`` loses at most the last interval.

    All methods are thread-safe (one lock). Times ``t_ns`` are integers in nanoseconds on the
    same clock as ``start_ns`` (default: ``time.time_ns()`` at construction). Writes after
    ``close()`` are ignored, so a late frame during shutdown cannot fail a flight.

    Topics (docs/recording.md): ``/recording``; the plan topics; ``/mavlink/<id>/rx|tx`` raw
    frames (encoding ``mavlink2``); ``/vehicles/<id>/pose`` (foxglove.PoseInFrame),
    ``/vehicles/<id>/state`` (position, velocity, setpoint), ``/vehicles/<id>/fix``
    (foxglove.LocationFix), ``/vehicles/scene`` (foxglove.SceneUpdate); ``/events`` and
    ``/events/log`` (foxglove.Log, for Foxglove's Log panel).
    """

    def __init__(self, path, plan: Plan | None = None, chunk_size: int = 256 * 1024,
                 flush_interval_s: float = 1.0, start_ns: int | None = None):
        self.path = Path(path)
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        self._lock = threading.Lock()
        self._closed = False
        self._dirty = False
        self._index = {v: i for i, v in enumerate(plan.ids)} if plan is not None else {}
        self._radius_m = float(plan.mission.radius_m) if plan is not None else 0.5
        try:
            self._file = open(self.path, "wb")
        except OSError as e:
            raise InputError(f"{self.path}: cannot write the flight recording: {e.strerror or e}") from None
        self._out = _Out(self._file, chunk_size=chunk_size)
        self._out.json("/recording", "groundstation.recording",
                       {"format": "groundstation.flight.v1", "start_ns": self.start_ns}, self.start_ns)
        if plan is not None:
            _write_plan_topics(self._out, plan, self.start_ns)
        self._sync()
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, args=(float(flush_interval_s),),
                                         name="flight-recorder-flush", daemon=True)
        self._flusher.start()

    # -- writing ---------------------------------------------------------------------------------

    def mavlink(self, vehicle_id: str, direction: str, raw: bytes, t_ns: int) -> None:
        """One raw MAVLink frame received from (``"rx"``) or sent to (``"tx"``) a vehicle."""
        if direction not in ("rx", "tx"):
            raise ValueError(f"direction must be 'rx' or 'tx', got {direction!r}")
        with self._lock:
            if self._closed:
                return
            self._out.raw(f"/mavlink/{vehicle_id}/{direction}", MAVLINK_ENCODING, raw, t_ns,
                          {"vehicle_id": str(vehicle_id), "direction": direction})
            self._dirty = True

    def position(self, vehicle_id: str, t_ns: int, position_enu_m, velocity_enu_mps=None,
                 setpoint_enu_m=None) -> None:
        """A decoded vehicle position (local ENU), optionally its velocity and current setpoint."""
        p = [float(x) for x in position_enu_m]
        v = None if velocity_enu_mps is None else [float(x) for x in velocity_enu_mps]
        sp = None if setpoint_enu_m is None else [float(x) for x in setpoint_enu_m]
        with self._lock:
            if self._closed:
                return
            i = self._index.setdefault(vehicle_id, len(self._index))  # colour of vehicle i
            spheres = [_sphere(p, self._radius_m, _rgba(i, 0.7))]
            if sp is not None:
                spheres.append(_sphere(sp, 0.1, _rgba(i, 0.35)))
            scene = {"deletions": [], "entities": [_entity(f"vehicle/{vehicle_id}", t_ns, spheres=spheres,
                                                           texts=[_label(p, str(vehicle_id))])]}
            self._out.json(f"/vehicles/{vehicle_id}/pose", "foxglove.PoseInFrame",
                           {"timestamp": _stamp(t_ns), "frame_id": FRAME_ID, "pose": _pose_msg(p)}, t_ns)
            self._out.json(f"/vehicles/{vehicle_id}/state", "groundstation.vehicle_state",
                           {"vehicle_id": str(vehicle_id), "position_m": p, "velocity_mps": v,
                            "setpoint_m": sp}, t_ns)
            self._out.json("/vehicles/scene", "foxglove.SceneUpdate", scene, t_ns)
            self._dirty = True

    def fix(self, vehicle_id: str, t_ns: int, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """A geodetic (WGS-84) position of a vehicle, as ``foxglove.LocationFix``."""
        msg = {"timestamp": _stamp(t_ns), "frame_id": str(vehicle_id), "latitude": float(lat_deg),
               "longitude": float(lon_deg), "altitude": float(alt_m),
               "position_covariance": [0.0] * 9, "position_covariance_type": 0}
        with self._lock:
            if self._closed:
                return
            self._out.json(f"/vehicles/{vehicle_id}/fix", "foxglove.LocationFix", msg, t_ns)
            self._dirty = True

    def event(self, t_ns: int, kind: str, vehicle_id: str | None, message: str, **data) -> None:
        """A ground-station event; ``kind`` is one of ``EVENT_KINDS``."""
        if kind not in EVENT_KINDS:
            raise ValueError(f"event kind must be one of {', '.join(EVENT_KINDS)}; got {kind!r}")
        level = {"error": 4, "abort": 4}.get(kind, 2)
        with self._lock:
            if self._closed:
                return
            self._out.json("/events", "groundstation.event",
                           {"kind": kind, "vehicle_id": vehicle_id, "message": str(message), "data": data}, t_ns)
            self._out.json("/events/log", "foxglove.Log",
                           {"timestamp": _stamp(t_ns), "level": level, "message": f"[{kind}] {message}",
                            "name": str(vehicle_id or "groundstation"), "file": "", "line": 0}, t_ns)
            self._dirty = True

    # -- flushing and closing ---------------------------------------------------------------------

    def _sync(self) -> None:
        """Close the open chunk, write it out and fsync (caller holds the lock or is __init__)."""
        self._out.writer.flush()
        os.fsync(self._file.fileno())
        self._dirty = False

    def flush(self) -> None:
        """Make everything recorded so far durable now."""
        with self._lock:
            if not self._closed and self._dirty:
                self._sync()

    def _flush_loop(self, interval_s: float) -> None:
        deadline = time.monotonic() + interval_s
        while not self._stop.wait(max(0.0, deadline - time.monotonic())):
            deadline += interval_s  # a fixed cadence: a slow fsync does not stretch the period
            self.flush()

    def close(self) -> None:
        """Write the summary and footer and close the file. Safe to call twice."""
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._out.writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()

    def __enter__(self) -> "FlightRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class VehicleTrack:
    """One vehicle's recorded states; ``t_s`` is seconds since the flight's ``start_ns``.
    Velocities and setpoints that were not recorded are NaN."""

    vehicle_id: str
    t_ns: np.ndarray  # (n,) int64
    t_s: np.ndarray  # (n,)
    position_m: np.ndarray  # (n, 3) ENU
    velocity_mps: np.ndarray  # (n, 3)
    setpoint_m: np.ndarray  # (n, 3)
    fix_t_s: np.ndarray  # (m,)
    fix_lat_lon_alt: np.ndarray  # (m, 3) degrees, degrees, metres


@dataclass
class FlightEvent:
    t_ns: int
    kind: str
    vehicle_id: str | None
    message: str
    data: dict = field(default_factory=dict)


@dataclass
class Flight:
    """What ``read_flight`` recovered from a recording.

    ``recovered`` is True when the file did not end cleanly (no footer: the recorder was killed
    or crashed, or the file is damaged) and was read up to the damage; ``bytes_read`` of
    ``bytes_total`` bytes were intact, and ``damage`` says what stopped the reading.
    ``mavlink[vehicle_id][direction]`` lists ``(t_ns, frame_bytes)`` in recorded order;
    ``message_counts`` counts messages per topic.
    """

    path: str
    plan: Plan | None
    start_ns: int | None
    vehicles: dict[str, VehicleTrack]
    mavlink: dict[str, dict[str, list[tuple[int, bytes]]]]
    events: list[FlightEvent]
    message_counts: dict[str, int]
    recovered: bool
    bytes_read: int
    bytes_total: int
    damage: str | None = None

    @property
    def message_count(self) -> int:
        return sum(self.message_counts.values())


def _track(vehicle_id: str, states: list, fixes: list, start_ns: int) -> VehicleTrack:
    nan3 = [math.nan] * 3
    t_ns = np.array([t for t, _ in states], dtype=np.int64)
    fix_t = np.array([t for t, _ in fixes], dtype=np.int64)
    return VehicleTrack(
        vehicle_id=vehicle_id, t_ns=t_ns, t_s=(t_ns - start_ns) / 1e9,
        position_m=np.array([s["position_m"] for _, s in states], dtype=float).reshape(-1, 3),
        velocity_mps=np.array([s.get("velocity_mps") or nan3 for _, s in states], dtype=float).reshape(-1, 3),
        setpoint_m=np.array([s.get("setpoint_m") or nan3 for _, s in states], dtype=float).reshape(-1, 3),
        fix_t_s=(fix_t - start_ns) / 1e9,
        fix_lat_lon_alt=np.array([f for _, f in fixes], dtype=float).reshape(-1, 3))


def read_flight(path) -> Flight:
    """Read a flight recording, tolerating a truncated or damaged end (see ``Flight``).

    Raises ``InputError`` when the file is missing or not MCAP, or the plan it holds is invalid.
    """
    scan = _Scan(Path(path))
    counts: dict[str, int] = {}
    plan_docs: dict[str, object] = {}
    start_ns: int | None = None
    first_t: int | None = None
    states: dict[str, list] = {}
    fixes: dict[str, list] = {}
    mavlink: dict[str, dict[str, list[tuple[int, bytes]]]] = {}
    events: list[FlightEvent] = []
    for topic, encoding, t_ns, data in scan:
        counts[topic] = counts.get(topic, 0) + 1
        first_t = t_ns if first_t is None else first_t
        parts = topic.strip("/").split("/")
        if encoding == MAVLINK_ENCODING and len(parts) == 3 and parts[0] == "mavlink":
            mavlink.setdefault(parts[1], {"rx": [], "tx": []}).setdefault(parts[2], []).append((t_ns, data))
        elif topic == "/recording":
            start_ns = int(_loads(path, topic, data).get("start_ns", t_ns))
        elif topic in ("/mission", "/show", "/plan", "/plan/stats"):
            plan_docs[topic] = _loads(path, topic, data)
        elif len(parts) == 3 and parts[0] == "vehicles" and parts[2] == "state":
            states.setdefault(parts[1], []).append((t_ns, _loads(path, topic, data)))
        elif len(parts) == 3 and parts[0] == "vehicles" and parts[2] == "fix":
            m = _loads(path, topic, data)
            fixes.setdefault(parts[1], []).append((t_ns, [m["latitude"], m["longitude"], m["altitude"]]))
        elif topic == "/events":
            m = _loads(path, topic, data)
            events.append(FlightEvent(t_ns, m.get("kind", "info"), m.get("vehicle_id"),
                                      m.get("message", ""), m.get("data") or {}))
    if start_ns is None:
        start_ns = first_t
    plan = None
    if "/plan" in plan_docs and "/mission" in plan_docs:
        plan = _plan_from_messages(path, plan_docs["/mission"], plan_docs["/plan"],
                                   plan_docs.get("/plan/stats", {}), plan_docs.get("/show"))
    vehicle_ids = list(dict.fromkeys([*(plan.ids if plan else []), *states, *fixes]))
    vehicles = {v: _track(v, states.get(v, []), fixes.get(v, []), start_ns or 0) for v in vehicle_ids}
    return Flight(path=str(path), plan=plan, start_ns=start_ns, vehicles=vehicles, mavlink=mavlink,
                  events=events, message_counts=counts,
                  recovered=not scan.complete or scan.damage is not None,
                  bytes_read=scan.bytes_read, bytes_total=scan.bytes_total, damage=scan.damage)
