"""A show as independent legs, and the legs' plans stitched into one plan over the whole show.

Planning a show (``gs plan SHOW.yaml``) is three steps; the middle one is the only costly one and
its legs are independent, so they can run in parallel (``planning/batch.py``):

1. **Assignments** (``show_legs``), formation by formation. For a ``free`` formation the points
   are assigned to minimise the sum of squared distances from where the vehicles hold the
   formation before (``assignment.assign_goals``, the Hungarian method, in the mission metric
   ``diag(1, 1, 1/s)``). With that assignment, for any two vehicles ``i, j``,
   ``Δs · Δg >= 0`` (``Δs = s_i - s_j``, ``Δg = g_i - g_j``; else swapping their goals would
   lower the sum), so on synchronised straight lines ``d(σ) = (1 - σ) Δs + σ Δg``,
   ``||d(σ)||² >= (1 - σ)² ||Δs||² + σ² ||Δg||² >= D² / 2`` when starts and goals are ``D``
   apart: the lines keep ``R`` whenever ``D >= √2 R`` (Turpin, Michael & Kumar, CAPT, 2014,
   state it as ``2√2 r`` for robots of radius ``r = R / 2``). Every vehicle's own optimum is such
   a line with the same time scaling as long as no limit binds, so such a leg often needs no
   SCP iteration; the planner verifies it either way and repairs what it must. A ``fixed``
   formation keeps ``assignment[i] = i``.
2. **Legs**: leg ``f`` is the rest-to-rest mission from the points of formation ``f - 1`` (the
   starts for ``f = 0``) to the assigned points of formation ``f`` in ``transition_s`` (or the
   shortest safe time, for ``auto``), planned by ``plan_mission`` like any mission.
3. **Stitching** (``stitch_show``): the legs' samples end to end, with ``hold_s / h`` steps at
   rest at each formation between them, into one plan with one step ``h``. Each leg ends at rest
   on its goal (to ~1e-14 m: the planner projects onto the end conditions) and the next starts
   there at rest with ``a_0 = 0``, so the stitched samples are still the exact integrals of the
   accelerations (``p[k+1] = p[k] + h v[k] + h²/2 a[k]``). The stitched plan is then verified as a
   whole by ``verify.verify_plan`` (the code of ``gs check``), formations included.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.mission import Mission
from groundstation.planning.assignment import assign_goals
from groundstation.planning.duration import reachability_lower_bound_s
from groundstation.show import Show
from groundstation.trajectory import FormationSpan, Plan, Trajectory


@dataclass(frozen=True)
class Leg:
    """Leg ``index``: reaching formation ``index`` (``formation``) from the one before."""

    index: int
    formation: str
    mission: Mission  # its duration is a first guess when auto
    auto_duration: bool
    assignment: tuple[int, ...]  # vehicle i ends at points_m[assignment[i]] of the formation


def show_legs(show: Show) -> list[Leg]:
    """The show's legs, with each formation's assignment (module docstring, step 1)."""
    scale = np.array([1.0, 1.0, 1.0 / show.vertical_scale])
    here = show.starts_m
    legs = []
    for f, formation in enumerate(show.formations):
        if formation.assign == "fixed":
            assignment = np.arange(len(here))
        else:
            assignment = assign_goals(here, formation.points_m, scale)
        goals = formation.points_m[assignment]
        name = f"{show.name}/{formation.name}"
        if formation.transition_s is None:  # auto: a first guess from the reachability bound
            probe = show.mission(name, here, goals, 3 * show.step_s)
            steps = max(3, int(np.ceil(reachability_lower_bound_s(probe) / show.step_s - 1e-9)))
            duration_s = steps * show.step_s
        else:
            duration_s = formation.transition_s
        legs.append(
            Leg(
                f,
                formation.name,
                show.mission(name, here, goals, duration_s),
                formation.auto,
                tuple(int(g) for g in assignment),
            )
        )
        here = goals
    return legs


def stitch_show(show: Show, legs: list[Leg], leg_plans: list[Plan], stats: dict[str, Any] | None = None) -> Plan:
    """One plan over the whole show from the legs' plans (module docstring, step 3): formation
    ``f`` is reached at the end of leg ``f`` and held ``hold_s``; the plan ends when the last
    hold does. ``stats`` go into the plan as they are."""
    h = float(show.step_s)
    n = len(show.vehicles)
    p_parts = [show.starts_m[:, None, :]]
    v_parts = [np.zeros((n, 1, 3))]
    a_parts = []  # interval accelerations
    spans = []
    k = 0
    for leg, plan, formation in zip(legs, leg_plans, show.formations):
        if abs(plan.step_s - h) > 1e-12 * h:
            raise ValueError(f"leg {leg.formation!r} was planned with step {plan.step_s}, the show's is {h}")
        p, v, a = plan.positions_m(), plan.velocities_mps(), plan.accelerations_mps2()
        steps = p.shape[1] - 1
        p_parts.append(p[:, 1:])
        v_parts.append(v[:, 1:])
        a_parts.append(a[:, :-1])
        k += steps
        arrive = k
        hold = int(round(formation.hold_s / h))
        if hold:
            points = formation.points_m[list(leg.assignment)]
            p_parts.append(np.repeat(points[:, None, :], hold, axis=1))
            v_parts.append(np.zeros((n, hold, 3)))
            a_parts.append(np.zeros((n, hold, 3)))
            k += hold
        spans.append(FormationSpan(formation.name, round(arrive * h, 9), round(k * h, 9), leg.assignment))
    a_parts.append(np.zeros((n, 1, 3)))  # hover at the end
    p, v, a = (np.concatenate(x, axis=1) for x in (p_parts, v_parts, a_parts))
    trajectories = [Trajectory(vid, h, p[i], v[i], a[i]) for i, vid in enumerate(show.ids)]
    final = show.formations[-1].points_m[list(legs[-1].assignment)]
    mission = show.mission(show.name, show.starts_m, final, k * h)
    return Plan(mission, trajectories, stats=dict(stats or {}), show=show, formations=spans)
