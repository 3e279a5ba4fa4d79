"""Mission and show generators for tests and benchmarks: antipodal swaps, random boxes, the random
point-to-point transition benchmark of Luis & Schoellig (RA-L 2019), and drone shows (a fleet
taking off from a ground grid and flying a sequence of formations: ``formation_show``).

All are deterministic given their arguments (and seed) and return
``groundstation.mission.Mission`` or ``groundstation.show.Show`` objects.
"""

from __future__ import annotations

import math

import numpy as np

from groundstation.mission import Limits, Mission, Vehicle, closest_pair
from groundstation.shapes import SPACING_TOL_M, shape_points

#: The transition benchmark's workspace: a 4 m^3 cube (their test/comp_3approaches.m).
TRANSITION_MIN_M = np.array([-0.7937, -0.7937, 0.2])
TRANSITION_MAX_M = np.array([0.7937, 0.7937, 1.7874])
TRANSITION_RADIUS_M = 0.35
TRANSITION_VERTICAL_SCALE = 2.0
TRANSITION_ACCEL_MPS2 = 1.0
TRANSITION_STEP_S = 0.2
#: Transition times DMPC found in their study, used as the duration for N = 4, 8, 12, 16, 20.
TRANSITION_DURATION_S = {4: 3.5, 8: 4.6, 12: 6.5, 16: 8.5, 20: 9.7}


def random_separated_points(
    rng: np.random.Generator,
    n: int,
    low_m,
    high_m,
    radius_m: float,
    vertical_scale: float = 1.0,
    max_tries: int = 100_000,
) -> np.ndarray:
    """``n`` points drawn uniformly in the box, each kept only if its ellipsoidal distance
    ``||(dx, dy, dz / s)||`` to every point kept so far exceeds ``radius_m`` (rejection sampling,
    as the benchmark's random test generator does)."""
    e = np.array([1.0, 1.0, 1.0 / vertical_scale])
    pts: list[np.ndarray] = []
    tries = 0
    while len(pts) < n:
        tries += 1
        if tries > max_tries:
            raise ValueError(f"could not place {n} points {radius_m} m apart in the box")
        c = rng.uniform(low_m, high_m)
        if all(np.linalg.norm((c - q) * e) > radius_m for q in pts):
            pts.append(c)
    return np.array(pts)


def transition_mission(
    n: int,
    seed: int,
    duration_s: float | None = None,
    density_per_m3: float | None = None,
    step_s: float = TRANSITION_STEP_S,
) -> Mission:
    """One random transition instance: N starts and N goals uniform in the cube, separated.

    With ``density_per_m3`` the cube is scaled to hold that many vehicles per cubic metre (the
    benchmark's scaling runs use 1 agent per m^3), keeping its centre and aspect.
    """
    rng = np.random.default_rng(seed)
    low, high = TRANSITION_MIN_M.copy(), TRANSITION_MAX_M.copy()
    if density_per_m3 is not None:
        volume = n / density_per_m3
        side = volume ** (1.0 / 3.0)
        centre = 0.5 * (low + high)
        low, high = centre - side / 2, centre + side / 2
        low[2], high[2] = 0.2, 0.2 + side
    starts = random_separated_points(rng, n, low, high, TRANSITION_RADIUS_M, TRANSITION_VERTICAL_SCALE)
    goals = random_separated_points(rng, n, low, high, TRANSITION_RADIUS_M, TRANSITION_VERTICAL_SCALE)
    if duration_s is None:
        duration_s = TRANSITION_DURATION_S.get(n, 20.0)
    K = max(3, int(math.ceil(duration_s / step_s - 1e-9)))
    lim = Limits(
        position_min_m=low,
        position_max_m=high,
        velocity_max_mps=np.full(3, 1e3),
        acceleration_max_mps2=np.full(3, TRANSITION_ACCEL_MPS2),
        jerk_max_mps3=np.full(3, 1e4),
    )
    vehicles = tuple(Vehicle(f"cf{i + 1}", starts[i], goals[i]) for i in range(n))
    return Mission(
        f"transition-{n}-{seed}",
        K * step_s,
        TRANSITION_RADIUS_M,
        vehicles,
        step_s=step_s,
        vertical_scale=TRANSITION_VERTICAL_SCALE,
        limits=lim,
    )


def antipodal_swap(
    n: int,
    radius_of_avoidance_m: float = 0.5,
    duration_s: float = 10.0,
    step_s: float = 0.2,
    circle_radius_m: float | None = None,
    height_m: float = 2.0,
    rotate_goals_rad: float = 0.0,
    limit: float = 5.0,
) -> Mission:
    """N vehicles on a horizontal circle, each flying to the opposite point (all meet at the centre).

    The circle radius defaults to ``max(4, 1.3 N R / 2 pi)`` so neighbours start well apart.
    ``rotate_goals_rad`` turns the goals off the exact antipode (the exact swap is degenerate).
    """
    r = circle_radius_m or max(4.0, n * radius_of_avoidance_m * 1.3 / (2 * math.pi))
    vs = []
    for i in range(n):
        th = 2 * math.pi * i / n
        start = np.array([r * math.cos(th), r * math.sin(th), height_m])
        goal = np.array(
            [r * math.cos(th + math.pi + rotate_goals_rad), r * math.sin(th + math.pi + rotate_goals_rad), height_m]
        )
        vs.append(Vehicle(f"uav{i + 1}", start, goal))
    lim = Limits(
        position_min_m=np.array([-r - 3, -r - 3, 0.3]),
        position_max_m=np.array([r + 3, r + 3, height_m + 3]),
        velocity_max_mps=np.full(3, limit),
        acceleration_max_mps2=np.full(3, limit),
        jerk_max_mps3=np.full(3, 10 * limit),
    )
    return Mission(f"swap-{n}", duration_s, radius_of_avoidance_m, tuple(vs), step_s=step_s, limits=lim)


def random_box(
    n: int, seed: int, radius_m: float = 0.5, duration_s: float = 10.0, step_s: float = 0.2, side_m: float | None = None
) -> Mission:
    """N random starts and goals in a box (side grows with N), separated by 1.5 R."""
    rng = np.random.default_rng(seed)
    side = side_m or max(8.0, 2.0 * (n ** (1 / 3)) * radius_m * 2.5)
    low, high = np.array([-side / 2, -side / 2, 1.0]), np.array([side / 2, side / 2, 4.0])
    starts = random_separated_points(rng, n, low, high, 1.5 * radius_m)
    goals = random_separated_points(rng, n, low, high, 1.5 * radius_m)
    lim = Limits(
        position_min_m=low - [1, 1, 0.7],
        position_max_m=high + [1, 1, 1],
        velocity_max_mps=np.full(3, 5.0),
        acceleration_max_mps2=np.full(3, 5.0),
        jerk_max_mps3=np.full(3, 50.0),
    )
    return Mission(
        f"random-{n}-{seed}",
        duration_s,
        radius_m,
        tuple(Vehicle(f"uav{i + 1}", starts[i], goals[i]) for i in range(n)),
        step_s=step_s,
        limits=lim,
    )


# ---------------------------------------------------------------------------------------------
# Drone shows: a fleet takes off from a ground grid and flies a sequence of formations
# ---------------------------------------------------------------------------------------------

#: The default show: rings, a sphere, a helix and a heart, in that order.
DEFAULT_SHOW_SHAPES = ("rings", "sphere", "helix", "heart")
#: Realistic limits for a show (per axis) and its timing.
SHOW_VELOCITY_MAX_MPS = 3.0
SHOW_ACCELERATION_MAX_MPS2 = 2.5
SHOW_JERK_MAX_MPS3 = 30.0
#: Shape coordinates are rounded to this many decimals (as the YAML files write them); the
#: spacing is then checked to ``SPACING_TOL_M`` (shapes.py).
SHOW_DECIMALS = 6


def _per_formation(value, count: int, what: str) -> list:
    if isinstance(value, (list, tuple)):
        if len(value) != count:
            raise ValueError(f"{what}: expected one value per formation ({count}), got {len(value)}")
        return list(value)
    return [value] * count


def formation_show(
    n: int,
    shapes=DEFAULT_SHOW_SHAPES,
    *,
    radius_m: float = 0.5,
    spacing_m: float | None = None,
    transition_s=20.0,
    hold_s=2.0,
    assign="free",
    step_s: float = 0.1,
    ground_z_m: float = 1.5,
    lift_m: float = 3.0,
    margin_m: float = 2.0,
    vertical_scale: float = 1.0,
    velocity_max_mps: float = SHOW_VELOCITY_MAX_MPS,
    acceleration_max_mps2: float = SHOW_ACCELERATION_MAX_MPS2,
    jerk_max_mps3: float = SHOW_JERK_MAX_MPS3,
    name: str | None = None,
):
    """A drone show of ``n`` vehicles (``groundstation.show.Show``), deterministic in its arguments.

    The vehicles start on the ``grid`` shape at ``z = ground_z_m`` (the ground layout), then
    fly one formation per entry of ``shapes`` (``shapes.SHAPES``; ``grid`` is the ground layout again:
    landing), each centred over the ground grid with its lowest point ``lift_m`` above it.
    ``transition_s`` (seconds, or ``"auto"``), ``hold_s`` and ``assign``
    (``free`` or ``fixed``: vehicle ``i`` takes the shape's point ``i``) are one value for every
    formation or one per formation.

    Spacing: every formation's points are at least ``spacing_m`` apart (default ``2 R``, between
    the ``√2 R`` of the CAPT bound, where straight synchronised lines of a free assignment keep
    ``R``, and ``2√2 R``), in the avoidance metric ``||(dx, dy, dz / s)||`` (the shapes are built
    in it and stretched by ``vertical_scale`` in z), to ``SPACING_TOL_M`` after rounding to
    ``SHOW_DECIMALS`` decimals. With a spacing of at least ``√2 R`` and limits that do not bind
    (every vehicle's own optimum then has the same time scaling), a free leg's straight lines are
    already safe; a ``fixed`` formation (a landing on the own start points: ``grid`` with
    ``assign="fixed"``), a spacing below ``√2 R`` or binding limits make a leg need real
    planning. The position box is the bounding box of the starts and every formation grown by
    ``margin_m`` (outward to 0.1 m), with ``z_min >= 0.5 m``; ids are ``uav001``... (zero-padded
    to the width of ``n``).

    Raises ``ValueError`` if a transition (not ``auto``) cannot be flown in its ``transition_s``
    within the velocity and acceleration limits (``feasibility.reachability_problems`` on every
    leg of ``planning.show.show_legs``); the show also passes the loader's own checks
    (``show.show_from_dict``).
    """
    from groundstation.planning.feasibility import reachability_problems
    from groundstation.planning.show import show_legs
    from groundstation.show import AUTO, Formation, Show, ShowVehicle, show_from_dict, show_to_dict

    shapes = tuple(shapes)
    if not shapes:
        raise ValueError("a show needs at least one formation")
    spacing = 2.0 * radius_m if spacing_m is None else float(spacing_m)
    if spacing < radius_m:
        raise ValueError(f"spacing_m {spacing} is less than the avoidance radius {radius_m}")
    if ground_z_m < 0.5:
        raise ValueError(f"ground_z_m {ground_z_m} is below the lowest allowed altitude 0.5 m")
    stretch = np.array([1.0, 1.0, float(vertical_scale)])

    def place(shape: str, base_z: float) -> np.ndarray:
        pts = shape_points(shape, n, spacing) * stretch + np.array([0.0, 0.0, base_z])
        pts = np.round(pts, SHOW_DECIMALS) + 0.0
        if n > 1:
            d = closest_pair(pts, vertical_scale)[0]
            if d < spacing - SPACING_TOL_M:
                raise ValueError(f"shape {shape!r}: points {d} m apart, less than spacing_m {spacing}")
        return pts

    starts = place("grid", ground_z_m)
    points = [starts if shape == "grid" else place(shape, ground_z_m + lift_m) for shape in shapes]
    every = np.vstack([starts, *points])
    low = np.floor((every.min(axis=0) - margin_m) * 10) / 10
    high = np.ceil((every.max(axis=0) + margin_m) * 10) / 10
    low[2] = max(0.5, low[2])
    limits = Limits(
        position_min_m=low,
        position_max_m=high,
        velocity_max_mps=np.full(3, float(velocity_max_mps)),
        acceleration_max_mps2=np.full(3, float(acceleration_max_mps2)),
        jerk_max_mps3=np.full(3, float(jerk_max_mps3)),
    )
    width = len(str(n))
    vehicles = tuple(ShowVehicle(f"uav{i + 1:0{max(3, width)}d}", starts[i]) for i in range(n))
    transitions = _per_formation(transition_s, len(shapes), "transition_s")
    holds = _per_formation(hold_s, len(shapes), "hold_s")
    assigns = _per_formation(assign, len(shapes), "assign")
    names: list[str] = []
    for shape in shapes:  # unique names: ring, ring-2, ...
        names.append(shape if shape not in names else f"{shape}-{sum(x.split('-')[0] == shape for x in names) + 1}")
    formations = tuple(
        Formation(fname, pts, None if t in (None, AUTO) else float(t), float(hold), a)
        for fname, pts, t, hold, a in zip(names, points, transitions, holds, assigns)
    )
    show = Show(
        name=name or f"show-{n}",
        radius_m=float(radius_m),
        vehicles=vehicles,
        formations=formations,
        step_s=float(step_s),
        vertical_scale=float(vertical_scale),
        limits=limits,
    )
    show_from_dict(show_to_dict(show))  # the loader's rules (MissionError if one is broken)
    problems = [
        f"formation {leg.formation!r}: {p}"
        for leg in show_legs(show)
        if not leg.auto_duration
        for p in reachability_problems(leg.mission)
    ]
    if problems:
        raise ValueError(f"{len(problems)} moves cannot be flown in time: " + "; ".join(problems[:3]))
    return show


def ring_swap_show(
    n: int,
    swaps: int = 4,
    *,
    radius_m: float = 0.5,
    ring_radius_m: float | None = None,
    transition_s: float = 10.0,
    hold_s: float = 1.0,
    step_s: float = 0.2,
    z_m: float = 2.0,
    turn_rad: float = 0.0,
    velocity_max_mps: float = SHOW_VELOCITY_MAX_MPS,
    acceleration_max_mps2: float = SHOW_ACCELERATION_MAX_MPS2,
    jerk_max_mps3: float = SHOW_JERK_MAX_MPS3,
    name: str | None = None,
):
    """A show whose legs cost the same: ``n`` vehicles on a horizontal circle at ``z_m`` (vehicle
    ``i`` at angle ``2 pi i / n``) swap to the opposite point ``swaps`` times, each formation the
    ring turned by another ``pi + turn_rad`` with ``assign: fixed`` (vehicle ``i`` keeps its
    place in the ring), so every leg is the antipodal swap of ``antipodal_swap`` turned about
    the z axis: all straight lines meet at the centre and every leg needs real planning. The ring
    radius defaults to ``max(4, 1.3 n R / 2 pi)``; the box is the ring's bounding box plus 3 m."""
    from groundstation.planning.feasibility import reachability_problems
    from groundstation.planning.show import show_legs
    from groundstation.show import Formation, Show, ShowVehicle, show_from_dict, show_to_dict

    r = ring_radius_m or max(4.0, n * radius_m * 1.3 / (2 * math.pi))

    def ring(turn: float) -> np.ndarray:
        th = 2 * math.pi * np.arange(n) / n + turn
        return np.round(np.column_stack([r * np.cos(th), r * np.sin(th), np.full(n, float(z_m))]), SHOW_DECIMALS) + 0.0

    starts = ring(0.0)
    formations = tuple(
        Formation(f"swap-{k + 1}", ring((k + 1) * (math.pi + turn_rad)), float(transition_s), float(hold_s), "fixed")
        for k in range(swaps)
    )
    limits = Limits(
        position_min_m=np.array([-r - 3, -r - 3, max(0.5, z_m - 3)]),
        position_max_m=np.array([r + 3, r + 3, z_m + 3]),
        velocity_max_mps=np.full(3, float(velocity_max_mps)),
        acceleration_max_mps2=np.full(3, float(acceleration_max_mps2)),
        jerk_max_mps3=np.full(3, float(jerk_max_mps3)),
    )
    vehicles = tuple(ShowVehicle(f"uav{i + 1:0{max(3, len(str(n)))}d}", starts[i]) for i in range(n))
    show = Show(
        name=name or f"ring-swap-{n}x{swaps}",
        radius_m=float(radius_m),
        vehicles=vehicles,
        formations=formations,
        step_s=float(step_s),
        limits=limits,
    )
    show_from_dict(show_to_dict(show))  # the loader's rules (MissionError if one is broken)
    problems = [
        f"formation {leg.formation!r}: {p}" for leg in show_legs(show) for p in reachability_problems(leg.mission)
    ]
    if problems:
        raise ValueError(f"{len(problems)} moves cannot be flown in time: " + "; ".join(problems[:3]))
    return show
