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
from dataclasses import dataclass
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
from groundstation.planning.qp import QPProblem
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
        (no slack); slack columns follow the state columns."""
        L, h = self.layout, self.pb.step_s
        r_idx, c_idx, vals = [], [], []
        row_slack, row_rhs = [], []
        nrow = 0
        for m in range(3):
            sel = np.nonzero(rows.mask[:, m])[0]
            if sel.size == 0:
                continue
            rid = nrow + np.arange(sel.size)
            nrow += sel.size
            kpos = rows.k[sel] + (1 if m == 2 else 0)
            for who, sign in ((rows.i[sel], 1.0), (rows.j[sel], -1.0)):
                valid = who >= 0
                for d in range(3):
                    coef = sign * rows.g[sel, d]
                    r_idx.append(rid[valid])
                    c_idx.append(L.p(who[valid], kpos[valid], d))
                    vals.append(coef[valid])
                    if m == 1:
                        r_idx.append(rid[valid])
                        c_idx.append(L.v(who[valid], rows.k[sel][valid], d))
                        vals.append(0.5 * h * coef[valid])
            row_slack.append(sel)
            row_rhs.append(rows.rhs[sel, m])
        slack_of_row = slot[np.concatenate(row_slack)] if row_slack else np.zeros(0, int)
        soft_rows = np.nonzero(slack_of_row >= 0)[0]
        r_idx.append(soft_rows)
        c_idx.append(L.n_state + slack_of_row[soft_rows])
        vals.append(np.ones(soft_rows.size))
        rhs = np.concatenate(row_rhs) if row_rhs else np.zeros(0)
        return (
            (np.concatenate(r_idx).astype(np.int64), np.concatenate(c_idx).astype(np.int64), np.concatenate(vals)),
            nrow,
            rhs,
        )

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
        need = self.slack_guess(rows, it)
        soft = need > 1e-9
        S = int(soft.sum())
        M = S
        slot = np.full(len(rows), -1)
        slot[soft] = np.arange(S)
        (br, bc, bv), nrow, rhs = self._rows_matrix(rows, slot)
        sr, sc, sv = self._static_coo
        l = self.static_l.copy()  # noqa: E741 (the formulation's l <= A x <= u)
        u = self.static_u.copy()
        pref = it.p.ravel()
        off = self.n_dyn
        ti = self.trust_idx
        l[off + ti] = np.maximum(self.lower[ti], np.minimum(pref[ti] - rho_m, self.upper[ti]))
        u[off + ti] = np.minimum(self.upper[ti], np.maximum(pref[ti] + rho_m, self.lower[ti]))
        keep = self.static_row_mask(acceleration_rows)
        n_static = self.n_static
        if keep is not None:
            renumber = np.cumsum(keep) - 1
            entry = keep[sr]
            sr, sc, sv = renumber[sr[entry]], sc[entry], sv[entry]
            l, u, n_static = l[keep], u[keep], int(keep.sum())  # noqa: E741
        slack_rows = n_static + nrow + np.arange(M)
        A = sp.csc_matrix(
            (
                np.concatenate([sv, bv, np.ones(M)]),
                (np.concatenate([sr, n_static + br, slack_rows]), np.concatenate([sc, bc, L.n_state + np.arange(M)])),
            ),
            shape=(n_static + nrow + M, L.n_state + M),
        )
        l = np.concatenate([l, rhs, np.zeros(M)])  # noqa: E741
        u = np.concatenate([u, np.full(rhs.size, np.inf), np.full(M, np.inf)])
        q = np.concatenate([np.zeros(L.n_state), np.full(M, weight)])
        # slacks: no quadratic term (empty columns appended to P)
        P = sp.csc_matrix(
            (self.P.data, self.P.indices, np.concatenate([self.P.indptr, np.full(M, self.P.indptr[-1])])),
            shape=(L.n_state + M, L.n_state + M),
        )
        return QPProblem(P, q, A, l, u), soft, need[soft]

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
