"""The planning problem, the SCP loop's settings and its result (seed report section 3).

For vehicles ``i = 1..N`` and samples ``k = 0..K`` (step ``h``, ``t_k = k h``)::

    minimise    h sum_i sum_k ||a_i[k]||^2                                   (effort, eq. 8)
    subject to  double-integrator dynamics, rest-to-rest boundary conditions  (eqs. 1-2, 9-16)
                per-axis boxes on p, v, a and jerk                            (eqs. 19-26)
                ||E (p_i(t) - p_j(t))|| >= R   for all t in [0, T], i < j      (collision, eq. 27)
                obstacle clearances, and clearance R from the fixed vehicles ``others``

with ``E = diag(1, 1, 1/s)`` (``s`` = ``vertical_scale``). ``PlanningProblem`` holds exactly
that as arrays (``planner.problem_from_mission`` builds it from a mission); ``SCPSettings`` tunes
the loop that solves it (``scp.py``; docs/planner.md, "The loop"); ``SCPResult`` is what the loop
and the other methods (``decoupled.py``, ``blocks.py``) return.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeAlias

from groundstation.arrays import FloatArray
from groundstation.planning import collisions as col

#: One progress entry of a planning method: ``iteration``, ``objective``, ``max_violation_m``,
#: ``trust_region_m``, ``time_s``, ... (``scp.solve_scp``; JSON-like, it goes into the plan file).
IterationEntry: TypeAlias = dict[str, Any]
#: Called with each entry as it is made.
OnIteration: TypeAlias = Callable[[IterationEntry], None]


def pass_entry(
    iteration: int, objective: float, max_violation_m: float, time_s: float, eps: float | None = None, **extra: Any
) -> IterationEntry:
    """The progress entry of a step that is not one of the SCP loop's trust-region iterations (a
    method's pass, a closed form): accepted, no trust region, no rows or QP iterations of its own;
    ``extra`` says what the step was (``stage``, counts)."""
    return dict(
        iteration=iteration,
        objective=objective,
        max_violation_m=max_violation_m,
        trust_region_m=None,
        time_s=time_s,
        accepted=True,
        rows=0,
        qp_iterations=0,
        eps=eps,
        **extra,
    )


@dataclass(frozen=True)
class SCPSettings:
    """Tuning of the SCP loop. Defaults follow the seed report (Algorithm 1) where it gives them."""

    solver: str = "osqp"
    max_iterations: int = 60
    epsilon: float = 1e-3  # relative change of the effort that counts as converged
    alpha: float = 0.1  # Algorithm 1: accept when actual >= alpha * predicted decrease
    beta_success: float = 1.1  # Algorithm 1: grow rho on success
    beta_failure: float = 0.5  # Algorithm 1: shrink rho on failure
    trust_region_m: float | None = None  # initial rho; default max(2 R, 1 m)
    min_trust_region_m: float = 1e-4
    penalty_weight: float = 10.0  # w, raised only while slack is paid
    penalty_max: float = 1e3
    separation_buffer_m: float | None = None  # default 1e-3 R: margin for solver tolerance
    #: rows for pair-steps closer than R + factor * min(rho, R): tied to the trust region while
    #: it is small, but never wider than R (a loose margin in a dense fleet cost 10x).
    prune_margin_factor: float = 0.2
    #: working set of pair rows: of the pair-steps within the pruning margin, only those within
    #: R + ``working_set_factor * R`` at the iterate, or whose row was within that of binding at
    #: the last accepted QP solution, get rows; the add-back rounds supply the rest. Fewer
    #: coupling rows make a smaller KKT factor: a 20-vehicle joint QP took PIQP 0.05-0.08 s
    #: instead of 0.4-0.6 s (docs/planner.md, "The loop", step 2). None: every pair-step within the
    #: pruning margin gets rows (the behaviour before the working set).
    working_set_factor: float | None = 0.01
    #: re-solves when the QP's solution brings pair-steps without rows within R (with the working
    #: set this is how the rows a QP needs arrive, so it is allowed several; without it one round
    #: took 13 % less time than four on the 20-vehicle transitions)
    max_add_back_rounds: int = 8
    #: acceleration rows only where the iterate's |a| is at least this fraction of the bound (in
    #: PIQP's solves), the others added whenever a solution exceeds them; None: all rows
    #: (docs/planner.md, "QP solver")
    acceleration_working_set: float | None = 0.5
    #: while the worst violation exceeds this fraction of R, QPs are solved to 1e-2 only
    coarse_violation_fraction: float = 0.25
    #: OSQP tolerance (eps_abs = eps_rel) of the QPs: coarse while far from feasible, then
    #: ``qp_eps`` while the effort still changes by more than 1 % per iteration, then final (and
    #: final while the worst violation is below 1 % of R)
    qp_eps_coarse: float = 1e-2
    qp_eps: float = 1e-3
    qp_eps_final: float = 1e-4
    #: give up when the worst violation (above R/100) has not fallen by 5 % for this many
    #: iterations (None: never; the decoupled subproblems use it: a boxed-in vehicle plateaus, and
    #: the repair, not more iterations, is what helps)
    stall_iterations: int | None = None
    #: "joint": pair rows couple both vehicles (one QP whose KKT factor fills in with the number
    #: of interacting pairs); "split": each pair row is split into two one-vehicle rows that
    #: each take half of the required separation change (block-diagonal QP, cost linear in N);
    #: "hybrid": split while the iterate still collides, joint once it is collision-free.
    coupling: str = "joint"
    #: Starting trajectory where many straight paths meet: "roundabout" (warmstart.py) or "none".
    warm_start: str = "none"
    #: Joint SCP from colliding own optima (no fixed vehicles), where ``coarse.worth_a_coarse_start``
    #: (at least ``coarse_min_vehicles``, at least ``coarse_min_conflicts`` conflicting pairs per
    #: vehicle, no crowd): plan first on a grid of this fraction of the steps (at most 1/2) and
    #: start from that plan, resampled (coarse.py; None: never). On the 20-vehicle transitions a
    #: third of the steps took 0.73x the time of the own-optimum start (median ratio over 50
    #: instances, same effort on average); at 8 vehicles it cost 1.3x (docs/planner.md, "Coarse start").
    coarse_fraction: float | None = 0.34
    coarse_min_vehicles: int = 10
    coarse_min_conflicts: float = 1.0
    #: trust region (times R) of the fine SCP from the coarse start: it only polishes, and the
    #: pruning margin, tied to rho, keeps its first QP small
    coarse_trust_region_factor: float = 0.15
    #: ... and it grows by this factor (not ``beta_success``) after an accepted step that reached
    #: it: where the coarse plan is far from the fine optimum (antipodal swaps) the small trust
    #: region would otherwise make every step short
    coarse_trust_region_growth: float = 2.0
    #: PIQP's Ruiz equilibration passes (its default 10); the sweeps' re-plans take none
    #: (``sweeps.SWEEP_PIQP_PRECONDITIONER_ITER``, which says why; docs/planner.md, "QP solver")
    piqp_preconditioner_iter: int = 10


#: A fleet's trajectories ``(p, v, a)``: positions (N, K+1, 3), velocities (N, K+1, 3) and the
#: interval accelerations (N, K, 3), each the exact integral of the next.
FleetTrajectories: TypeAlias = tuple[FloatArray, FloatArray, FloatArray]
#: The fixed vehicles' trajectories ``(p, v, a)`` (a ``FleetTrajectories`` of M vehicles), or ``()``.
FixedPlans: TypeAlias = tuple[FloatArray, ...]


@dataclass(frozen=True)
class PlanningProblem:
    """The mission as arrays: everything the numerics need, nothing they don't."""

    starts_m: FloatArray  # (N, 3)
    goals_m: FloatArray  # (N, 3)
    step_s: float
    num_steps: int
    radius_m: float
    vertical_scale: float
    position_min_m: FloatArray
    position_max_m: FloatArray
    velocity_max_mps: FloatArray
    acceleration_max_mps2: FloatArray
    jerk_max_mps3: FloatArray
    spheres: tuple[tuple[FloatArray, float], ...] = ()  # ((center (3,), radius), ...)
    cylinders: tuple[tuple[FloatArray, float, float, float], ...] = ()  # ((center_xy (2,), radius, z_min, z_max), ...)
    ids: tuple[str, ...] = ()
    #: Vehicles whose trajectories are fixed (decoupled planning): (p, v, a) arrays of shape
    #: (M, K+1, 3), (M, K+1, 3), (M, K, 3), and their ids; the planned vehicles must avoid them.
    others: FixedPlans = ()
    other_ids: tuple[str, ...] = ()
    #: ``collisions.segment_motion_bound`` of the fixed vehicles, (M, K), if the caller computed it
    #: once for the subproblem (the fixed trajectories do not change within it).
    others_motion: FloatArray | None = None

    @property
    def num_vehicles(self) -> int:
        return int(self.starts_m.shape[0])

    @property
    def scale(self) -> FloatArray:
        return col.metric_scale(self.vertical_scale)


@dataclass
class SCPResult:
    accelerations_mps2: FloatArray  # (N, K, 3), exact w.r.t. the end conditions
    positions_m: FloatArray  # (N, K+1, 3)
    velocities_mps: FloatArray  # (N, K+1, 3)
    iterations: list[IterationEntry] = field(default_factory=list)
    converged: bool = True
    solve_time_s: float = 0.0
    qp_solves: int = 0
