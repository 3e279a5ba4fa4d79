"""Cheap infeasibility diagnosis: can each vehicle reach its goal in time at all?

Before solving, check each vehicle and axis on its own, ignoring the other vehicles. A vehicle
moves rest-to-rest along one axis by a distance ``d = |goal - start|``. With ``|v| <= vmax`` and
``|a| <= amax`` on that axis, the farthest it can go in time ``T'`` is reached by bang-bang
acceleration (accelerate at ``amax``, cruise at ``vmax`` if it gets there, brake at ``amax``)::

    D(T') = amax T'^2 / 4              if T' <= 2 vmax / amax   (triangle: never reaches vmax)
    D(T') = vmax (T' - vmax / amax)    otherwise                (trapezoid: cruises at vmax)

The planner holds ``a_0 = 0`` on the first interval (the vehicle hovers at ``t = 0``), so only
``T' = T - h`` of the duration can be used. Piecewise-constant accelerations are a subset of all
bounded accelerations, and the jerk limit and the other vehicles only restrict the motion further,
so ``d > D(T')`` proves the mission infeasible; ``d <= D(T')`` proves nothing more.
"""

from __future__ import annotations

from groundstation.mission import Mission

#: Relative slack so that a move of exactly the bound is not reported.
_REL_TOL = 1e-9


def max_rest_to_rest_distance_m(time_s: float, velocity_max_mps: float, acceleration_max_mps2: float) -> float:
    """``D(T')``: the largest rest-to-rest distance along one axis in ``time_s`` (module docstring)."""
    t, vmax, amax = float(time_s), float(velocity_max_mps), float(acceleration_max_mps2)
    if t <= 0:
        return 0.0
    if t <= 2 * vmax / amax:
        return amax * t * t / 4
    return vmax * (t - vmax / amax)


def reachability_problems(mission: Mission) -> list[str]:
    """One message for every vehicle and axis whose move ``|goal - start|`` exceeds ``D(T - h)``.

    An empty list means no vehicle is ruled out by this bound (not that a safe plan exists).
    """
    usable_s = mission.duration_s - mission.step_s
    lim = mission.limits
    problems = []
    for v in mission.vehicles:
        for axis, name in enumerate("xyz"):
            d = abs(float(v.goal_m[axis]) - float(v.start_m[axis]))
            vmax = float(lim.velocity_max_mps[axis])
            amax = float(lim.acceleration_max_mps2[axis])
            bound = max_rest_to_rest_distance_m(usable_s, vmax, amax)
            if d > bound * (1 + _REL_TOL):
                problems.append(
                    f"vehicle {v.id} must travel {_num(d)} m along {name} in {_num(mission.duration_s)} s "
                    f"but can cover at most {_num(bound)} m "
                    f"(velocity_max_mps {_num(vmax)}, acceleration_max_mps2 {_num(amax)})"
                )
    return problems


def _num(x: float) -> str:
    return repr(round(float(x), 3))
