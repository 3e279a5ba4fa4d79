"""Formation shapes for shows: ``shape_points(shape, n, spacing_m)`` gives ``n`` points of a
grid, wall, rings, ring, sphere, helix, cube, heart or star (``SHAPES`` says what each is),
pairwise at least the spacing apart (Euclidean, checked), centred on the z axis with the lowest
point at z = 0. Pure geometry; ``scenarios.formation_show`` places and stretches them.
"""

from __future__ import annotations

import math

import numpy as np

from groundstation.mission import closest_pair

__all__ = ["SHAPES", "SPACING_TOL_M", "shape_points"]

#: The formations ``shape_points`` builds, with what each is. Every one is ``n`` points for any
#: ``n``, pairwise at least the spacing apart, centred on the z axis with its lowest point at z = 0.
SHAPES = {
    "grid": "a flat square lattice, the spacing apart, row by row (the last row centred); as a "
    "formation it is the ground layout the fleet starts from (landing)",
    "wall": "a vertical square lattice in the plane y = 0, about twice as wide as high",
    "rings": "concentric horizontal rings of radius 1, 2, 3, ... spacings, each holding as many "
    "points as the spacing allows (6, 12, 18, ...), filled from the inside (the outermost "
    "one evenly)",
    "ring": "one horizontal circle, neighbours the spacing apart (its radius grows with n: small fleets)",
    "sphere": "a Fibonacci sphere (golden-angle spiral over the surface), its radius the smallest that "
    "keeps the spacing",
    "helix": "one helix about the z axis, about 1.44 sqrt(n) points a turn and a turn every spacing of height",
    "cube": "a cubic lattice, filled layer by layer from the bottom",
    "heart": "a filled heart in the vertical plane y = 0: the square lattice points inside the smallest "
    "scaled heart (x^2 + z^2 - 1)^3 <= x^2 z^3 that holds n of them",
    "star": "a filled five-pointed star in the vertical plane y = 0 (the lattice points inside the "
    "smallest scaled star that holds n of them)",
}

#: A shape's spacing is checked to this tolerance (its points may be rounded after).
SPACING_TOL_M = 1e-5


def _lattice_rows(n: int, columns: int, spacing_m: float) -> np.ndarray:
    """``n`` lattice points (x, row) in rows of ``columns``, each row centred on x = 0."""
    out = np.zeros((n, 2))
    for i in range(n):
        row, col = divmod(i, columns)
        in_row = min(columns, n - row * columns)
        out[i] = ((col - (in_row - 1) / 2) * spacing_m, row * spacing_m)
    return out


def _heart_inside(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    return (x * x + z * z - 1.0) ** 3 - x * x * z**3 <= 0.0


def _star_polygon() -> np.ndarray:
    outer, inner = 1.0, math.sin(math.radians(18)) / math.sin(math.radians(126))  # a regular star
    return np.array(
        [
            [
                (outer if k % 2 == 0 else inner) * math.cos(math.pi / 2 + k * math.pi / 5),
                (outer if k % 2 == 0 else inner) * math.sin(math.pi / 2 + k * math.pi / 5),
            ]
            for k in range(10)
        ]
    )


def _star_inside(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Even-odd rule against the star polygon, on the right half (exactly mirror-symmetric)."""
    x = np.abs(x)
    poly = _star_polygon()
    inside = np.zeros(np.shape(x), dtype=bool)
    for (x1, z1), (x2, z2) in zip(poly, np.roll(poly, -1, axis=0)):
        crosses = (z1 > z) != (z2 > z)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = x1 + (z - z1) * (x2 - x1) / (z2 - z1)
        inside ^= crosses & (x < x_cross)
    return inside


def _filled_region(n: int, spacing_m: float, inside, reach: float) -> np.ndarray:
    """The ``n`` points of the square lattice (spacing ``spacing_m``, through the origin) in the
    vertical plane y = 0 with the smallest gauge ``g(p) = min{L : p / L inside}`` of a region
    star-shaped about the origin (``inside(x, z)`` on the unit region, within ``reach`` of the
    origin): the lattice points inside the smallest scaled region that holds ``n`` of them,
    ties broken nearest the axis x = 0 first, then x < 0 first. Gauges by bisection (60 halvings)."""
    half = max(2, int(math.ceil(math.sqrt(n))))
    while True:
        ij = np.array([(i, j) for j in range(-half, half + 1) for i in range(-half, half + 1)], dtype=float)
        pts = ij * spacing_m
        norm = np.hypot(pts[:, 0], pts[:, 1])
        lo = np.zeros(len(pts))
        hi = np.full(len(pts), max(1.0, float(norm.max())) * 1e3)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            ok = inside(pts[:, 0] / mid, pts[:, 1] / mid)
            hi = np.where(ok, mid, hi)
            lo = np.where(ok, lo, mid)
        gauge = np.round(hi, 9)  # mirror images tie exactly (the polygon's float asymmetry aside)
        order = np.lexsort((pts[:, 1], pts[:, 0], np.abs(pts[:, 0]), gauge))[:n]
        # the scaled region must lie inside the lattice window, or points outside it were missed
        if gauge[order[-1]] * reach < half * spacing_m:
            chosen = np.sort(order)
            return np.column_stack([pts[chosen, 0], np.zeros(n), pts[chosen, 1]])
        half *= 2


def shape_points(shape: str, n: int, spacing_m: float) -> np.ndarray:
    """``n`` points (n, 3) of ``shape`` (``SHAPES``), pairwise at least ``spacing_m`` apart
    (Euclidean; checked, and the shape scaled up about its base if it falls short), centred on
    the z axis (bounding box) with its lowest point at z = 0."""
    if n < 1:
        raise ValueError(f"a shape needs at least one point, got n = {n}")
    s = float(spacing_m)
    pts: np.ndarray
    th: np.ndarray
    if shape == "grid":
        xy = _lattice_rows(n, int(math.ceil(math.sqrt(n) - 1e-9)), s)
        pts = np.column_stack([xy[:, 0], xy[:, 1], np.zeros(n)])
    elif shape == "wall":
        xz = _lattice_rows(n, int(math.ceil(math.sqrt(2 * n) - 1e-9)), s)
        pts = np.column_stack([xz[:, 0], np.zeros(n), xz[:, 1]])
    elif shape == "rings":
        out: list[tuple[float, float, float]] = []
        k = 0
        while len(out) < n:
            k += 1
            r = k * s
            count = int(math.floor(math.pi / math.asin(min(1.0, s / (2 * r))) + 1e-9))
            take = min(count, n - len(out))
            phase = 0.5 * k * 2 * math.pi / count  # turn alternate rings by half a step
            out += [
                (r * math.cos(phase + 2 * math.pi * j / take), r * math.sin(phase + 2 * math.pi * j / take), 0.0)
                for j in range(take)
            ]
        pts = np.array(out)
    elif shape == "ring":
        r = s / (2 * math.sin(math.pi / n)) if n > 1 else 0.0
        th = 2 * math.pi * np.arange(n) / n
        pts = np.column_stack([r * np.cos(th), r * np.sin(th), np.zeros(n)])
    elif shape == "sphere":
        i = np.arange(n) + 0.5
        z = 1.0 - 2.0 * i / n
        rho = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        th = math.pi * (3.0 - math.sqrt(5.0)) * np.arange(n)
        pts = np.column_stack([rho * np.cos(th), rho * np.sin(th), z])
        d = closest_pair(pts, 1.0)[0] if n > 1 else 1.0
        pts = pts * (s / d)
    elif shape == "helix":
        per_turn = max(6, int(math.ceil(1.44 * math.sqrt(n))))
        r = s / (2 * math.sin(math.pi / per_turn))
        th = 2 * math.pi * np.arange(n) / per_turn
        pts = np.column_stack([r * np.cos(th), r * np.sin(th), s * np.arange(n) / per_turn])
    elif shape == "cube":
        side = int(math.ceil(n ** (1.0 / 3.0) - 1e-9))
        side += side**3 < n
        idx = np.arange(n)
        pts = np.column_stack([idx % side, (idx // side) % side, idx // (side * side)]).astype(float) * s
    elif shape == "heart":
        pts = _filled_region(n, s, _heart_inside, 1.25)
    elif shape == "star":
        pts = _filled_region(n, s, _star_inside, 1.0)
    else:
        raise ValueError(f"unknown shape {shape!r}: expected one of {', '.join(SHAPES)}")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pts = pts - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    if n > 1:
        d = closest_pair(pts, 1.0)[0]
        if d < s - SPACING_TOL_M:
            pts = pts * (s / d)
    return pts + 0.0
