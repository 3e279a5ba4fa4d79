"""Decoupled (prioritised) SCP: one vehicle at a time against the fixed plans of the others.

After Chen, Cutler & How (ICRA 2015, incremental SCP): vehicles are planned in priority order;
vehicle ``n`` solves the single-vehicle SCP of ``scp.py`` with the already planned vehicles as
fixed moving obstacles, so each QP has one vehicle's variables (its KKT factorisation is tiny and
its cost does not grow with N). Optional Gauss-Seidel sweeps then re-plan each vehicle against
all the others' current plans, which can only lower its own effort while staying safe.

The result is collision-free in continuous time when every subproblem succeeds; the caller
verifies it independently all the same.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from groundstation.errors import InfeasibleError
from groundstation.planning.scp import (FleetQP, Iterate, PlanningProblem, SCPResult, SCPSettings,
                                        SegmentRows, _reintegrate, diagnose_limits, solve_scp)
from groundstation.planning.dynamics import Layout
from groundstation.planning.qp import solve_qp


def own_optima(pb: PlanningProblem, settings: SCPSettings) -> np.ndarray:
    """Each vehicle's minimum-effort trajectory ignoring the others: (N, K, 3) accelerations."""
    fq = FleetQP(replace(pb, others=(), other_ids=()))
    N, K = pb.num_vehicles, pb.num_steps
    zero = Iterate(np.zeros((N, K + 1, 3)), np.zeros((N, K + 1, 3)), np.zeros((N, K, 3)), 0.0, 0.0, 0.0, ())
    qp, _, _ = fq.build(SegmentRows.empty(), zero, np.inf, 0.0)
    res = solve_qp(qp, settings.solver, eps=1e-6, polish=True)
    if not res.ok:
        raise InfeasibleError(diagnose_limits(pb, settings))
    return _reintegrate(pb, Layout(N, K, pb.step_s).unpack(res.x)[2])[2]


def priority_order(pb: PlanningProblem) -> np.ndarray:
    """Longest moves first (deviating them costs most); ties by mission order."""
    dist = np.linalg.norm(pb.goals_m - pb.starts_m, axis=1)
    return np.lexsort((np.arange(pb.num_vehicles), -np.round(dist, 9)))


def _single(pb: PlanningProblem, n: int, others: list[int], a: np.ndarray, p, v) -> PlanningProblem:
    idx = np.asarray(others, dtype=int)
    fixed = (p[idx], v[idx], a[idx]) if idx.size else ()
    return replace(pb, starts_m=pb.starts_m[n:n + 1], goals_m=pb.goals_m[n:n + 1],
                   ids=(pb.ids[n],) if pb.ids else (), others=fixed,
                   other_ids=tuple(pb.ids[j] for j in idx) if pb.ids else ())


def solve_decoupled(pb: PlanningProblem, settings: SCPSettings = SCPSettings(), progress=None,
                    sweeps: int = 0, order: np.ndarray | None = None) -> SCPResult:
    """Prioritised SCP, then ``sweeps`` Gauss-Seidel passes; raises InfeasibleError naming the
    vehicle whose subproblem found no safe plan."""
    t0 = time.perf_counter()
    a = own_optima(pb, settings)
    p, v, a = _reintegrate(pb, a)
    order = priority_order(pb) if order is None else order
    history = []
    qp_solves = 1
    planned: list[int] = []
    passes = [("priority", order)] + [("sweep", order)] * sweeps
    for label, seq in passes:
        for n in seq:
            others = planned if label == "priority" else [j for j in range(pb.num_vehicles) if j != n]
            sub = _single(pb, n, others, a, p, v)
            res = solve_scp(sub, settings, initial_a=a[n:n + 1])
            qp_solves += res.qp_solves
            if label == "priority" or res.accelerations_mps2 is not None:
                a[n], p[n], v[n] = res.accelerations_mps2[0], res.positions_m[0], res.velocities_mps[0]
            if label == "priority":
                planned.append(int(n))
        effort = float(np.sum(a * a) * pb.step_s)
        entry = dict(iteration=len(history), objective=effort, max_violation_m=0.0, trust_region_m=None,
                     time_s=time.perf_counter() - t0, accepted=True, rows=0, qp_iterations=0,
                     eps=None, stage=label)
        history.append(entry)
        if progress is not None:
            progress(entry)
    return SCPResult(a, p, v, history, converged=True, solve_time_s=time.perf_counter() - t0,
                     qp_solves=qp_solves)
