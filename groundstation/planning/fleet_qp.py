"""The QP of one SCP iteration: the fleet's static rows, built once, and the separation rows.

Variables (``dynamics.Layout``): every position and velocity, ``x = (p, v)``, then one slack
``s >= 0`` per soft segment. The QP (``qp.QPProblem``, ``l <= A x <= u``)::

    minimise    x^T P x / 2 + w sum s                  (P: the effort h sum ||a||^2, eq. 8)
    subject to  dynamics rows = 0                       (eqs. 1-2, ``dynamics.dynamics_rows``)
                bounds on p and v                       (boundary conditions, boxes; eqs. 9-22)
                -a_max <= acceleration rows <= a_max    (eqs. 23-24)
                -h j_max <= jerk rows <= h j_max        (eq. 25; left out where the box implies them)
                |p - p_q| <= rho on interior positions  (trust region, in the position bounds)
                g . (b_m^i - b_m^j) + s >= rhs          (separation rows, eq. 28; ``rows.py``)

Only segments the iterate itself violates get a slack (soft rows); every other row is hard, and
the iterate satisfies all of them and lies in the trust region, so no QP is infeasible
(docs/planner.md, "The loop", step 3). ``WarmDuals`` carries OSQP's duals from one QP to the
next with other separation rows, mapped by row key and control point.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
import scipy.sparse as sp

from groundstation.arrays import BoolArray, FloatArray, IntArray
from groundstation.planning.dynamics import (
    ROW_SCALE,
    Layout,
    acceleration_bounds,
    acceleration_rows,
    dynamics_rows,
    effort_hessian,
    jerk_bounds,
    jerk_limit_can_bind,
    jerk_rows,
    state_bounds,
    velocity_limit_can_bind,
)
from groundstation.planning.iterate import Iterate
from groundstation.planning.problem import PlanningProblem
from groundstation.planning.qp import InteriorPointQP, QPProblem, interior_point_form
from groundstation.planning.rows import SegmentRows, row_margins

#: A sparse matrix as COO triplets ``(row, col, value)``.
Triplets: TypeAlias = tuple[IntArray, IntArray, FloatArray]


@functools.lru_cache(maxsize=8)
def _static_structure(
    num_vehicles: int, num_steps: int, step_s: float, with_jerk: bool
) -> tuple[int, sp.csc_matrix, Triplets, IntArray]:
    """What ``FleetQP`` needs that depends on the sizes alone, built once per size (the decoupled
    method builds a one-vehicle QP for every vehicle and sweep): the number of static rows and
    those rows as COO triplets (jerk rows only ``with_jerk``), the effort Hessian and the indices
    of the positions under the trust region (interior steps k = 2..K-1). Read-only: they are
    shared."""
    L = Layout(num_vehicles, num_steps, step_s)
    blocks = [dynamics_rows(L), sp.identity(L.n_state, format="csr"), acceleration_rows(L)]
    coo = sp.vstack(blocks + [jerk_rows(L)] if with_jerk else blocks, format="coo")
    P = sp.csc_matrix(effort_hessian(L))
    static_coo = (coo.row.astype(np.int64), coo.col.astype(np.int64), coo.data.copy())
    kk = np.broadcast_to(np.arange(num_steps + 1)[None, :, None], (num_vehicles, num_steps + 1, 3)).ravel()
    trust_idx = np.nonzero((kk >= 2) & (kk <= num_steps - 1))[0]
    for arr in (P.data, P.indices, P.indptr, trust_idx, *static_coo):
        arr.flags.writeable = False
    return coo.shape[0], P, static_coo, trust_idx


@functools.lru_cache(maxsize=8)
def _interior_point_structure(
    num_vehicles: int, num_steps: int, step_s: float, with_jerk: bool
) -> tuple[sp.csc_matrix, sp.csc_matrix, Triplets]:
    """``_static_structure`` as ``InteriorPointQP`` takes it, built once per size: the upper
    triangle of the effort Hessian, the dynamics rows (the equalities) and the acceleration and
    jerk rows as COO triplets numbered from 0 (the static inequalities; the state bound rows are
    variable bounds). Read-only: shared."""
    L = Layout(num_vehicles, num_steps, step_s)
    _, P, (sr, sc, sv), _ = _static_structure(num_vehicles, num_steps, step_s, with_jerk)
    n_dyn = num_vehicles * num_steps * 3
    dyn = sr < n_dyn
    A_dyn = sp.csc_matrix((sv[dyn], (sr[dyn], sc[dyn])), shape=(n_dyn, L.n_state))
    ineq = sr >= n_dyn + L.n_state
    ineq_coo = (sr[ineq] - (n_dyn + L.n_state), sc[ineq].copy(), sv[ineq].copy())
    P_upper = sp.triu(P, format="csc")
    for arr in (P_upper.data, P_upper.indices, P_upper.indptr, A_dyn.data, A_dyn.indices, A_dyn.indptr, *ineq_coo):
        arr.flags.writeable = False
    return P_upper, A_dyn, ineq_coo


def _select_rows_coo(r: IntArray, c: IntArray, v: FloatArray, rows: BoolArray) -> Triplets:
    """The triplets of the rows ``rows`` (a mask over the rows), renumbered in order from 0."""
    renumber = np.cumsum(rows) - 1
    entry = rows[r]
    return renumber[r[entry]], c[entry], v[entry]


def _select_rows(r: IntArray, c: IntArray, v: FloatArray, rows: BoolArray, num_columns: int) -> sp.csc_matrix:
    """``_select_rows_coo`` as a CSC matrix of ``num_columns`` columns."""
    sr, sc, sv = _select_rows_coo(r, c, v, rows)
    return sp.csc_matrix((sv, (sr, sc)), shape=(int(np.count_nonzero(rows)), num_columns))


def _csc_matrix(r: IntArray, c: IntArray, v: FloatArray, shape: tuple[int, int]) -> sp.csc_matrix:
    """``sp.csc_matrix((v, (r, c)), shape=shape)`` for triplets that never share a place: the same
    matrix (column by column, rows ascending), sorted here in one ``argsort`` instead of through
    scipy's COO matrix, whose checks cost more than the sort for a one-vehicle QP's few hundred
    entries: 41 against 96 us at 700, even at 20,000, 4.8 against 4.1 ms at 100,000, where the
    solve takes far longer than either (docs/performance.md, "Seventh pass")."""
    order = np.argsort(c * shape[0] + r)  # unique keys: column-major, rows ascending
    indptr = np.zeros(shape[1] + 1, dtype=np.int32)  # int32, as scipy stores a small matrix's
    np.cumsum(np.bincount(c, minlength=shape[1]), out=indptr[1:])
    return sp.csc_matrix((v[order], r[order].astype(np.int32), indptr), shape=shape)


def _with_empty_columns(M: sp.csc_matrix, count: int, square: bool = False) -> sp.csc_matrix:
    """``M`` (CSC) with ``count`` empty columns appended (the slacks' columns), and as many empty
    rows if ``square`` (a Hessian: the slacks have no quadratic term). New arrays: ``M`` may be
    a shared read-only one, and PIQP refuses read-only arrays (its setup fails)."""
    indptr = np.concatenate([M.indptr, np.full(count, M.indptr[-1])])
    rows = M.shape[0] + (count if square else 0)
    return sp.csc_matrix((M.data.copy(), M.indices.copy(), indptr), shape=(rows, M.shape[1] + count))


@dataclass
class InteriorPointStatic:
    """The static pieces of ``FleetQP.build_interior_point``: P's upper triangle, the equalities
    (the dynamics rows, then the static inequality rows whose bounds are equal: a zero
    acceleration bound) and their right-hand side, the other static inequality rows as triplets
    numbered from 0 and which of the static inequality rows those are; and, per number of slacks
    ``M``, P and the equalities with ``M`` empty slack columns (``with_slacks``)."""

    P_upper: sp.csc_matrix
    A_eq: sp.csc_matrix
    b_eq: FloatArray
    inequality_coo: Triplets
    inequality: BoolArray
    _with_slacks: dict[int, tuple[sp.csc_matrix, sp.csc_matrix]] = field(default_factory=dict, repr=False)

    @classmethod
    def make(
        cls, sizes: tuple[int, int, float, bool], equal: BoolArray, equal_bounds: FloatArray
    ) -> InteriorPointStatic:
        """From ``_interior_point_structure(*sizes)``, ``equal`` flagging the static inequality
        rows whose two bounds are equal (``equal_bounds``)."""
        num_vehicles, num_steps, _, _ = sizes
        P_upper, A_dyn, (ir, ic, iv) = _interior_point_structure(*sizes)
        n_dyn, n_state = num_vehicles * num_steps * 3, A_dyn.shape[1]
        A_eq = A_dyn
        if equal.any():
            A_eq = sp.vstack([A_dyn, _select_rows(ir, ic, iv, equal, n_state)], format="csc")
        b_eq = np.concatenate([np.zeros(n_dyn), equal_bounds])
        return cls(P_upper, A_eq, b_eq, _select_rows_coo(ir, ic, iv, ~equal), ~equal)

    def with_slacks(self, num_slacks: int) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        """P's upper triangle and the equalities with ``num_slacks`` empty columns appended, made
        once per count and shared by every QP with as many slacks (PIQP reads its matrices and
        never writes them; they are writable because it refuses read-only ones)."""
        if num_slacks not in self._with_slacks:
            self._with_slacks[num_slacks] = (
                _with_empty_columns(self.P_upper, num_slacks, square=True),
                _with_empty_columns(self.A_eq, num_slacks),
            )
        return self._with_slacks[num_slacks]


@functools.lru_cache(maxsize=8)
def _shared_interior_point_static(
    sizes: tuple[int, int, float, bool], equal: bytes, equal_bounds: bytes
) -> InteriorPointStatic:
    """``InteriorPointStatic.make`` once per sizes and equal static bounds (the mask and the
    bounds as bytes, to be hashable): shared by every ``FleetQP`` that has them."""
    return InteriorPointStatic.make(sizes, np.frombuffer(equal, dtype=bool), np.frombuffer(equal_bounds))


@dataclass
class _Pieces:
    """One iteration's QP before assembly: the soft segments and the slack the iterate needs
    there, the separation rows (COO triplets, ``nrow`` rows, lower bounds ``rhs``), the static
    rows' bounds with the trust region applied, which static rows are kept, the slack count."""

    soft: BoolArray
    need: FloatArray
    separation: Triplets
    nrow: int
    rhs: FloatArray
    l: FloatArray  # noqa: E741 (the formulation's l <= A x <= u)
    u: FloatArray
    keep: BoolArray | None
    num_slacks: int


class FleetQP:
    """Static QP pieces built once (dynamics, bounds, jerk) plus per-iteration separation rows.

    Row order: dynamics equalities, one bound row per state variable, acceleration rows, jerk
    rows (``dynamics.py``; none where ``jerk_limit_can_bind`` says the box implies them), then per
    iteration the separation rows followed by one bound row per slack. Slack variables follow
    the state variables.
    """

    def __init__(self, pb: PlanningProblem) -> None:
        self.pb = pb
        self.layout = Layout(pb.num_vehicles, pb.num_steps, pb.step_s)
        L = self.layout
        with_jerk = jerk_limit_can_bind(pb.step_s, pb.acceleration_max_mps2, pb.jerk_max_mps3)
        self.n_static, self.P, self._static_coo, self.trust_idx = _static_structure(
            pb.num_vehicles, pb.num_steps, pb.step_s, with_jerk
        )
        self._sizes = (pb.num_vehicles, pb.num_steps, pb.step_s, with_jerk)
        self._interior_point: InteriorPointStatic | None = None
        self.n_dyn = pb.num_vehicles * pb.num_steps * 3
        vmax = np.where(
            velocity_limit_can_bind(pb.num_steps, pb.step_s, pb.acceleration_max_mps2, pb.velocity_max_mps),
            pb.velocity_max_mps,
            np.inf,
        )
        self.lower, self.upper = state_bounds(L, pb.starts_m, pb.goals_m, pb.position_min_m, pb.position_max_m, vmax)
        ab = acceleration_bounds(L, pb.acceleration_max_mps2, pb.jerk_max_mps3)
        jb = jerk_bounds(L, pb.jerk_max_mps3) if with_jerk else np.zeros(0)
        self.static_l = np.concatenate([np.zeros(self.n_dyn), self.lower, -ab, -jb])
        self.static_u = np.concatenate([np.zeros(self.n_dyn), self.upper, ab, jb])
        self.acceleration_bound = ab  # in acceleration_rows order (times ROW_SCALE)
        #: where the acceleration rows sit among the static rows
        self.acceleration_slice = slice(self.n_dyn + L.n_state, self.n_dyn + L.n_state + ab.size)

    def acceleration_values(self, a: FloatArray) -> FloatArray:
        """``|a|`` in ``acceleration_rows`` order and scale (to compare with the bounds)."""
        return np.abs(np.asarray(a)).ravel() * ROW_SCALE

    def static_row_mask(self, acceleration_rows: BoolArray | None) -> BoolArray | None:
        """Which static rows a QP carries: all, or (``acceleration_rows``, one flag per row in
        ``acceleration_rows`` order) only those acceleration rows."""
        if acceleration_rows is None:
            return None
        keep = np.ones(self.n_static, dtype=bool)
        keep[self.acceleration_slice] = acceleration_rows
        return keep

    def _rows_matrix(self, rows: SegmentRows, slot: IntArray) -> tuple[Triplets, int, FloatArray]:
        """The separation rows as COO triplets ``(row, col, value)`` (rows numbered from 0) and
        their lower bounds; ``slot[c]`` is the slack index of segment ``c`` or -1 for a hard row
        (no slack); slack columns follow the state columns. Row ``g . (b_m^i - b_m^j) + s >= rhs``
        has ``+-g`` on the positions ``p_k`` (``m = 0``) or ``p_k+1`` (``m = 2``) of both vehicles,
        and for ``b_1 = p_k + h/2 v_k`` also ``+-h/2 g`` on their velocities ``v_k``."""
        L, h = self.layout, self.pb.step_s
        axes = np.arange(3)
        # one row per (control point m, segment), m-major: the rows of m = 0, then 1, then 2
        m, seg = np.nonzero(rows.mask.T)
        nrow = seg.size
        row = np.arange(nrow)
        k, g = rows.k[seg], rows.g[seg]
        r_idx, c_idx, vals = [], [], []
        for who, sign in ((rows.i[seg], 1.0), (rows.j[seg], -1.0)):
            valid = who >= 0
            if not valid.any():
                continue
            w, coef = who[valid][:, None], sign * g[valid]
            kv, mv, rv = k[valid][:, None], m[valid], row[valid]
            r_idx.append(np.repeat(rv, 3))
            c_idx.append(L.p(w, kv + (mv == 2)[:, None], axes).ravel())
            vals.append(coef.ravel())
            mid = mv == 1  # b_1 = p_k + h/2 v_k: the velocity's terms too
            r_idx.append(np.repeat(rv[mid], 3))
            c_idx.append(L.v(w[mid], kv[mid], axes).ravel())
            vals.append((0.5 * h * coef[mid]).ravel())
        slack_of_row = slot[seg]
        soft_rows = np.nonzero(slack_of_row >= 0)[0]
        r_idx.append(soft_rows)
        c_idx.append(L.n_state + slack_of_row[soft_rows])
        vals.append(np.ones(soft_rows.size))
        return (
            (np.concatenate(r_idx).astype(np.int64), np.concatenate(c_idx).astype(np.int64), np.concatenate(vals)),
            nrow,
            rows.rhs[seg, m],
        )

    def _pieces(self, rows: SegmentRows, it: Iterate, rho_m: float, acceleration_rows: BoolArray | None) -> _Pieces:
        """What both forms of this iteration's QP are made of (``build``, ``build_interior_point``)."""
        need = self.slack_guess(rows, it)
        soft = need > 1e-9
        M = int(soft.sum())
        slot = np.full(len(rows), -1)
        slot[soft] = np.arange(M)
        separation, nrow, rhs = self._rows_matrix(rows, slot)
        l = self.static_l.copy()  # noqa: E741 (the formulation's l <= A x <= u)
        u = self.static_u.copy()
        pref = it.p.ravel()
        off = self.n_dyn
        ti = self.trust_idx
        l[off + ti] = np.maximum(self.lower[ti], np.minimum(pref[ti] - rho_m, self.upper[ti]))
        u[off + ti] = np.minimum(self.upper[ti], np.maximum(pref[ti] + rho_m, self.lower[ti]))
        return _Pieces(soft, need[soft], separation, nrow, rhs, l, u, self.static_row_mask(acceleration_rows), M)

    def build(
        self, rows: SegmentRows, it: Iterate, rho_m: float, weight: float, acceleration_rows: BoolArray | None = None
    ) -> tuple[QPProblem, BoolArray, FloatArray]:
        """Assemble ``l <= A x <= u`` for this iteration (with only the flagged acceleration rows
        if ``acceleration_rows`` is given: the working set of the acceleration box).

        Only segments the iterate itself violates get a slack (soft rows); the others are hard
        rows, which the iterate satisfies, so the QP stays feasible (the iterate is a feasible
        point) while OSQP has fewer slack duals to converge. Returns the QP, the soft mask and
        the slack the iterate needs.
        """
        L = self.layout
        pc = self._pieces(rows, it, rho_m, acceleration_rows)
        (br, bc, bv), M = pc.separation, pc.num_slacks
        sr, sc, sv = self._static_coo
        l, u, n_static = pc.l, pc.u, self.n_static  # noqa: E741
        if pc.keep is not None:
            sr, sc, sv = _select_rows_coo(sr, sc, sv, pc.keep)
            l, u, n_static = l[pc.keep], u[pc.keep], int(pc.keep.sum())  # noqa: E741
        slack_rows = n_static + pc.nrow + np.arange(M)
        A = sp.csc_matrix(
            (
                np.concatenate([sv, bv, np.ones(M)]),
                (np.concatenate([sr, n_static + br, slack_rows]), np.concatenate([sc, bc, L.n_state + np.arange(M)])),
            ),
            shape=(n_static + pc.nrow + M, L.n_state + M),
        )
        l = np.concatenate([l, pc.rhs, np.zeros(M)])  # noqa: E741
        u = np.concatenate([u, np.full(pc.rhs.size, np.inf), np.full(M, np.inf)])
        q = np.concatenate([np.zeros(L.n_state), np.full(M, weight)])
        # slacks: no quadratic term (empty columns appended to P)
        return QPProblem(_with_empty_columns(self.P, M, square=True), q, A, l, u), pc.soft, pc.need

    def build_interior_point(
        self, rows: SegmentRows, it: Iterate, rho_m: float, weight: float, acceleration_rows: BoolArray | None = None
    ) -> tuple[InteriorPointQP, BoolArray, FloatArray]:
        """``build``'s QP as PIQP takes it (``qp.InteriorPointQP``), made from the static pieces'
        known kinds: the dynamics rows are the equalities, the state bound rows (trust region
        applied) and the slacks' ``s >= 0`` the variable bounds, the acceleration, jerk and
        separation rows the inequalities, in that order. It is the QP ``qp.interior_point_form``
        derives from ``build``'s, row for row, without splitting the sparse rows again for every
        QP (docs/performance.md, "Second pass")."""
        L = self.layout
        pc = self._pieces(rows, it, rho_m, acceleration_rows)
        (br, bc, bv), M = pc.separation, pc.num_slacks
        static = self._interior_point_static()
        (ir, ic, iv), inequality = static.inequality_coo, static.inequality
        first = self.n_dyn + L.n_state  # the first static inequality row among the static rows
        il, iu = pc.l[first:][inequality], pc.u[first:][inequality]
        if pc.keep is not None:
            if not pc.keep[first:][~inequality].all():  # an equality left out: split the rows form
                rows_form, _, _ = self.build(rows, it, rho_m, weight, acceleration_rows)
                return interior_point_form(rows_form), pc.soft, pc.need
            kept = pc.keep[first:][inequality]
            ir, ic, iv = _select_rows_coo(ir, ic, iv, kept)
            il, iu = il[kept], iu[kept]
        n_ineq = il.size
        G = _csc_matrix(
            np.concatenate([ir, n_ineq + br]),
            np.concatenate([ic, bc]),
            np.concatenate([iv, bv]),
            (n_ineq + pc.nrow, L.n_state + M),
        )
        state = slice(self.n_dyn, first)
        P_slacks, A_eq_slacks = static.with_slacks(M)
        qp = InteriorPointQP(
            P_slacks,
            np.concatenate([np.zeros(L.n_state), np.full(M, weight)]),
            A_eq_slacks,
            static.b_eq.copy(),
            G,
            np.concatenate([il, pc.rhs]),
            np.concatenate([iu, np.full(pc.rhs.size, np.inf)]),
            np.concatenate([pc.l[state], np.zeros(M)]),
            np.concatenate([pc.u[state], np.full(M, np.inf)]),
        )
        return qp, pc.soft, pc.need

    def _interior_point_static(self) -> InteriorPointStatic:
        """The static pieces of ``build_interior_point`` (``InteriorPointStatic``), shared by every
        ``FleetQP`` of the same sizes whose static inequality rows have the same equal bounds (the
        one-vehicle subproblems of the decoupled pass and the sweeps: one per vehicle and sweep)."""
        if self._interior_point is None:
            first = self.n_dyn + self.layout.n_state
            il, iu = self.static_l[first:], self.static_u[first:]
            equal = il == iu
            self._interior_point = _shared_interior_point_static(self._sizes, equal.tobytes(), il[equal].tobytes())
        return self._interior_point

    def slack_guess(self, rows: SegmentRows, it: Iterate) -> FloatArray:
        """Slack needed by the iterate itself: ``max_m (rhs - g . b_m)^+`` per segment."""
        return np.maximum(-row_margins(rows, it, self.pb.step_s), 0.0)


@dataclass
class WarmDuals:
    """OSQP's duals of a solved QP, keyed so that a QP with other separation rows can start from
    them (mapped by pair, step and control point; the static rows keep their positions)."""

    static: FloatArray
    keys: IntArray  # sorted keys of the QP's separation rows
    by_point: tuple[FloatArray, ...]  # per control point m: duals per key (0 where the key has no row m)
    soft_keys: IntArray
    slack: FloatArray

    @classmethod
    def of(cls, y: FloatArray, rows: SegmentRows, soft: BoolArray, n_static: int) -> WarmDuals:
        by_point, off = [], n_static
        for m in range(3):
            on = rows.mask[:, m]
            per_key = np.zeros(rows.keys.size)
            per_key[on] = y[off : off + int(on.sum())]
            off += int(on.sum())
            by_point.append(per_key)
        return cls(y[:n_static], rows.keys, tuple(by_point), rows.keys[soft], y[off:])

    def for_rows(self, rows: SegmentRows, soft: BoolArray) -> FloatArray:
        """The dual warm start of a QP with ``rows`` (0 for rows these duals did not have)."""
        sep = [_lookup(self.keys, self.by_point[m], rows.keys[rows.mask[:, m]]) for m in range(3)]
        return np.concatenate([self.static, *sep, _lookup(self.soft_keys, self.slack, rows.keys[soft])])


def _lookup(old_keys: IntArray, old_vals: FloatArray, new_keys: IntArray, default: float = 0.0) -> FloatArray:
    """Values of ``old_vals`` (indexed by sorted ``old_keys``) at ``new_keys``; ``default`` if absent."""
    out = np.full(new_keys.size, default, dtype=float)
    if old_keys.size == 0 or new_keys.size == 0:
        return out
    pos = np.clip(np.searchsorted(old_keys, new_keys), 0, old_keys.size - 1)
    hit = old_keys[pos] == new_keys
    out[hit] = old_vals[pos[hit]]
    return out
