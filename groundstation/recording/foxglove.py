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
