"""One uniform entry point for the convex subproblems: ``solve_qp(problem, solver, warm)``.

Every subproblem of the SCP loop is the QP::

    minimise    1/2 x^T P x + q^T x
    subject to  l <= A x <= u

``solver="osqp"`` (the default) calls OSQP directly so that both primal and dual iterates and
the step size ``rho`` carry over from one SCP iteration to the next (qpsolvers' uniform API
warm-starts primals only). ``piqp`` and ``clarabel`` are called directly too (interior point:
qpsolvers' route writes infinite bounds as +-1e20, which an interior-point method cannot live
with). Any other name (``cvxopt``, ``qpsolvers:osqp``, ``qpsolvers:piqp``, ...) goes through
qpsolvers' ``Problem``/``solve_problem`` after splitting the rows into equalities, variable
bounds and one-sided inequalities.

PIQP takes the QP as equalities, two-sided inequalities and variable bounds
(``InteriorPointQP``): derived from ``l <= A x <= u`` by ``interior_point_form``, or made
directly by a builder that knows its rows (``fleet_qp.FleetQP.build_interior_point``, the SCP
loop's QPs), which saves splitting the sparse rows again for every QP.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from groundstation.arrays import BoolArray, FloatArray
from groundstation.errors import InputError


@dataclass
class QPProblem:
    """``min 1/2 x^T P x + q^T x  s.t.  l <= A x <= u`` (P upper-triangular part is used)."""

    P: sp.csc_matrix
    q: FloatArray
    A: sp.csc_matrix
    l: FloatArray  # noqa: E741 (the formulation's l <= A x <= u)
    u: FloatArray


@dataclass
class InteriorPointQP:
    """The same QP as PIQP takes it: ``min 1/2 x^T P x + q^T x`` subject to ``A_eq x = b_eq``,
    ``h_l <= G x <= h_u`` and ``x_l <= x <= x_u``, with ``P_upper`` the upper triangle of ``P``
    (all CSC). ``interior_point_form`` derives it from a ``QPProblem``; a builder that knows which
    rows are which (``fleet_qp.FleetQP.build_interior_point``) makes it directly, without splitting the rows
    again for every QP. Its ``P_upper`` and ``A_eq`` may be shared with the builder's other QPs:
    read them, never write them (PIQP only reads them)."""

    P_upper: sp.csc_matrix
    q: FloatArray
    A_eq: sp.csc_matrix
    b_eq: FloatArray
    G: sp.csc_matrix
    h_l: FloatArray
    h_u: FloatArray
    x_l: FloatArray
    x_u: FloatArray


@dataclass
class QPResult:
    x: FloatArray | None
    y: FloatArray | None  # duals of the rows of A (OSQP sign convention), None if unknown
    status: str  # "solved", "inaccurate", "infeasible", "failed"
    iterations: int
    time_s: float
    rho: float | None = None

    @property
    def ok(self) -> bool:
        return self.status in ("solved", "inaccurate") and self.x is not None

    @property
    def solution(self) -> FloatArray:
        """``x`` of a result that is ``ok`` (or of any result with a primal point)."""
        if self.x is None:
            raise ValueError(f"the QP has no primal point (status {self.status})")
        return self.x


#: Where a QP must be solved accurately (each vehicle's own optimum, the decoupled method's small
#: subproblems, the joint SCP's QPs once 1e-3 or better is asked) and the fleet's solver is OSQP,
#: an interior-point method is used: about 20 iterations to 1e-6 whatever the conditioning, where
#: OSQP's tail is long. The 20-vehicle own-optimum QP: OSQP 0.20 s (900 ADMM iterations), PIQP
#: 0.034 s (11). A 20-vehicle joint QP at 1e-4: OSQP 0.6-1.2 s (800-1,300 iterations, warm), PIQP
#: 0.34-0.41 s (22-25). The 731 subproblem QPs of a 100-vehicle decoupled pass: OSQP (warm) 9.0 s,
#: Clarabel 12.6 s, PIQP 4.0 s, and PIQP's exact solutions let them converge in fewer QPs (530).
#: OSQP keeps the coarse QPs (1e-2, far from collision-free), where its warm start wins.
EXACT_SOLVER = "piqp"


def exact_solver(solver: str) -> str:
    """The solver for QPs that must be solved exactly: ``EXACT_SOLVER`` when ``solver`` is OSQP
    (the default), else the solver asked for."""
    return EXACT_SOLVER if solver == "osqp" else solver


def available_solvers() -> list[str]:
    import qpsolvers

    direct = ("osqp", "piqp", "clarabel")
    return list(direct) + [f"qpsolvers:{s}" if s in direct else s for s in qpsolvers.available_solvers]


def solve_qp(
    problem: QPProblem | InteriorPointQP,
    solver: str = "osqp",
    x0: FloatArray | None = None,
    y0: FloatArray | None = None,
    rho: float | None = None,
    eps: float = 1e-4,
    polish: bool = False,
    max_iter: int = 20000,
    piqp_preconditioner_iter: int = 10,
) -> QPResult:
    """Solve ``problem`` with ``solver``; ``x0``/``y0``/``rho`` warm-start it when the solver can
    (OSQP). ``piqp`` and ``clarabel`` (interior point) are called directly and solve to at least
    1e-6 whatever ``eps`` asks. An ``InteriorPointQP`` is for ``piqp`` only.
    ``piqp_preconditioner_iter``: PIQP's equilibration passes (``SCPSettings``)."""
    if isinstance(problem, InteriorPointQP):
        if solver != "piqp":
            raise ValueError(f"an InteriorPointQP is solved by piqp, not {solver!r}")
        return _solve_piqp(problem, min(eps, 1e-6), piqp_preconditioner_iter)
    if solver == "osqp":
        return _solve_osqp(problem, x0, y0, rho, eps, polish, max_iter)
    if solver == "piqp":
        return _solve_piqp(problem, min(eps, 1e-6), piqp_preconditioner_iter)
    if solver == "clarabel":
        return _solve_clarabel(problem)
    name = solver.split(":", 1)[1] if solver.startswith("qpsolvers:") else solver
    return _solve_qpsolvers(problem, name, x0, eps)


#: Extra OSQP settings (benchmarks and experiments).
OSQP_OVERRIDES: dict[str, Any] = {}


def _solve_osqp(
    pb: QPProblem,
    x0: FloatArray | None,
    y0: FloatArray | None,
    rho: float | None,
    eps: float,
    polish: bool,
    max_iter: int,
) -> QPResult:
    import osqp

    t0 = time.perf_counter()
    settings = dict(
        verbose=False,
        eps_abs=eps,
        eps_rel=eps,
        max_iter=max_iter,
        polishing=polish,
        warm_starting=True,
        adaptive_rho=True,
        check_termination=25,
        eps_prim_inf=1e-6,
        eps_dual_inf=1e-6,
        # a fixed interval: OSQP's default (0) times the setup, so rho updates, and
        # with them the plan, would depend on the machine's load
        adaptive_rho_interval=25,
    )
    settings.update(OSQP_OVERRIDES)
    if rho is not None and np.isfinite(rho) and 1e-6 < rho < 1e6:
        settings["rho"] = float(rho)
    solver = osqp.OSQP()
    try:
        solver.setup(sp.triu(pb.P, format="csc"), pb.q, pb.A, pb.l, pb.u, **settings)
    except TypeError:  # osqp < 1.0 calls it "polish"
        settings["polish"] = settings.pop("polishing")
        solver.setup(sp.triu(pb.P, format="csc"), pb.q, pb.A, pb.l, pb.u, **settings)
    if x0 is not None or y0 is not None:
        solver.warm_start(x=x0, y=y0)
    try:
        res = solver.solve(raise_error=False)
    except TypeError:  # osqp < 1.0 has no raise_error
        res = solver.solve()
    status = str(res.info.status).lower()
    if "inaccurate" in status:
        st = "inaccurate"
    elif "solved" in status:
        st = "solved"
    elif "infeasible" in status:
        st = "infeasible"
    else:
        st = "failed"
    x = None if res.x is None or not np.all(np.isfinite(res.x)) else np.asarray(res.x)
    y = None if res.y is None or not np.all(np.isfinite(res.y)) else np.asarray(res.y)
    if st == "failed" and x is not None and res.info.iter >= max_iter:
        st = "inaccurate"  # ran out of iterations; the caller checks the iterate itself
    rho_est = getattr(res.info, "rho_estimate", None)
    return QPResult(
        x, y, st, int(res.info.iter), time.perf_counter() - t0, float(rho_est) if rho_est is not None else None
    )


def _solve_clarabel(pb: QPProblem) -> QPResult:
    """Clarabel called directly (qpsolvers' route writes infinite bounds as +-1e20, which an
    interior-point method cannot live with): ``l <= A x <= u`` as equality rows (zero cone) and
    one-sided rows ``A x <= u``, ``-A x <= -l`` (non-negative cone). Duals are mapped back to
    OSQP's convention (``P x + q + A^T y = 0``: positive at an upper bound, negative at a lower)."""
    import clarabel

    t0 = time.perf_counter()
    A = sp.csr_matrix(pb.A)
    lo_f, up_f = np.isfinite(pb.l), np.isfinite(pb.u)
    eq = lo_f & up_f & (pb.l == pb.u)
    up, lo = np.nonzero(up_f & ~eq)[0], np.nonzero(lo_f & ~eq)[0]
    eqi = np.nonzero(eq)[0]
    A_cl = sp.vstack([A[eqi], A[up], -A[lo]], format="csc")
    b = np.concatenate([pb.u[eqi], pb.u[up], -pb.l[lo]])
    cones = [clarabel.ZeroConeT(int(eqi.size)), clarabel.NonnegativeConeT(int(up.size + lo.size))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    try:
        sol = clarabel.DefaultSolver(
            sp.triu(pb.P, format="csc"), np.asarray(pb.q, float), A_cl, b, cones, settings
        ).solve()
    except Exception:  # noqa: BLE001 - a solver failure is a failed QP, not a crash
        return QPResult(None, None, "failed", 0, time.perf_counter() - t0)
    status = str(sol.status)
    st = "solved" if status == "Solved" else "inaccurate" if status.startswith("Almost") else "failed"
    x = np.asarray(sol.x, float)
    if st == "failed" or x.size != pb.P.shape[0] or not np.all(np.isfinite(x)):
        return QPResult(None, None, "failed", int(sol.iterations), time.perf_counter() - t0)
    z = np.asarray(sol.z, float)
    y = np.zeros(A.shape[0])
    y[eqi] = z[: eqi.size]
    y[up] += z[eqi.size : eqi.size + up.size]
    y[lo] -= z[eqi.size + up.size :]
    return QPResult(x, y, st, int(sol.iterations), time.perf_counter() - t0)


def _variable_bounds(
    A: sp.csr_matrix,
    l: FloatArray,  # noqa: E741 (the formulation's l <= A x <= u)
    u: FloatArray,
    single: BoolArray,
) -> tuple[FloatArray, FloatArray]:
    """Bounds ``x_l <= x <= x_u`` implied by the rows ``single`` (one entry each) of
    ``l <= A x <= u`` (divided by their coefficient; the tightest where a variable has several)."""
    rows = np.nonzero(single)[0]
    cols = A.indices[A.indptr[rows]]
    coef = A.data[A.indptr[rows]]
    lo, hi = l[rows] / coef, u[rows] / coef
    lo, hi = np.where(coef > 0, lo, hi), np.where(coef > 0, hi, lo)
    x_l, x_u = np.full(A.shape[1], -np.inf), np.full(A.shape[1], np.inf)
    np.maximum.at(x_l, cols, lo)
    np.minimum.at(x_u, cols, hi)
    return x_l, x_u


def interior_point_form(pb: QPProblem) -> InteriorPointQP:
    """``l <= A x <= u`` as PIQP takes it: rows with one entry become variable bounds, rows with
    ``l == u`` equalities, the rest two-sided inequalities, each in their order."""
    A = sp.csr_matrix(pb.A)
    nnz = np.diff(A.indptr)
    x_l, x_u = _variable_bounds(A, pb.l, pb.u, nnz == 1)
    rest = nnz > 1
    eq = rest & (pb.l == pb.u)
    ineq = rest & ~eq
    P_upper = sp.triu(pb.P, format="csc")
    q = np.asarray(pb.q, float)
    return InteriorPointQP(P_upper, q, A[eq].tocsc(), pb.l[eq], A[ineq].tocsc(), pb.l[ineq], pb.u[ineq], x_l, x_u)


def _solve_piqp(problem: QPProblem | InteriorPointQP, eps: float = 1e-6, preconditioner_iter: int = 10) -> QPResult:
    """PIQP (proximal interior point, Schwan et al. 2023): variable bounds and two-sided rows
    natively, about 20 iterations to ``eps`` whatever the conditioning (an interior-point method gains
    nothing from a warm start, so none is taken and no duals are returned); ``preconditioner_iter``:
    its Ruiz equilibration passes (``SCPSettings.piqp_preconditioner_iter``)."""
    import piqp

    t0 = time.perf_counter()
    pb = problem if isinstance(problem, InteriorPointQP) else interior_point_form(problem)
    solver = piqp.SparseSolver()
    solver.settings.verbose = False
    solver.settings.eps_abs = eps
    solver.settings.eps_rel = 0.1 * eps
    solver.settings.preconditioner_iter = preconditioner_iter
    try:
        solver.setup(pb.P_upper, pb.q, A=pb.A_eq, b=pb.b_eq, G=pb.G, h_l=pb.h_l, h_u=pb.h_u, x_l=pb.x_l, x_u=pb.x_u)
        status = str(solver.solve())
    except Exception:  # noqa: BLE001 - a solver failure is a failed QP, not a crash
        return QPResult(None, None, "failed", 0, time.perf_counter() - t0)
    res = solver.result
    x = np.asarray(res.x, float)
    iters = int(res.info.iter)
    if "SOLVED" not in status or not np.all(np.isfinite(x)):
        st = "infeasible" if "INFEASIBLE" in status else "failed"
        return QPResult(None, None, st, iters, time.perf_counter() - t0)
    return QPResult(x, None, "solved", iters, time.perf_counter() - t0)


def split_rows(pb: QPProblem) -> tuple[sp.csc_matrix, FloatArray, sp.csc_matrix, FloatArray, FloatArray, FloatArray]:
    """Split ``l <= A x <= u`` into ``G x <= h``, ``A_eq x = b``, ``lb <= x <= ub`` (qpsolvers form).

    Rows with one unit coefficient become variable bounds, rows with ``l == u`` equalities, the
    rest one-sided inequalities (two-sided rows give two).
    """
    A = sp.csr_matrix(pb.A)
    single = np.diff(A.indptr) == 1
    lb, ub = _variable_bounds(A, pb.l, pb.u, single)
    rest = np.nonzero(~single)[0]
    eq = rest[np.isclose(pb.l[rest], pb.u[rest], rtol=0, atol=0)]
    ineq = np.setdiff1d(rest, eq)
    up = ineq[np.isfinite(pb.u[ineq])]
    lo_rows = ineq[np.isfinite(pb.l[ineq])]
    G = sp.vstack([A[up], -A[lo_rows]], format="csc")
    h = np.concatenate([pb.u[up], -pb.l[lo_rows]])
    return G, h, A[eq].tocsc(), pb.l[eq], lb, ub


def _solve_qpsolvers(pb: QPProblem, name: str, x0: FloatArray | None, eps: float) -> QPResult:
    import qpsolvers

    if name not in qpsolvers.available_solvers:
        raise InputError(
            f"--solver: unknown or unavailable QP solver {name!r}; available: {', '.join(available_solvers())}"
        )
    G, h, Aeq, beq, lb, ub = split_rows(pb)
    problem = qpsolvers.Problem(
        pb.P,
        pb.q,
        G if G.shape[0] else None,
        h if h.size else None,
        Aeq if Aeq.shape[0] else None,
        beq if beq.size else None,
        np.where(np.isfinite(lb), lb, -1e20),
        np.where(np.isfinite(ub), ub, 1e20),
    )
    t0 = time.perf_counter()
    kwargs: dict[str, Any] = {}
    if name == "osqp":
        kwargs = dict(eps_abs=eps, eps_rel=eps)
    try:
        sol = qpsolvers.solve_problem(problem, solver=name, initvals=x0, **kwargs)
    except Exception:  # solver-specific failures: report, don't crash the SCP loop
        return QPResult(None, None, "failed", 0, time.perf_counter() - t0)
    dt = time.perf_counter() - t0
    if sol.x is None or not np.all(np.isfinite(sol.x)):
        return QPResult(None, None, "failed", 0, dt)
    return QPResult(np.asarray(sol.x), None, "solved" if sol.found else "inaccurate", 0, dt)
