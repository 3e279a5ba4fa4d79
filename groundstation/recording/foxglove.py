"""Foxglove messages as plain dicts: poses, spheres, labels, scene entities, in frame ``world``.

The recordings (plan files, flight recordings) and anything that streams the same topics build
their messages here, so one Foxglove layout serves them all. ``PALETTE_RGB`` is matplotlib's
tab10, so ``gs show`` and Foxglove colour vehicle ``i`` alike.
"""

from __future__ import annotations

FRAME_ID = "world"

#: Matplotlib's "tab10" palette, so Foxglove and ``gs show`` colour vehicle i alike.
PALETTE_RGB = [
    (0.122, 0.467, 0.706),
    (1.000, 0.498, 0.055),
    (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
]


def stamp(t_ns: int) -> dict:
    return {"sec": int(t_ns) // 1_000_000_000, "nsec": int(t_ns) % 1_000_000_000}


def vec3(p) -> dict:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def pose(p) -> dict:
    return {"position": vec3(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def rgba(i: int, a: float = 1.0) -> dict:
    r, g, b = PALETTE_RGB[i % len(PALETTE_RGB)]
    return {"r": r, "g": g, "b": b, "a": a}


def sphere(p, diameter_m, color: dict, vertical_scale: float = 1.0) -> dict:
    d = float(diameter_m)
    return {"pose": pose(p), "size": {"x": d, "y": d, "z": d * vertical_scale}, "color": color}


def entity(entity_id: str, t_ns: int, **primitives) -> dict:
    return {
        "timestamp": stamp(t_ns),
        "frame_id": FRAME_ID,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
        **primitives,
    }


def label(p, text: str, dz_m: float = 0.25) -> dict:
    return {
        "pose": pose([p[0], p[1], p[2] + dz_m]),
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,
        "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
        "text": text,
    }


# -- the flight's messages: what a recording writes and the live server streams alike ----------

#: ``foxglove.Log`` level of an event kind (abort and error at ERROR, the rest INFO).
LOG_LEVELS = {"error": 4, "abort": 4}


def pose_in_frame(t_ns: int, p) -> dict:
    """``/vehicles/<id>/pose``: a ``foxglove.PoseInFrame``."""
    return {"timestamp": stamp(t_ns), "frame_id": FRAME_ID, "pose": pose(p)}


def vehicle_state(vehicle_id: str, p, v, sp) -> dict:
    """``/vehicles/<id>/state``: ``groundstation.vehicle_state`` (lists of floats or None)."""
    return {"vehicle_id": str(vehicle_id), "position_m": p, "velocity_mps": v, "setpoint_m": sp}


def vehicle_entity(vehicle_id: str, index: int, t_ns: int, p, sp, radius_m: float) -> dict:
    """Entity ``vehicle/<id>`` of ``/vehicles/scene``: a sphere of diameter R in vehicle ``index``'s
    colour, the setpoint as a small sphere, a label."""
    spheres = [sphere(p, radius_m, rgba(index, 0.7))]
    if sp is not None:
        spheres.append(sphere(sp, 0.1, rgba(index, 0.35)))
    return entity(f"vehicle/{vehicle_id}", t_ns, spheres=spheres, texts=[label(p, str(vehicle_id))])


def location_fix(vehicle_id: str, t_ns: int, lat_deg: float, lon_deg: float, alt_m: float) -> dict:
    """``/vehicles/<id>/fix``: a ``foxglove.LocationFix`` (WGS-84)."""
    return {
        "timestamp": stamp(t_ns),
        "frame_id": str(vehicle_id),
        "latitude": float(lat_deg),
        "longitude": float(lon_deg),
        "altitude": float(alt_m),
        "position_covariance": [0.0] * 9,
        "position_covariance_type": 0,
    }


def event_message(kind: str, vehicle_id: str | None, message: str, data: dict) -> dict:
    """``/events``: a ``groundstation.event``."""
    return {"kind": kind, "vehicle_id": vehicle_id, "message": str(message), "data": data}


def log_message(t_ns: int, kind: str, vehicle_id: str | None, message: str) -> dict:
    """``/events/log``: the event as a ``foxglove.Log`` for Foxglove's Log panel."""
    return {
        "timestamp": stamp(t_ns),
        "level": LOG_LEVELS.get(kind, 2),
        "message": f"[{kind}] {message}",
        "name": str(vehicle_id or "groundstation"),
        "file": "",
        "line": 0,
    }
