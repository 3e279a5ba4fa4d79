"""From a mission to a verified plan: feasibility bounds, SCP, independent verification."""

from __future__ import annotations

import time

import numpy as np

from groundstation.arrays import IntArray
from groundstation.errors import InfeasibleError, InputError, LimitsInfeasibleError
from groundstation.mission import Cylinder, Mission, Sphere
from groundstation.planning.problem import (
    FleetTrajectories,
    OnIteration,
    PlanningProblem,
    SCPResult,
    SCPSettings,
    pass_entry,
)
from groundstation.trajectory import Plan, Trajectory

#: The QPs are solved to a tolerance, so the planner works with limits tightened by this
#: fraction (and the position box by ``LIMIT_MARGIN_M``); the exported plan is then checked
#: against the mission's exact limits. OSQP's relative tolerance of 1e-3 on positions of a few
#: metres allows a few millimetres (a 200-vehicle decoupled plan came 1.6 mm past a 1 mm margin
#: and failed verification), hence 5 mm.
LIMIT_MARGIN = 1e-3
LIMIT_MARGIN_M = 5e-3


def problem_from_mission(mission: Mission, margin: float = LIMIT_MARGIN) -> PlanningProblem:
    """The mission as arrays for the numerics, with rate limits scaled by ``1 - margin`` and the
    position box shrunk by ``LIMIT_MARGIN_M`` (never past a start or goal)."""
    lim = mission.limits
    pts = np.vstack([mission.starts_m, mission.goals_m])
    pmin = np.minimum(np.asarray(lim.position_min_m, float) + LIMIT_MARGIN_M * (margin > 0), pts.min(axis=0))
    pmax = np.maximum(np.asarray(lim.position_max_m, float) - LIMIT_MARGIN_M * (margin > 0), pts.max(axis=0))
    shrink = 1.0 - margin
    spheres = tuple(
        (np.asarray(o.center_m, float), float(o.radius_m)) for o in mission.obstacles if isinstance(o, Sphere)
    )
    cylinders = tuple(
        (np.asarray(o.center_m, float), float(o.radius_m), float(o.z_min_m), float(o.z_max_m))
        for o in mission.obstacles
        if isinstance(o, Cylinder)
    )
    return PlanningProblem(
        starts_m=mission.starts_m,
        goals_m=mission.goals_m,
        step_s=float(mission.step_s),
        num_steps=mission.num_steps,
        radius_m=float(mission.radius_m),
        vertical_scale=float(mission.vertical_scale),
        position_min_m=pmin,
        position_max_m=pmax,
        velocity_max_mps=np.asarray(lim.velocity_max_mps, float) * shrink,
        acceleration_max_mps2=np.asarray(lim.acceleration_max_mps2, float) * shrink,
        jerk_max_mps3=np.asarray(lim.jerk_max_mps3, float) * shrink,
        spheres=spheres,
        cylinders=cylinders,
        ids=tuple(mission.ids),
    )


METHODS = ("auto", "scp", "hybrid", "roundabout", "split", "decoupled", "refine", "blocks", "sweep", "sweep-scp")

#: Above this many vehicles the joint SCP's first coupled QP (from straight lines that collide) is
#: the expensive one (31 s of 69 s for 50 vehicles at K = 100), so ``auto`` first plans the fleet
#: decoupled (prioritised SCP with group repair: collision-free in seconds, cost linear in N) and
#: refines that plan with the joint SCP (``refine``: the same effort as the joint SCP).
#: Above ``AUTO_REFINE_MAX_VEHICLES`` even the joint refinement's QPs are too large (90 s at 200
#: vehicles) and the decoupled plan is refined block by block instead (``blocks``: the joint SCP
#: on blocks of at most 25 vehicles in turn, the others fixed). Where a crowd meets at one point
#: (antipodal swaps, shows) the decoupled plan fails, so there ``auto`` starts with Gauss-Seidel
#: sweeps from the roundabout warm start (``sweep``), then the hybrid SCP from that start
#: (docs/planner.md, performance.md). A crowd of up to ``AUTO_JOINT_MAX_VEHICLES`` gets the joint
#: SCP from the sweeps' plan (``sweep-scp``): from straight lines that meet at one point its
#: first iterations make a wide detour (16-swap, goals turned 0.05 rad: effort 13.1 -> 118 -> 44)
#: and it polishes for up to 16 iterations into a poorer local optimum; from the sweeps it needs
#: 4-8 and ends 0-14 % lower (docs/performance.md, "Small crowds").
AUTO_JOINT_MAX_VEHICLES = 24
AUTO_REFINE_MAX_VEHICLES = 64
#: A crowd of up to this many gets ``sweep-scp`` too: from the arc-timed roundabout start the
#: 32-swap's sweeps end at 32.59 (more sweeps: 32.34) where the joint SCP takes them on to 30.46
#: (1-2 s more of one core; docs/performance.md, "Eighth pass").
AUTO_CROWD_JOINT_MAX_VEHICLES = 32


def _run(
    method: str,
    pb: PlanningProblem,
    settings: SCPSettings,
    progress: OnIteration | None,
    optima: FleetTrajectories | None = None,
    workers: int | None = None,
) -> SCPResult:
    """Run one method; ``optima``: ``decoupled.own_trajectories(pb)`` when already computed;
    ``workers``: processes the decoupled pass and the blocks may use (``parallel.Pair``)."""
    from dataclasses import replace

    from groundstation.planning.decoupled import solve_decoupled
    from groundstation.planning.scp import solve_scp
    from groundstation.planning.sweeps import POLISHED_SWEEP_TOLERANCE, solve_sweeps

    if method == "scp":
        return solve_scp(pb, replace(settings, coupling="joint"), progress=progress)
    if method == "split":
        return solve_scp(pb, replace(settings, coupling="split"), progress=progress)
    if method == "hybrid":
        return solve_scp(pb, replace(settings, coupling="hybrid"), progress=progress)
    if method == "roundabout":  # hybrid from the roundabout warm start; auto's fallback for large fleets
        return solve_scp(pb, replace(settings, coupling="hybrid", warm_start="roundabout"), progress=progress)
    if method == "decoupled":
        return solve_decoupled(pb, settings, progress=progress, optima=optima, workers=workers)
    if method == "blocks":  # the decoupled plan refined by the joint SCP on blocks of vehicles
        from groundstation.planning.blocks import solve_blocks

        return solve_blocks(pb, settings, progress=progress, optima=optima, workers=workers)
    if method == "sweep":  # Gauss-Seidel from the roundabout start: crowds
        return solve_sweeps(pb, settings, progress=progress, optima=optima, workers=workers)
    if method in ("refine", "sweep-scp"):  # the joint SCP from a collision-free plan
        if method == "refine":
            start = solve_decoupled(pb, settings, progress=progress, optima=optima, workers=workers)
        else:  # the joint SCP polishes what the sweeps leave: they may stop sooner
            start = solve_sweeps(pb, settings, progress, optima, tolerance=POLISHED_SWEEP_TOLERANCE, workers=workers)
        res = solve_scp(pb, replace(settings, coupling="joint"), progress=progress, initial_a=start.accelerations_mps2)
        return replace(
            res,
            iterations=start.iterations + res.iterations,
            qp_solves=start.qp_solves + res.qp_solves,
            solve_time_s=start.solve_time_s + res.solve_time_s,
        )
    raise InputError(f"--method: expected one of {', '.join(METHODS)}, got {method!r}")


def method_chain(method: str, num_vehicles: int, crowd: bool = False) -> list[str]:
    """The methods tried, in order: the chosen one, then the others as fallbacks (``auto``).
    ``crowd``: ``warmstart.CROWD`` or more straight paths meet at one point (``meets_in_a_crowd``),
    where the decoupled plan fails (after 2-4 s on 32- and 64-swaps) and the roundabout start
    is the one that works (``sweep`` from it, then ``roundabout``; up to
    ``AUTO_CROWD_JOINT_MAX_VEHICLES``, ``sweep-scp`` first: the joint SCP from the sweeps' plan)."""
    if method != "auto":
        return [method]
    if num_vehicles <= AUTO_JOINT_MAX_VEHICLES:
        return (["sweep-scp"] if crowd else []) + ["scp", "hybrid", "split", "decoupled"]
    if crowd:
        polished = ["sweep-scp"] if num_vehicles <= AUTO_CROWD_JOINT_MAX_VEHICLES else []
        return polished + ["sweep", "roundabout", "hybrid", "split", "decoupled"]
    if num_vehicles <= AUTO_REFINE_MAX_VEHICLES:
        return ["refine", "roundabout", "hybrid", "split"]
    return ["blocks", "roundabout", "hybrid", "split"]


def plan_mission(
    mission: Mission,
    solver: str = "osqp",
    progress: OnIteration | None = None,
    settings: SCPSettings | None = None,
    method: str = "auto",
    workers: int | None = None,
) -> Plan:
    """Plan ``mission``; returns a Plan verified collision-free in continuous time.

    ``method``: ``scp`` (joint SCP, the seed formulation), ``split`` (SCP with each pair row split
    between the two vehicles), ``hybrid`` (split until collision-free, then joint), ``decoupled``
    (prioritised SCP with group repair), ``refine`` (joint SCP from the decoupled plan),
    ``blocks`` (the decoupled plan refined by the joint SCP on blocks of vehicles),
    ``roundabout`` (hybrid from the roundabout warm start), ``sweep`` (Gauss-Seidel from it),
    ``sweep-scp`` (the joint SCP from the sweeps' plan), or ``auto`` (up to 24 vehicles ``scp``,
    ``sweep-scp`` where a crowd meets at one point; above, ``sweep`` for a crowd, else ``refine``
    up to 64 and ``blocks`` beyond; the others as fallbacks). Whatever the method, the
    result is verified independently (``verify.py``) before it is returned; a failing method
    falls back to the next, never to an unverified plan. Raises ``InfeasibleError`` (exit 3) with a diagnosis
    when the limits make a vehicle's move impossible or no method finds a safe plan. ``workers``:
    how many processes the plan may use (``parallel.Pair``, in the decoupled pass and the blocks;
    default two on two cores); the plan is the same for any number.
    """
    from dataclasses import replace

    from groundstation.planning.feasibility import reachability_problems

    t0 = time.perf_counter()
    settings = replace(settings or SCPSettings(), solver=solver)
    pb = problem_from_mission(mission)
    assignment: IntArray | None = None
    flown = mission
    if mission.assign_goals:
        from groundstation.planning.assignment import assign_goals

        assignment = assign_goals(pb.starts_m, pb.goals_m, pb.scale)
        pb = replace(pb, goals_m=pb.goals_m[assignment])
        flown = replace(
            mission,
            vehicles=tuple(replace(v, goal_m=mission.vehicles[g].goal_m) for v, g in zip(mission.vehicles, assignment)),
        )
    problems = reachability_problems(flown)
    if problems:
        raise InfeasibleError("; ".join(problems))
    errors: list[tuple[str, InfeasibleError]] = []
    crowd, optima = False, None
    shortcut = _safe_own_optima(pb, progress)
    if shortcut is not None:  # the optimum of every method, found without a QP
        plan = _verified_plan(
            mission, method_chain(method, len(mission.vehicles))[0], shortcut, solver, t0, errors, assignment
        )
        if plan is not None:
            return plan
    if method == "auto":
        from groundstation.planning.decoupled import own_trajectories
        from groundstation.planning.warmstart import meets_in_a_crowd

        # computed once (closed form where no box binds): the crowd check, decoupled and sweeps use it
        optima = own_trajectories(pb, settings)
        crowd = meets_in_a_crowd(pb, optima)
    for name in method_chain(method, len(mission.vehicles), crowd):
        try:
            result = _run(name, pb, settings, progress, optima, workers)
        except LimitsInfeasibleError:
            raise  # no method can beat an infeasible limit
        except InfeasibleError as e:
            errors.append((name, e))
            continue
        plan = _verified_plan(mission, name, result, solver, t0, errors, assignment)
        if plan is not None:
            return plan
    name, err = errors[0]
    if len(errors) == 1:
        raise err
    raise InfeasibleError(f"{err} (also tried: " + "; ".join(f"{n}: {e}" for n, e in errors[1:]) + ")")


def _verified_plan(
    mission: Mission,
    name: str,
    result: SCPResult,
    solver: str,
    t0: float,
    errors: list[tuple[str, InfeasibleError]],
    assignment: IntArray | None,
) -> Plan | None:
    """The plan of ``result`` (method ``name``) if it passes the independent verification, else
    None with the failure added to ``errors``: a plan is never handed out unverified."""
    from groundstation.planning.verify import verify_plan

    trajectories = [
        Trajectory.from_accelerations(v.id, v.start_m, result.accelerations_mps2[n], mission.step_s)
        for n, v in enumerate(mission.vehicles)
    ]
    plan = Plan(
        mission,
        trajectories,
        stats={
            "solver": solver,
            "method": name,
            "iterations": result.iterations,
            "converged": result.converged,
            "qp_solves": result.qp_solves,
            "solve_time_s": time.perf_counter() - t0,
            "fallbacks": [f"{n}: {e}" for n, e in errors],
        },
        assignment=None if assignment is None else [int(g) for g in assignment],
    )
    t_verify = time.perf_counter()
    report = verify_plan(plan)
    plan.stats["verify_time_s"] = time.perf_counter() - t_verify
    if not report.ok:
        errors.append((name, InfeasibleError("failed independent verification: " + "; ".join(report.violations[:3]))))
        return None
    plan.stats["min_separation_m"] = report.min_separation_m
    return plan


def _safe_own_optima(pb: PlanningProblem, progress: OnIteration | None) -> SCPResult | None:
    """Step 1 of every method, each vehicle's own optimum, in closed form (``own_optimum.py``):
    the result when no box binds and the own optima keep every separation and obstacle in
    continuous time (the SCP would stop there, at iteration 0), else None."""
    from groundstation.planning.iterate import make_iterate
    from groundstation.planning.own_optimum import own_optima_if_unconstrained

    t0 = time.perf_counter()
    optima = own_optima_if_unconstrained(pb)
    if optima is None:
        return None
    it = make_iterate(pb, *optima)
    if it.max_violation_m > 0.0:
        return None
    elapsed_s = time.perf_counter() - t0
    entry = pass_entry(0, it.effort, 0.0, elapsed_s, eps=0.0, start="closed form")
    if progress is not None:
        progress(entry)
    return SCPResult(it.a, it.p, it.v, [entry], converged=True, solve_time_s=elapsed_s, qp_solves=0)
