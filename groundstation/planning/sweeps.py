"""Sweeps for crowds (method ``sweep``): the fleet re-planned vehicle by vehicle from the
roundabout start, two vehicles at a time.

Where a crowd meets at one point (antipodal swaps, a show's formation changes) the priority pass
of ``decoupled.py`` fails: the first vehicles planned take the meeting point. ``solve_sweeps``
starts instead from the roundabout warm start (``warmstart.py``: everyone veers right round the
meeting point, within the limits) and sweeps the fleet: every vehicle, longest move first, is
re-planned against the current plans of all the others (``decoupled.replan_vehicle``: the
one-vehicle SCP, at most ``SWEEP_ITERATIONS`` iterations), which lowers its effort and keeps it
off everyone.

Two at a time: a sweep takes the vehicles in twos, the next in the order with the one of the
rest whose current plan stays farthest from its own (``sweep_partner``). Both are re-planned
against the plans from before the pair (a Jacobi step inside the Gauss-Seidel sweep), at once on
two cores (``parallel.Pair``, as the priority pass and the blocks do). Where the two new plans
come within R of each other, the second is re-planned again, from its old plan, against the
first's new one, as one vehicle at a time would. So a sweep ends collision-free whenever every
re-plan succeeds, whatever the start: of any two vehicles either the one re-planned later avoided
the other's final plan, or they were a pair whose two new plans were checked against each other.
A vehicle whose re-plan fails keeps its old plan, which everyone re-planned since has avoided.
The result does not depend on the cores: on one, ``Pair`` runs the two re-plans one after the
other on the same inputs.

Sweeps go on while the fleet still collides or the effort still to gain (``remaining_gain``) is
at least ``SWEEP_TOLERANCE`` of the effort, at most ``MAX_SWEEPS`` times. The first sweep's gain
measures how far the start was from the sweeps' course, not their rate: the first extrapolation
is from the third sweep's gain to the second's (until then the last gain itself counts).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import replace

import numpy as np

from groundstation.arrays import FloatArray
from groundstation.planning.collisions import segment_motion_bound
from groundstation.planning.decoupled import (
    _plan_of,
    _subproblem_settings,
    cross_collisions,
    own_trajectories,
    priority_order,
    replan_vehicle,
)
from groundstation.planning.fleet_qp import FleetQP
from groundstation.planning.iterate import make_iterate, reintegrate
from groundstation.planning.parallel import Pair
from groundstation.planning.problem import (
    FleetTrajectories,
    IterationEntry,
    OnIteration,
    PlanningProblem,
    SCPResult,
    SCPSettings,
    pass_entry,
)
from groundstation.planning.scp import no_safe_plan
from groundstation.planning.warmstart import roundabout_targets, track

#: ``solve_sweeps`` stops once the sweeps stand to lower the effort by less than this fraction
#: (extrapolated from the last two sweeps: ``remaining_gain``) ...
SWEEP_TOLERANCE = 0.02
#: ... or, where the joint SCP polishes the sweeps' plan (``sweep-scp``), this one.
POLISHED_SWEEP_TOLERANCE = 0.1
#: ... or after this many sweeps.
MAX_SWEEPS = 8
#: SCP iterations per vehicle and sweep: the next sweep goes on where this one stopped, so
#: converging each subproblem is wasted work (64-swap: 11.1 s with up to 25, 10.2 s with 4 for
#: the same effort, 163-168; 2 iterations need six sweeps).
SWEEP_ITERATIONS = 4
#: PIQP's equilibration passes in the re-plans (``SCPSettings.piqp_preconditioner_iter``): none.
#: Their rows are scaled already; on 360 of the 64-swap's QPs 12.1 interior-point iterations
#: instead of 13.7 and 12 % less time, the 64-swaps' efforts +0.1-0.3 %.
SWEEP_PIQP_PRECONDITIONER_ITER = 0


def remaining_gain(gain: float, last_gain: float) -> float:
    """The effort the sweeps still stand to gain, extrapolated from the last two sweeps' gains as
    a geometric series (linear convergence with ratio ``r = gain / last_gain``:
    ``gain r / (1 - r)``); the last gain itself where there is no ratio below 1 yet."""
    if not np.isfinite(last_gain) or last_gain <= 0.0 or gain >= last_gain:
        return gain
    r = max(gain, 0.0) / last_gain
    return max(gain, 0.0) * r / (1.0 - r)


def sweep_partner(pb: PlanningProblem, p: FloatArray, n: int, candidates: list[int]) -> int | None:
    """Of ``candidates``, the vehicle whose current positions ``p`` (N, K+1, 3) stay farthest from
    vehicle ``n``'s: the largest ``min_k ||E (p_c,k - p_n,k)||`` (the first in the list on a tie),
    so the two new plans of a pair seldom meet; None if there is no candidate."""
    if not candidates:
        return None
    closest_m = np.linalg.norm((p[candidates] - p[n]) * pb.scale, axis=2).min(axis=1)
    return candidates[int(np.argmax(closest_m))]


def paired_sweep(
    pb: PlanningProblem,
    order: Iterable[int],
    a: FloatArray,
    p: FloatArray,
    v: FloatArray,
    sub_settings: SCPSettings,
    pair: Pair,
) -> tuple[int, list[int]]:
    """One sweep over ``order``, two vehicles at a time (module docstring), in place. Returns
    (QPs solved, vehicles that kept their old plan)."""
    queue = [int(n) for n in order]
    qp_solves, failed = 0, []
    # every vehicle's segment motion bound, kept up to date: each re-plan takes the others' from it
    motion_m = segment_motion_bound(p, v, pb.step_s, pb.scale)

    def apply(n: int, res: SCPResult | None) -> None:
        nonlocal qp_solves
        if res is None:
            failed.append(n)
            return
        qp_solves += res.qp_solves
        a[n], p[n], v[n] = res.accelerations_mps2[0], res.positions_m[0], res.velocities_mps[0]
        motion_m[n] = segment_motion_bound(p[n : n + 1], v[n : n + 1], pb.step_s, pb.scale)[0]

    while queue:
        n = queue.pop(0)
        m = sweep_partner(pb, p, n, queue)
        if m is None:
            apply(n, replan_vehicle(pb, n, a, p, v, sub_settings, motion_m))
            continue
        queue.remove(m)
        res_n, res_m = pair.run(
            replan_vehicle, (pb, n, a, p, v, sub_settings, motion_m), (pb, m, a, p, v, sub_settings, motion_m)
        )
        apply(n, res_n)  # res_m was planned against n's old plan: check it against the new one
        if res_n is not None and res_m is not None and cross_collisions(pb, _plan_of(res_n), _plan_of(res_m)).size:
            qp_solves += res_m.qp_solves
            res_m = replan_vehicle(pb, m, a, p, v, sub_settings, motion_m)
        apply(m, res_m)
    return qp_solves, failed


def solve_sweeps(
    pb: PlanningProblem,
    settings: SCPSettings = SCPSettings(),
    progress: OnIteration | None = None,
    optima: FleetTrajectories | None = None,
    max_sweeps: int = MAX_SWEEPS,
    tolerance: float = SWEEP_TOLERANCE,
    workers: int | None = None,
) -> SCPResult:
    """The sweeps from the roundabout start (module docstring), else from the own optima.
    Raises InfeasibleError naming the worst conflict if the fleet still collides after
    ``max_sweeps``. ``workers``: processes for the pairs (``parallel.Pair``: default two on two
    cores; the same plan on one)."""
    t0 = time.perf_counter()
    optima = own_trajectories(pb, settings) if optima is None else optima
    p, v, a = (x.copy() for x in optima)
    target = roundabout_targets(pb, p, v, a)
    a_w = track(FleetQP(pb), target, settings.solver) if target is not None else None
    if a_w is not None:
        p, v, a = (x.copy() for x in reintegrate(pb, a_w))
    order = priority_order(pb)
    sub_settings = replace(
        _subproblem_settings(settings, SWEEP_ITERATIONS), piqp_preconditioner_iter=SWEEP_PIQP_PRECONDITIONER_ITER
    )
    history: list[IterationEntry] = []
    qp_solves = 2
    it = make_iterate(pb, p, v, a)
    last_gain = np.inf
    with Pair(workers) as pair:
        for sweep in range(1, max_sweeps + 1):
            before = it.effort
            solves, failed = paired_sweep(pb, order, a, p, v, sub_settings, pair)
            qp_solves += solves
            it = make_iterate(pb, p, v, a)
            entry = pass_entry(
                sweep, it.effort, it.max_violation_m, time.perf_counter() - t0, stage="sweep", kept_old_plan=len(failed)
            )
            history.append(entry)
            if progress is not None:
                progress(entry)
            gain = before - it.effort
            if it.max_violation_m == 0.0 and remaining_gain(gain, last_gain) < tolerance * it.effort:
                break
            # the first sweep's gain is the start's distance from the sweeps' course (no sweep made
            # the start), so the first ratio is the third sweep's gain to the second's
            last_gain = gain if sweep > 1 else np.inf
    if it.max_violation_m > 0.0:
        raise no_safe_plan(pb, it, len(history))
    return SCPResult(
        it.a, it.p, it.v, history, converged=True, solve_time_s=time.perf_counter() - t0, qp_solves=qp_solves
    )
