"""Sequential convex programming for fleet trajectories (Augugliaro, Schoellig & D'Andrea, 2012):
the trust-region loop.

The problem (``problem.py``; seed report section 3): minimise the effort ``h sum ||a||^2``
(eq. 8) subject to the dynamics, the boundary conditions and the boxes (eqs. 1-2, 9-26), and
``||E (p_i(t) - p_j(t))|| >= R`` for all ``t`` (eq. 27). The collision constraint is non-convex;
around the previous iterate ``x^q`` it is replaced per pair and step by the half-space (eq. 28)::

    eta . E (p_i - p_j) >= R,        eta = E d^q / ||E d^q||,   d^q = p_i^q - p_j^q

on the three Bezier control points of the step (``rows.py``), so each iteration is one convex
QP (``fleet_qp.py``). Segments the iterate violates get a slack ``s >= 0`` paid ``w s``, so no
QP is infeasible; the final plan must have zero violation.

The loop (seed report Algorithm 1 and 2; docs/planner.md, "The loop"):
1. solve the QP without collision rows (each vehicle's own optimum; in closed form where no box
   binds, ``own_optimum.py``); stop if already safe;
   where many of those conflict, start instead from a plan on a coarser grid (``_coarse_start``,
   ``coarse.py``), and where many meet at one point from the roundabout (``warmstart.py``);
2. linearise around the iterate, keep only pair-steps that can come within reach (pruning tied to
   the trust-region radius rho, a working set of the rows near binding, with pairs added back when
   a QP's solution brings them close), solve;
3. trust-region update on the merit ``J = effort + w * violation``: accept and grow rho by
   ``beta_s`` when the actual decrease is at least ``alpha`` times the predicted one, else reject
   and shrink by ``beta_f``;
4. stop when the objective change is below ``epsilon`` AND the re-integrated plan is collision-free
   in continuous time. Never on the objective alone.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from groundstation.arrays import BoolArray, FloatArray
from groundstation.errors import InfeasibleError, LimitsInfeasibleError
from groundstation.planning.coarse import coarse_problem, resample_accelerations, worth_a_coarse_start
from groundstation.planning.dynamics import Layout, effort
from groundstation.planning.fleet_qp import FleetQP, WarmDuals
from groundstation.planning.iterate import Iterate, make_iterate, pair_segments, reintegrate
from groundstation.planning.own_optimum import own_optima_if_unconstrained
from groundstation.planning.problem import IterationEntry, OnIteration, PlanningProblem, SCPResult, SCPSettings
from groundstation.planning.qp import InteriorPointQP, QPProblem, QPResult, exact_solver, solve_qp
from groundstation.planning.rows import (
    SegmentRows,
    in_sorted,
    missing_rows,
    obstacle_rows,
    other_rows,
    pair_keys,
    pair_rows,
    row_margins,
    split_pair_rows,
)
from groundstation.planning.warmstart import roundabout_targets, track

# The problem's types lived here before problem.py; they stay importable from here.
__all__ = ["PlanningProblem", "SCPResult", "SCPSettings", "diagnose_limits", "no_safe_plan", "solve_scp"]


def _given_start(layout: Layout, it: Iterate, qp_iterations: int) -> QPResult:
    """A start that no QP of this loop produced (a warm start, a coarse plan, a given plan), in the
    shape of a QP result: its primal point, no duals, no OSQP step size."""
    return QPResult(layout.pack(it.p, it.v), None, "solved", qp_iterations, 0.0)


def _step_reaches_trust_region(fq: FleetQP, x: FloatArray, it: Iterate, rho_m: float) -> bool:
    """Whether the QP solution ``x`` moved some interior position (per axis) to the trust
    region's edge around the iterate ``it``."""
    ti = fq.trust_idx
    return ti.size > 0 and float(np.max(np.abs(x[ti] - it.p.ravel()[ti]))) >= 0.99 * rho_m


def _merit(it: Iterate, weight: float) -> float:
    return it.effort + weight * it.violation


def diagnose_limits(pb: PlanningProblem, settings: SCPSettings) -> str:
    """Which vehicle's limits admit no rest-to-rest trajectory (each vehicle solved alone)."""
    bad = []
    for n in range(pb.num_vehicles):
        sub = PlanningProblem(
            pb.starts_m[n : n + 1],
            pb.goals_m[n : n + 1],
            pb.step_s,
            pb.num_steps,
            pb.radius_m,
            pb.vertical_scale,
            pb.position_min_m,
            pb.position_max_m,
            pb.velocity_max_mps,
            pb.acceleration_max_mps2,
            pb.jerk_max_mps3,
        )
        fq = FleetQP(sub)
        qp, _, _ = fq.build(SegmentRows.empty(), Iterate.zeros(1, sub.num_steps), np.inf, 0.0)
        res = solve_qp(qp, settings.solver, eps=1e-6, max_iter=50000)
        if not res.ok:
            name = pb.ids[n] if pb.ids else f"vehicle {n}"
            bad.append(name)
    if bad:
        return (
            f"the limits (position box, velocity, acceleration, jerk) admit no rest-to-rest "
            f"trajectory in {pb.num_steps * pb.step_s:g} s for: {', '.join(bad)}"
        )
    return "the limits admit no trajectory for the fleet"


def _coarse_start(pb: PlanningProblem, settings: SCPSettings) -> tuple[FloatArray, dict[str, Any]] | None:
    """Plan ``pb`` with the joint SCP on the coarse grid (``coarse.coarse_problem`` with
    ``settings.coarse_fraction``) and resample the result (``coarse.resample_accelerations``):
    ``(accelerations (N, K, 3), facts about the coarse plan)``, or None when there is no coarse
    grid or no coarse plan (then the fine SCP starts from the own optima as before)."""
    if settings.coarse_fraction is None:
        return None
    pb_c = coarse_problem(pb, settings.coarse_fraction)
    if pb_c is None:
        return None
    try:
        res = solve_scp(pb_c, replace(settings, coarse_fraction=None))
    except InfeasibleError:
        return None
    a = resample_accelerations(res.accelerations_mps2, pb_c.step_s, pb.num_steps, pb.step_s)
    facts = dict(
        coarse_steps=pb_c.num_steps,
        coarse_iterations=len(res.iterations) - 1,
        coarse_qp_solves=res.qp_solves,
        coarse_time_s=res.solve_time_s,
    )
    return a, facts


def solve_scp(
    pb: PlanningProblem,
    settings: SCPSettings = SCPSettings(),
    progress: OnIteration | None = None,
    initial_a: FloatArray | None = None,
) -> SCPResult:
    """Run the SCP loop; returns a plan that is collision-free in continuous time or raises
    ``InfeasibleError`` naming the worst pair (or obstacle), the time and the distance.

    ``initial_a`` (N, K, 3) replaces step 1 (the collision-free-less first QP) with a given
    starting trajectory, e.g. a decoupled plan to refine.
    """
    t_start = time.perf_counter()
    fq = FleetQP(pb)
    L = fq.layout
    R = pb.radius_m
    buffer = settings.separation_buffer_m if settings.separation_buffer_m is not None else 1e-3 * R
    R_eff = R + buffer
    history: list[IterationEntry] = []
    qp_solves = 0

    def report(
        iteration: int,
        it: Iterate,
        rho: float,
        accepted: bool,
        rows: int,
        qp_iters: int,
        eps: float,
        extra: dict[str, Any] | None = None,
    ) -> None:
        entry = dict(
            iteration=iteration,
            objective=it.effort,
            max_violation_m=it.max_violation_m,
            trust_region_m=float(rho) if np.isfinite(rho) else None,
            time_s=time.perf_counter() - t_start,
            accepted=bool(accepted),
            rows=int(rows),
            qp_iterations=int(qp_iters),
            eps=eps,
            **(extra or {}),
        )
        history.append(entry)
        if progress is not None:
            progress(entry)

    # 1. each vehicle's own optimum: the QP without separation rows
    own_optimum = initial_a is None  # the start is each vehicle's own optimum (until a warm start)
    rho = settings.trust_region_m if settings.trust_region_m is not None else max(2.0 * R, 1.0)
    start_facts: dict[str, Any] = {}  # how the start was found, for the first progress entry
    if initial_a is None:
        closed = own_optima_if_unconstrained(pb)
        if closed is not None:  # no box binds: the QP's exact optimum without a QP (own_optimum.py)
            it = make_iterate(pb, *closed)
            res = _given_start(L, it, 0)
        else:
            qp, _, _ = fq.build(SegmentRows.empty(), Iterate.zeros(L.num_vehicles, pb.num_steps), np.inf, 0.0)
            res = solve_qp(qp, exact_solver(settings.solver), eps=1e-6, polish=True)
            qp_solves += 1
            if not res.ok:
                raise LimitsInfeasibleError(diagnose_limits(pb, settings))
            it = make_iterate(pb, *reintegrate(pb, L.unpack(res.solution)[2]))
        if worth_a_coarse_start(pb, settings, it):
            start = _coarse_start(pb, settings)
            if start is not None:
                cand = make_iterate(pb, *reintegrate(pb, start[0]))
                qp_solves += start[1]["coarse_qp_solves"]
                if cand.violation < it.violation:
                    it, own_optimum, start_facts = cand, False, dict(start="coarse", **start[1])
                    rho = settings.coarse_trust_region_factor * R
                    res = _given_start(L, it, res.iterations)
        if settings.warm_start == "roundabout" and it.max_violation_m > 0.0:
            target = roundabout_targets(pb, it.p, it.v, it.a)
            a_w = track(fq, target, settings.solver) if target is not None else None
            if a_w is not None:
                qp_solves += 1
                cand = make_iterate(pb, *reintegrate(pb, a_w))
                if cand.violation < it.violation:
                    it, own_optimum = cand, False
                    res = _given_start(L, it, res.iterations)
    else:
        it = make_iterate(pb, *reintegrate(pb, np.asarray(initial_a, float)))
        res = _given_start(L, it, 0)
    report(0, it, rho, True, 0, res.iterations, 1e-6, start_facts)
    # OSQP's step size is not carried over from the first QP: without separation rows it settles
    # near 1e-2, and started there the first QP with rows needed 2-3x the iterations of
    # OSQP's default (performance.md, "step size")
    rho_osqp: float | None
    x_warm, rho_osqp = res.solution, None
    warm_duals: WarmDuals | None = None  # WarmDuals of the last accepted QP (OSQP only)
    #: keys of the pair rows within the working-set margin of binding at the last accepted solution
    binding_keys = np.zeros(0, dtype=np.int64)
    weight = settings.penalty_weight
    best_feasible = it if it.max_violation_m == 0.0 else None
    # the own optima are optimal when safe; a warm start (or a given start) still has to be improved
    converged = it.max_violation_m == 0.0 and own_optimum
    last_change = np.inf
    iteration = 0
    least_violation_m, improved_at = it.max_violation_m, 0
    while not converged and iteration < settings.max_iterations:
        if it.max_violation_m < 0.95 * least_violation_m:
            least_violation_m, improved_at = it.max_violation_m, iteration
        if (
            settings.stall_iterations is not None
            and it.max_violation_m > 1e-2 * R
            and iteration - improved_at >= settings.stall_iterations
        ):
            break  # stalled while still colliding (not while closing the last millimetres)
        iteration += 1
        eps = settings.qp_eps if last_change > 0.01 else settings.qp_eps_final
        if it.max_violation_m > settings.coarse_violation_fraction * R:
            eps = settings.qp_eps_coarse  # far from feasible: the QP only has to point the way
        elif it.max_violation_m > 0 and it.max_violation_m < 1e-2 * R:
            # nearly safe: close the last millimetres accurately (at 1e-5 one QP of the 32-swap
            # took 4,475 ADMM iterations; at 1e-4 the whole plan took 1,425)
            eps = settings.qp_eps_final
        margin = settings.prune_margin_factor * min(rho, R)
        ci, cj, ck, dist, ctau = pair_segments(pb, it.p, it.v, it.a, R_eff + margin)[:5]
        near = ck >= 1
        if settings.working_set_factor is not None:
            was_binding = in_sorted(pair_keys(pb, ci, cj, ck), binding_keys)
            near &= (dist < R_eff + settings.working_set_factor * R) | was_binding
        rows = pair_rows(pb, it, ci[near], cj[near], ck[near], R_eff, ctau[near])
        rows = rows.concat(obstacle_rows(pb, it, buffer + margin))
        rows = rows.concat(other_rows(pb, it, margin, R_eff))
        # from 1e-3 on to an interior-point method when the solver is OSQP (qp.EXACT_SOLVER)
        solver = exact_solver(settings.solver) if eps <= settings.qp_eps else settings.solver
        acc_rows: BoolArray | None = None  # every acceleration row
        if solver == "piqp" and settings.acceleration_working_set is not None:
            # the acceleration box's working set (PIQP only: it takes no warm start, while OSQP's
            # maps the static rows' duals by position)
            acc_rows = fq.acceleration_values(it.a) >= settings.acceleration_working_set * fq.acceleration_bound
        add_back_round = 0
        duals = warm_duals  # the next solve's dual warm start: the last round's, else the last accepted QP's
        while True:
            split = settings.coupling == "split" or (settings.coupling == "hybrid" and it.max_violation_m > 0.0)
            qrows = split_pair_rows(rows, it, pb.step_s) if split else rows
            step_qp: QPProblem | InteriorPointQP
            if solver == "piqp":  # PIQP's form made directly (fleet_qp.FleetQP.build_interior_point)
                step_qp, soft, need = fq.build_interior_point(qrows, it, rho, weight, acc_rows)
            else:
                step_qp, soft, need = fq.build(qrows, it, rho, weight, acc_rows)
            n_state = L.n_state
            x0 = np.concatenate([x_warm[:n_state], need])
            y0: FloatArray | None = duals.for_rows(qrows, soft) if duals is not None else None
            res = solve_qp(
                step_qp,
                solver,
                x0=x0,
                y0=y0,
                rho=rho_osqp,
                eps=eps,
                polish=eps <= 1e-5,
                piqp_preconditioner_iter=settings.piqp_preconditioner_iter,
            )
            qp_solves += 1
            if not res.ok:
                break
            a_qp = L.unpack(res.solution[:n_state])[2]
            fine = reintegrate(pb, a_qp)
            # the QP's own value of the candidate: its effort plus the weighted slack
            predicted = effort(fine[2], pb.step_s) + weight * float(np.sum(res.solution[n_state:]))
            predicted_decrease = _merit(it, weight) - predicted
            if it.max_violation_m == 0.0 and predicted_decrease <= settings.epsilon * max(it.effort, 1e-9):
                # the model predicts no worthwhile decrease from a collision-free iterate:
                # converged; the rows and slacks a later round would add can only raise the QP's
                # optimum, so they cannot predict a worthwhile decrease either
                converged = True
                break
            cand = make_iterate(pb, *fine)
            # pairs the pruning left out but the new iterate brings close: add and re-solve
            extra = missing_rows(pb, it, cand, rows, R_eff)
            if add_back_round == settings.max_add_back_rounds:
                extra = SegmentRows.empty()
            over: BoolArray | None = None
            if acc_rows is not None:
                # acceleration rows left out that the solution exceeds: always added (a QP's
                # solution must keep the box), the rows only change in number, so this ends
                over = ~acc_rows & (fq.acceleration_values(a_qp) > fq.acceleration_bound * (1.0 + 1e-6) + 1e-12)
                acc_rows = acc_rows | over
            if len(extra) == 0 and (over is None or not over.any()):
                break
            rows = rows.concat(extra)
            add_back_round += 1
            x_warm = res.solution
            if res.y is not None:  # OSQP: the next round starts from this round's duals too
                duals = WarmDuals.of(res.y, qrows, soft, fq.n_static)
        if not res.ok:
            rho *= settings.beta_failure
            report(iteration, it, rho, False, len(rows), res.iterations, eps)
            if rho < settings.min_trust_region_m:
                break
            continue
        if converged:
            report(iteration, it, rho, False, len(rows), res.iterations, eps)
            break
        prev_violation = it.violation
        actual_decrease = _merit(it, weight) - _merit(cand, weight)
        accepted = (
            actual_decrease >= settings.alpha * predicted_decrease
            or (cand.violation <= it.violation and cand.effort <= it.effort * (1 + 1e-9))
            or (
                # safety first: a collision-free candidate from a violating iterate is progress even
                # when the penalty weight is still too low for the merit to say so
                cand.max_violation_m == 0.0 and it.max_violation_m > 0.0
            )
        )
        if accepted:
            change = abs(cand.effort - it.effort) / max(abs(it.effort), 1e-9)
            last_change = change
            grow = settings.beta_success
            if start_facts.get("start") == "coarse" and _step_reaches_trust_region(fq, res.solution, it, rho):
                grow = settings.coarse_trust_region_growth
            it = cand
            rho *= grow
            x_warm, rho_osqp = res.solution, res.rho
            warm_duals = WarmDuals.of(res.y, qrows, soft, fq.n_static) if res.y is not None else None
            if settings.working_set_factor is not None:
                binding = row_margins(rows, cand, pb.step_s) < settings.working_set_factor * R
                binding_keys = rows.keys[binding & (rows.j >= 0)]  # sorted, as rows.keys
            if it.max_violation_m == 0.0:
                best_feasible = it
                if change < settings.epsilon:
                    converged = True
            if it.max_violation_m > 0.0 and cand.violation > 0.5 * prev_violation:
                # slack still paid and not shrinking fast: raise the price
                weight = min(weight * 2.0, settings.penalty_max)
        else:
            rho *= settings.beta_failure
        report(iteration, it, rho, accepted, len(rows), res.iterations, eps)
        if rho < settings.min_trust_region_m:
            break

    final = it if it.max_violation_m == 0.0 else best_feasible
    if final is None and start_facts.get("start") == "coarse":
        # the coarse start led to no safe plan: plan from the own optima, as without it
        return solve_scp(pb, replace(settings, coarse_fraction=None), progress)
    if final is None:
        raise no_safe_plan(pb, it, iteration)
    return SCPResult(
        final.a,
        final.p,
        final.v,
        history,
        converged=converged,
        solve_time_s=time.perf_counter() - t_start,
        qp_solves=qp_solves,
    )


def no_safe_plan(pb: PlanningProblem, it: Iterate, iteration: int) -> InfeasibleError:
    """The error for a loop that ended without a collision-free iterate, naming its worst
    violation; ``.worst`` carries ``it.worst`` (kind, index, other index, t, distance) for
    callers that repair (decoupled.py)."""
    R = pb.radius_m
    assert it.worst, "an iterate without a violation has a safe plan"
    kind, a_idx, b_idx, t, d = it.worst

    def name(n: int) -> str:
        return pb.ids[n] if pb.ids else f"vehicle {n}"

    if kind == "other":
        other = pb.other_ids[b_idx] if pb.other_ids else f"fixed vehicle {b_idx}"
        error = InfeasibleError(
            f"no collision-free plan found after {iteration} SCP iterations: {name(a_idx)} and "
            f"{other} come {d:.3f} m apart at t = {t:.2f} s (radius of avoidance {R:g} m)"
        )
    elif kind == "pair":
        error = InfeasibleError(
            f"no collision-free plan found after {iteration} SCP iterations: {name(a_idx)} and "
            f"{name(b_idx)} come {d:.3f} m apart at t = {t:.2f} s (radius of avoidance {R:g} m); "
            f"try a longer duration_s, a smaller radius_m, or looser limits"
        )
    else:
        error = InfeasibleError(
            f"no obstacle-free plan found after {iteration} SCP iterations: {name(a_idx)} is "
            f"{-d:.3f} m inside obstacle {b_idx} at t = {t:.2f} s"
        )
    error.worst = it.worst
    return error
