"""Mission generators for tests and benchmarks: antipodal swaps, random boxes, and the random
point-to-point transition benchmark of Luis & Schoellig (RA-L 2019).

All are deterministic given their seed and return ``groundstation.mission.Mission`` objects.
"""

from __future__ import annotations

import math

import numpy as np

from groundstation.mission import Limits, Mission, Vehicle

#: The transition benchmark's workspace: a 4 m^3 cube (their test/comp_3approaches.m).
TRANSITION_MIN_M = np.array([-0.7937, -0.7937, 0.2])
TRANSITION_MAX_M = np.array([0.7937, 0.7937, 1.7874])
TRANSITION_RADIUS_M = 0.35
TRANSITION_VERTICAL_SCALE = 2.0
TRANSITION_ACCEL_MPS2 = 1.0
TRANSITION_STEP_S = 0.2
#: Transition times DMPC found in their study, used as the duration for N = 4, 8, 12, 16, 20.
TRANSITION_DURATION_S = {4: 3.5, 8: 4.6, 12: 6.5, 16: 8.5, 20: 9.7}


def random_separated_points(rng: np.random.Generator, n: int, low_m, high_m, radius_m: float,
                            vertical_scale: float = 1.0, max_tries: int = 100_000) -> np.ndarray:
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


def transition_mission(n: int, seed: int, duration_s: float | None = None, density_per_m3: float | None = None,
                       step_s: float = TRANSITION_STEP_S) -> Mission:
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
    lim = Limits(position_min_m=low, position_max_m=high, velocity_max_mps=np.full(3, 1e3),
                 acceleration_max_mps2=np.full(3, TRANSITION_ACCEL_MPS2), jerk_max_mps3=np.full(3, 1e4))
    vehicles = tuple(Vehicle(f"cf{i + 1}", starts[i], goals[i]) for i in range(n))
    return Mission(f"transition-{n}-{seed}", K * step_s, TRANSITION_RADIUS_M, vehicles, step_s=step_s,
                   vertical_scale=TRANSITION_VERTICAL_SCALE, limits=lim)


def antipodal_swap(n: int, radius_of_avoidance_m: float = 0.5, duration_s: float = 10.0, step_s: float = 0.2,
                   circle_radius_m: float | None = None, height_m: float = 2.0, rotate_goals_rad: float = 0.0,
                   limit: float = 5.0) -> Mission:
    """N vehicles on a horizontal circle, each flying to the opposite point (all meet at the centre).

    The circle radius defaults to ``max(4, 1.3 N R / 2 pi)`` so neighbours start well apart.
    ``rotate_goals_rad`` turns the goals off the exact antipode (the exact swap is degenerate).
    """
    r = circle_radius_m or max(4.0, n * radius_of_avoidance_m * 1.3 / (2 * math.pi))
    vs = []
    for i in range(n):
        th = 2 * math.pi * i / n
        start = np.array([r * math.cos(th), r * math.sin(th), height_m])
        goal = np.array([r * math.cos(th + math.pi + rotate_goals_rad),
                         r * math.sin(th + math.pi + rotate_goals_rad), height_m])
        vs.append(Vehicle(f"uav{i + 1}", start, goal))
    lim = Limits(position_min_m=np.array([-r - 3, -r - 3, 0.3]), position_max_m=np.array([r + 3, r + 3, height_m + 3]),
                 velocity_max_mps=np.full(3, limit), acceleration_max_mps2=np.full(3, limit),
                 jerk_max_mps3=np.full(3, 10 * limit))
    return Mission(f"swap-{n}", duration_s, radius_of_avoidance_m, tuple(vs), step_s=step_s, limits=lim)


def random_box(n: int, seed: int, radius_m: float = 0.5, duration_s: float = 10.0, step_s: float = 0.2,
               side_m: float | None = None) -> Mission:
    """N random starts and goals in a box (side grows with N), separated by 1.5 R."""
    rng = np.random.default_rng(seed)
    side = side_m or max(8.0, 2.0 * (n ** (1 / 3)) * radius_m * 2.5)
    low, high = np.array([-side / 2, -side / 2, 1.0]), np.array([side / 2, side / 2, 4.0])
    starts = random_separated_points(rng, n, low, high, 1.5 * radius_m)
    goals = random_separated_points(rng, n, low, high, 1.5 * radius_m)
    lim = Limits(position_min_m=low - [1, 1, 0.7], position_max_m=high + [1, 1, 1],
                 velocity_max_mps=np.full(3, 5.0), acceleration_max_mps2=np.full(3, 5.0),
                 jerk_max_mps3=np.full(3, 50.0))
    return Mission(f"random-{n}-{seed}", duration_s, radius_m,
                   tuple(Vehicle(f"uav{i + 1}", starts[i], goals[i]) for i in range(n)), step_s=step_s, limits=lim)
