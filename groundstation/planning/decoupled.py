"""Decoupled (prioritised) SCP: one vehicle at a time against the fixed plans of the others.

After Chen, Cutler & How (ICRA 2015, incremental SCP): vehicles are planned in priority order;
vehicle ``n`` solves the single-vehicle SCP of ``scp.py`` with the already planned vehicles as
fixed moving obstacles, so each QP has one vehicle's variables (its KKT factorisation is tiny and
its cost does not grow with N). Optional Gauss-Seidel sweeps then re-plan each vehicle against
all the others' current plans, which can only lower its own effort while staying safe.

Repair (the classic failure of fixed priorities is a vehicle that cannot get out of the way of
those planned before it: a nearly stationary one in the middle of a crowd): when a vehicle's
subproblem finds no safe plan, the planned vehicle it comes closest to joins it and the two are
re-planned *jointly* against everyone else (a small joint SCP that shares the avoidance); if that
fails too, the next conflicting vehicle joins, up to ``MAX_GROUP`` vehicles. The planned set stays
mutually collision-free throughout: a group is planned against all planned vehicles outside it.
A vehicle whose largest group still fails is planned next, on its own optimum, ahead of the
planned vehicles its own optimum conflicts with, which are planned again after it; the other
planned vehicles keep their plans (a subset of a collision-free set is collision-free, and the
vehicle's own optimum keeps clear of them), at most ``MAX_RESTARTS`` times. (Until issue 17 the
whole pass started again from the beginning, the vehicle first: on a 200-vehicle transition
that doubled the pass.)

``sweeps.solve_sweeps`` (method ``sweep``, for crowds that meet at one point) skips the priority
pass: it starts from the roundabout warm start and sweeps the fleet, every vehicle against the
current plans of all the others, until the effort stops falling.

The result is collision-free in continuous time when every subproblem succeeds; the caller
verifies it independently all the same.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import TypeAlias

import numpy as np

from groundstation.arrays import FloatArray, IntArray
from groundstation.errors import InfeasibleError, LimitsInfeasibleError
from groundstation.planning import collisions as col
from groundstation.planning.dynamics import Layout
from groundstation.planning.fleet_qp import FleetQP
from groundstation.planning.iterate import Iterate, make_iterate, other_segments, pair_segments, reintegrate
from groundstation.planning.own_optimum import unconstrained_own_optima, within_boxes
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
from groundstation.planning.qp import exact_solver, solve_qp
from groundstation.planning.rows import SegmentRows
from groundstation.planning.scp import diagnose_limits, solve_scp

#: A group's plan: the vehicles planned together (the one asked for first) and their result.
GroupPlan: TypeAlias = tuple[list[int], SCPResult]


def own_trajectories(pb: PlanningProblem, settings: SCPSettings) -> FleetTrajectories:
    """Each vehicle's minimum-effort trajectory ignoring the others, as ``(p, v, a)`` (exact
    integrals, ``iterate.reintegrate``): what the priority pass and the sweeps start from.

    One small QP per vehicle, solved by ``qp.exact_solver``, rather than one block-diagonal QP
    for the fleet: the same optima, but with OSQP at 1e-6 the fleet QP's ADMM and polish cost grew
    with the whole fleet (7 s for 100 vehicles at K = 100); with PIQP the 1000 small QPs of the
    1000-vehicle formation change take 2.5 s (OSQP 2.9 s). A vehicle whose boxes do not bind at
    its closed-form optimum (``own_optimum.py``: the QP's exact answer there) needs no QP at all."""
    N, K = pb.num_vehicles, pb.num_steps
    closed_p, closed_v, closed_a = unconstrained_own_optima(pb)
    free = within_boxes(pb, closed_p, closed_v, closed_a)
    a = np.zeros((N, K, 3))
    a[free] = closed_a[free]
    zero = Iterate.zeros(1, K)
    for n in np.flatnonzero(~free):
        fq = FleetQP(
            replace(pb, starts_m=pb.starts_m[n : n + 1], goals_m=pb.goals_m[n : n + 1], ids=(), others=(), other_ids=())
        )
        qp, _, _ = fq.build(SegmentRows.empty(), zero, np.inf, 0.0)
        res = solve_qp(qp, exact_solver(settings.solver), eps=1e-6, polish=True)
        if not res.ok:
            raise LimitsInfeasibleError(diagnose_limits(pb, settings))
        a[n] = Layout(1, K, pb.step_s).unpack(res.solution)[2][0]
    return reintegrate(pb, a)


def priority_order(pb: PlanningProblem) -> IntArray:
    """Longest moves first (deviating them costs most); ties by mission order."""
    dist = np.linalg.norm(pb.goals_m - pb.starts_m, axis=1)
    order: IntArray = np.lexsort((np.arange(pb.num_vehicles), -np.round(dist, 9)))
    return order


#: Largest group re-planned jointly when a vehicle alone finds no safe plan.
MAX_GROUP = 6
#: When even that fails, the vehicle is planned next, ahead of the planned vehicles its own
#: optimum conflicts with (module docstring), at most this many times.
MAX_RESTARTS = 2
#: SCP iterations per subproblem: a stuck subproblem stagnates within a dozen iterations (it
#: keeps the same small violation), so more only delay the repair.
SUB_ITERATIONS = 25
#: ... and one that has not reduced its worst violation by 5 % in this many iterations is handed
#: to the repair at once.
STALL_ITERATIONS = 5


def _subproblem_settings(settings: SCPSettings, iterations: int) -> SCPSettings:
    """The fleet's settings for its small subproblems: at most ``iterations`` SCP iterations,
    the stall rule, and ``qp.exact_solver`` (PIQP for the default OSQP)."""
    return replace(
        settings,
        max_iterations=min(settings.max_iterations, iterations),
        stall_iterations=STALL_ITERATIONS,
        solver=exact_solver(settings.solver),
    )


def _subproblem(
    pb: PlanningProblem,
    group: Sequence[int],
    others: Sequence[int],
    a: FloatArray,
    p: FloatArray,
    v: FloatArray,
    motion_m: FloatArray | None = None,
) -> PlanningProblem:
    """The vehicles ``group`` to plan, with ``others`` as fixed moving obstacles; ``motion_m``: the
    fleet's ``collisions.segment_motion_bound`` (N, K) where the caller keeps it (the sweeps),
    else computed here for ``others``."""
    g, idx = np.asarray(group, dtype=int), np.asarray(others, dtype=int)
    fixed: tuple[FloatArray, ...] = (p[idx], v[idx], a[idx]) if idx.size else ()
    motion = None
    if idx.size:
        motion = (
            motion_m[idx] if motion_m is not None else col.segment_motion_bound(p[idx], v[idx], pb.step_s, pb.scale)
        )
    return replace(
        pb,
        starts_m=pb.starts_m[g],
        goals_m=pb.goals_m[g],
        ids=tuple(pb.ids[n] for n in g) if pb.ids else (),
        others=fixed,
        other_ids=tuple(pb.ids[j] for j in idx) if pb.ids else (),
        others_motion=motion,
    )


def plan_with_repair(
    pb: PlanningProblem,
    n: int,
    planned: list[int],
    a: FloatArray,
    p: FloatArray,
    v: FloatArray,
    settings: SCPSettings,
    max_group: int = MAX_GROUP,
    near: list[int] | None = None,
) -> GroupPlan:
    """Plan vehicle ``n`` (on its own optimum) against the ``planned`` ones; if it finds no safe
    plan, re-plan it jointly with the planned vehicle it conflicts with, growing the group one
    conflict at a time up to ``max_group``. Returns the group (``n`` first) and its result;
    raises the last ``InfeasibleError`` when even the largest group fails. ``near``: the planned
    vehicles that can conflict with ``n``'s own optimum (those off their own optima and those
    whose own optima conflict with it; None: all), against which alone its own optimum is
    checked first."""
    group, others = [int(n)], list(planned)
    check = others if near is None else list(near)
    it = make_iterate(_subproblem(pb, group, check, a, p, v), p[group], v[group], a[group])
    if it.max_violation_m == 0.0:  # its own optimum (the start) already avoids everyone planned
        return group, SCPResult(it.a, it.p, it.v, [], converged=True, solve_time_s=0.0, qp_solves=0)
    sub = _subproblem(pb, group, others, a, p, v)
    while True:
        try:
            return group, solve_scp(sub, settings, initial_a=a[group])
        except InfeasibleError as e:
            worst = getattr(e, "worst", ())
            if len(group) >= max_group or not worst or worst[0] != "other":
                raise
            group.append(int(others[worst[2]]))
            others = [j for j in planned if j not in group]
            sub = _subproblem(pb, group, others, a, p, v)


def _plan_or_error(
    n: int,
    pb: PlanningProblem,
    planned: list[int],
    a: FloatArray,
    p: FloatArray,
    v: FloatArray,
    settings: SCPSettings,
    max_group: int,
    near: list[int] | None = None,
) -> GroupPlan | InfeasibleError:
    """``plan_with_repair``'s (group, result), or the ``InfeasibleError`` it raised."""
    try:
        return plan_with_repair(pb, n, planned, a, p, v, settings, max_group, near)
    except InfeasibleError as e:
        return e


def cross_collisions(pb: PlanningProblem, first: FleetTrajectories, second: FleetTrajectories) -> IntArray:
    """Which vehicles of the plans ``second = (p, v, a)`` come within R of one of ``first``
    (indices into ``second``), in continuous time: ``iterate.other_segments`` with ``first`` as
    the fixed vehicles (pairs within either set are not searched)."""
    p, v, a = second
    i, _, _, dist, _ = other_segments(replace(pb, others=first, others_motion=None), p, v, a, pb.radius_m)
    colliding: IntArray = np.unique(i[dist < pb.radius_m])
    return colliding


def _plan_of(res: SCPResult) -> FleetTrajectories:
    return res.positions_m, res.velocities_mps, res.accelerations_mps2


def _standing(
    pb: PlanningProblem, outcome: GroupPlan, outcome_m: GroupPlan | InfeasibleError | None
) -> list[GroupPlan]:
    """The outcomes of a pair that stand: the first's always; the second's, planned without the
    first's new plan, only if it found a plan, its group shares no vehicle with the first's, and
    the two groups' new plans keep R apart."""
    if outcome_m is None or isinstance(outcome_m, InfeasibleError) or set(outcome_m[0]) & set(outcome[0]):
        return [outcome]
    if cross_collisions(pb, _plan_of(outcome[1]), _plan_of(outcome_m[1])).size == 0:
        return [outcome, outcome_m]
    return [outcome]


def solve_decoupled(
    pb: PlanningProblem,
    settings: SCPSettings = SCPSettings(),
    progress: OnIteration | None = None,
    sweeps: int = 0,
    order: Sequence[int] | IntArray | None = None,
    max_group: int = MAX_GROUP,
    max_restarts: int = MAX_RESTARTS,
    optima: FleetTrajectories | None = None,
    workers: int | None = None,
) -> SCPResult:
    """Prioritised SCP with group repair (``max_group = 1``: none) and up to ``max_restarts``
    restarts, then ``sweeps`` Gauss-Seidel passes; raises InfeasibleError naming the vehicles
    whose (largest) group found no safe plan in the last pass. ``optima``:
    ``own_trajectories(pb)`` if the caller has it already.

    The pass takes the vehicles in twos (``parallel.Pair``; ``workers``: its processes, default
    two on two cores, with the same result on one): both are planned against the vehicles
    planned before them, and the second's plan stands only if its group shares no vehicle with
    the first's and the two groups' new plans do not collide; else it is planned again, next,
    against the first's new plan."""
    t0 = time.perf_counter()
    optima = own_trajectories(pb, settings) if optima is None else optima
    p, v, a = (x.copy() for x in optima)
    queue: list[int] = list(priority_order(pb) if order is None else order)
    sub_settings = _subproblem_settings(settings, SUB_ITERATIONS)
    history: list[IterationEntry] = []
    qp_solves = 1
    planned: list[int] = []
    repairs = restarts = 0

    def report(label: str) -> None:
        effort = float(np.sum(a * a) * pb.step_s)
        entry = pass_entry(
            len(history), effort, 0.0, time.perf_counter() - t0, stage=label, repairs=repairs, restarts=restarts
        )
        history.append(entry)
        if progress is not None:
            progress(entry)

    # the pairs whose own optima conflict, and who flies off their own optimum: a vehicle's own
    # optimum need only be checked against these (a 1000-vehicle formation: 11 s checking each
    # against all those planned before it)
    ci, cj = pair_segments(pb, *optima, pb.radius_m)[:2]
    partners: list[set[int]] = [set() for _ in range(pb.num_vehicles)]
    for x, y in zip(ci.tolist(), cj.tolist()):
        partners[x].add(y)
        partners[y].add(x)
    off_optimum = np.zeros(pb.num_vehicles, dtype=bool)

    def near(k: int) -> list[int]:
        return [j for j in planned if off_optimum[j] or j in partners[k]]

    position = 0
    with Pair(workers) as pair:
        while position < len(queue):
            n = int(queue[position])
            m = int(queue[position + 1]) if position + 1 < len(queue) else None
            args = (pb, planned, a, p, v, sub_settings, max_group)
            near_n = near(n)
            if m is None:
                outcome, outcome_m = _plan_or_error(n, *args, near_n), None
            else:
                near_m = near(m)
                if not near_n and not near_m and m not in partners[n]:
                    # both own optima are safe: nothing to plan (no worker needed)
                    outcome, outcome_m = _plan_or_error(n, *args, []), _plan_or_error(m, *args, [])
                else:  # both against the plans from before the pair (parallel.py)
                    outcome, outcome_m = pair.run(_plan_or_error, (n, *args, near_n), (m, *args, near_m))
            if isinstance(outcome, InfeasibleError):
                if restarts >= max_restarts:
                    raise outcome
                # even its largest group found no way through: plan it first, and again after it
                # the planned vehicles its own optimum conflicts with; the others keep their plans
                restarts += 1
                optimum_n = (optima[0][n : n + 1], optima[1][n : n + 1], optima[2][n : n + 1])
                planned_plans = (p[planned], v[planned], a[planned])
                unplanned = [planned[i] for i in cross_collisions(pb, optimum_n, planned_plans)]
                kept = [k for k in planned if k not in unplanned]
                for k in unplanned:
                    p[k], v[k], a[k] = optima[0][k], optima[1][k], optima[2][k]
                off_optimum[unplanned] = False
                queue = kept + [n] + unplanned + queue[position + 1 :]
                planned, position = kept, len(kept)
                continue
            for group, res in _standing(pb, outcome, outcome_m):
                qp_solves += res.qp_solves
                repairs += len(group) > 1
                a[group], p[group], v[group] = res.accelerations_mps2, res.positions_m, res.velocities_mps
                off_optimum[group] |= res.qp_solves > 0  # no QP: it kept its own optimum
                planned.append(group[0])
                position += 1
    report("priority")
    for _ in range(sweeps):  # starts from a safe plan, stays safe
        qp_solves += gauss_seidel_sweep(pb, queue, a, p, v, sub_settings)[0]
        report("sweep")
    return SCPResult(a, p, v, history, converged=True, solve_time_s=time.perf_counter() - t0, qp_solves=qp_solves)


def gauss_seidel_sweep(
    pb: PlanningProblem, order: Iterable[int], a: FloatArray, p: FloatArray, v: FloatArray, sub_settings: SCPSettings
) -> tuple[int, list[int]]:
    """Re-plan each vehicle in ``order`` against the current plans of all the others, in place.

    Safe after one sweep whatever the start, if every subproblem succeeds: of any two vehicles
    the one re-planned later avoided the other's final plan. A vehicle whose subproblem finds
    no safe plan keeps its old one. Returns (QPs solved, vehicles that kept their old plan)."""
    qp_solves, failed = 0, []
    for vehicle in order:
        n = int(vehicle)
        res = replan_vehicle(pb, n, a, p, v, sub_settings)
        if res is None:
            failed.append(n)
            continue
        qp_solves += res.qp_solves
        a[n], p[n], v[n] = res.accelerations_mps2[0], res.positions_m[0], res.velocities_mps[0]
    return qp_solves, failed


def replan_vehicle(
    pb: PlanningProblem,
    n: int,
    a: FloatArray,
    p: FloatArray,
    v: FloatArray,
    sub_settings: SCPSettings,
    motion_m: FloatArray | None = None,
) -> SCPResult | None:
    """Vehicle ``n`` re-planned from its current plan against everyone else's current plans (a
    sweep's step); None if the SCP finds no safe plan. ``motion_m``: as for ``_subproblem``."""
    others = [j for j in range(pb.num_vehicles) if j != n]
    try:
        return solve_scp(_subproblem(pb, [n], others, a, p, v, motion_m), sub_settings, initial_a=a[n : n + 1])
    except InfeasibleError:
        return None
