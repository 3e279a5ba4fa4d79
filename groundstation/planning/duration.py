"""Shortest safe duration (``gs plan --auto-duration``).

Find the smallest ``T`` on a grid of ``resolution_s`` (0.1 s) for which the planner returns a
verified plan under the mission's limits, as DMPC does implicitly and Augugliaro et al. do by
adapting ``T``. The step is kept at most the mission's ``h``: ``K = ceil(T / h)`` steps of
``h' = T / K`` (so ``T`` need not be a multiple of ``h``).

Search: a lower bound ``T_lb`` from the per-axis rest-to-rest reachability bound
(``feasibility.py``) — below it no plan exists; then grow ``T`` geometrically from ``T_lb`` until a
plan is found, bisect between the last failure and the first success, and finally confirm that the
two grid points below the answer fail (SCP is a heuristic: if one of them succeeds the search
continues below it). Every probe is a full plan-and-verify.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import TypeAlias

import numpy as np

from groundstation.errors import InfeasibleError
from groundstation.mission import MAX_VEHICLE_STEPS, Mission
from groundstation.trajectory import Plan

#: Called after every duration tried: ``(duration_s, ok, message)``.
OnProbe: TypeAlias = Callable[[float, bool, str], None]


def with_duration(mission: Mission, duration_s: float, keep_step: bool = False) -> Mission:
    """The mission with duration ``T`` and step ``h' = T / ceil(T / h) <= h``; with
    ``keep_step`` the step stays ``h`` (``T`` must then be a whole number of steps)."""
    if keep_step:
        return replace(mission, duration_s=float(duration_s))
    K = max(3, int(math.ceil(duration_s / mission.step_s - 1e-9)))
    return replace(mission, duration_s=float(duration_s), step_s=float(duration_s) / K)


def reachability_lower_bound_s(mission: Mission) -> float:
    """Smallest ``T`` allowed by the rest-to-rest bound ``D(T - h) >= |goal - start|`` on every axis."""
    lim = mission.limits
    d = np.abs(mission.goals_m - mission.starts_m).max(axis=0)
    worst = 0.0
    for axis in range(3):
        vmax, amax, dist = lim.velocity_max_mps[axis], lim.acceleration_max_mps2[axis], d[axis]
        if dist <= 0:
            continue
        t_tri = 2.0 * math.sqrt(dist / amax)
        t = t_tri if t_tri <= 2 * vmax / amax else dist / vmax + vmax / amax
        worst = max(worst, t)
    return worst + mission.step_s


def shortest_duration(
    mission: Mission,
    plan_fn: Callable[[Mission], Plan],
    resolution_s: float = 0.1,
    max_duration_s: float = 600.0,
    progress: OnProbe | None = None,
    keep_step: bool = False,
) -> tuple[float, Plan]:
    """Return ``(T, plan)`` with ``T`` the shortest grid duration whose plan verifies.

    ``plan_fn(mission) -> Plan`` raises ``InfeasibleError`` when it finds no safe plan.
    ``progress(T, ok, message)`` is called after every probe. ``keep_step`` keeps the mission's
    step ``h`` (a show's legs must share it): the grid is then the smallest whole number of steps
    of at least ``resolution_s``, and no duration above ``MAX_VEHICLE_STEPS`` steps in all is tried.
    """
    if keep_step:
        h = mission.step_s
        resolution_s = h * max(1, math.ceil(resolution_s / h - 1e-9))
        max_duration_s = min(max_duration_s, MAX_VEHICLE_STEPS // len(mission.vehicles) * h)

    def grid(t: float) -> float:
        return round(round(t / resolution_s) * resolution_s, 9)

    tried: dict[float, Plan | None] = {}

    def probe(t: float) -> Plan | None:
        t = grid(t)
        if keep_step and t < 3 * mission.step_s - 1e-9:
            return None  # fewer than the 3 steps a plan needs
        if t not in tried:
            try:
                tried[t] = plan_fn(with_duration(mission, t, keep_step))
                ok, msg = True, "verified"
            except InfeasibleError as e:
                tried[t] = None
                ok, msg = False, str(e)
            if progress is not None:
                progress(t, ok, msg)
        return tried[t]

    lo = grid(math.floor(reachability_lower_bound_s(mission) / resolution_s) * resolution_s)
    lo = max(lo, resolution_s, 3 * mission.step_s if keep_step else 0.0)
    hi = grid(max(lo + resolution_s, lo * 1.25))
    while probe(hi) is None:
        lo = hi
        hi = grid(hi * 1.5)
        if hi > max_duration_s:
            raise InfeasibleError(f"no safe plan for any duration up to {max_duration_s:g} s")
    while True:
        while hi - lo > resolution_s + 1e-9:
            mid = grid(0.5 * (lo + hi))
            if mid in (lo, hi):
                break
            if probe(mid) is None:
                lo = mid
            else:
                hi = mid
        # confirm the two grid points below fail (or are refused); continue below if one succeeds
        below = [grid(hi - resolution_s), grid(hi - 2 * resolution_s)]
        better = [t for t in below if t > 0 and probe(t) is not None]
        if not better:
            plan = tried[hi]
            assert plan is not None  # hi is always a duration whose plan verified
            return hi, plan
        hi = min(better)
        lo = min(lo, grid(hi - resolution_s))
        if probe(lo) is not None:
            lo = grid(max(resolution_s, lo - resolution_s))
