"""Discretised double integrator as a sparse QP block: variables, dynamics rows, limits, effort.

States are optimisation variables (not condensed away), so every matrix here is sparse and its
size grows linearly with ``N K``. For vehicle ``i``, step ``k`` and axis ``d`` the decision vector
``x`` holds, in this order::

    p[i, k, d]   k = 0..K      positions      (block P)
    v[i, k, d]   k = 0..K      velocities     (block V)

The acceleration ``a_k``, held constant on ``[t_k, t_k+1)``, is not a variable of its own: it is
the velocity difference ``a_k = (v[k+1] - v[k]) / h`` (seed report eq. 2). Substituting it into
the position update (eq. 1), ``p[k+1] = p[k] + h v[k] + h^2/2 a_k``, gives the one equality row
per step and axis::

    p[k+1] - p[k] - h/2 (v[k] + v[k+1]) = 0

This is the same discretisation as eqs. 1-2 with ``a`` as a variable, with a third fewer
variables and half the equality rows. It matters for speed: once separation rows couple the
vehicles, OSQP's KKT factor carries every vehicle's variables and dynamics multipliers across
each time step, and that count (9 per vehicle and step instead of 12) sets the fill
(docs/planner.md, "Performance").

Bounds (one identity row per variable) carry the boundary conditions ``p_0 = p_1 = start``,
``p_K = goal``, ``v_0 = v_1 = v_K = 0`` (at rest and, with ``v_0 = v_1``, ``a_0 = 0``: at
hover), the per-axis position and velocity boxes (eqs. 19-22) and the trust region on positions.
Acceleration rows ``(v[k+1] - v[k]) / h`` for ``k = 0..K-1`` carry the acceleration box
(eqs. 23-24); jerk rows ``(v[k+1] - 2 v[k] + v[k-1]) / h = a_k - a_{k-1}`` for ``k = 1..K-1``
carry ``|a_k - a_{k-1}| <= h j_max`` (eq. 25); the step to the final hover ``a_K = 0`` is the
acceleration bound ``|a_{K-1}| <= h j_max``. Both kinds of row are scaled by ``ROW_SCALE``.

The objective is the control effort ``h * sum_i sum_k ||a_i[k]||^2 = (1/h) sum ||v[k+1] -
v[k]||^2`` (the integral of ``||a||^2``). The seed report's ``sum ||a + g||^2`` (eq. 7) equals
``sum ||a||^2 + 2 g . sum a + const``; with ``v_0 = v_K = 0`` we have ``sum_k a_k = (v_K - v_0) /
h = 0``, so the two objectives differ by a constant and have the same minimiser.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeAlias

import numpy as np

from groundstation.arrays import BoolArray, FloatArray, IntArray

if TYPE_CHECKING:  # at run time scipy.sparse is imported by the functions that build matrices:
    import scipy.sparse as sp  # a plan that needs no QP (own_optimum.py) never loads it

#: Vehicle, step or axis indices: one, or an array of them.
Index: TypeAlias = IntArray | int
#: A per-axis limit: the same for every axis, or one per axis (3,).
PerAxis: TypeAlias = FloatArray | float


#: Acceleration and jerk rows are multiplied by this (and their bounds with them): the same
#: constraints, better conditioned for OSQP. Unscaled (1/h = 5 per coefficient) the 16-swap took
#: 4,875 ADMM iterations in all and swap~ 16 2,425; scaled by 0.01 (or anything from 0.002 to
#: 0.04), 1,500 and 1,825 (docs/performance.md).
ROW_SCALE = 0.01


@dataclass(frozen=True)
class Layout:
    """Index arithmetic for the decision vector of ``N`` vehicles over ``K`` steps of ``step_s``."""

    num_vehicles: int
    num_steps: int
    step_s: float

    @property
    def n_p(self) -> int:
        return self.num_vehicles * (self.num_steps + 1) * 3

    @property
    def n_state(self) -> int:
        """Number of p and v variables (slack variables come after them)."""
        return 2 * self.n_p

    def p(self, i: Index, k: Index, d: Index = 0) -> IntArray:
        """Where position ``p[i, k, d]`` sits in the decision vector."""
        index: IntArray = (np.asarray(i) * (self.num_steps + 1) + np.asarray(k)) * 3 + np.asarray(d)
        return index

    def v(self, i: Index, k: Index, d: Index = 0) -> IntArray:
        """Where velocity ``v[i, k, d]`` sits in the decision vector."""
        return self.n_p + self.p(i, k, d)

    def unpack(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Split ``x`` into p (N, K+1, 3), v (N, K+1, 3) and the accelerations a (N, K, 3)."""
        N, K = self.num_vehicles, self.num_steps
        p = x[: self.n_p].reshape(N, K + 1, 3)
        v = x[self.n_p : 2 * self.n_p].reshape(N, K + 1, 3)
        return p, v, np.diff(v, axis=1) / self.step_s

    def pack(self, p: FloatArray, v: FloatArray) -> FloatArray:
        return np.concatenate([p.ravel(), v.ravel()])


def _steps(layout: Layout, first_k: int, last_k: int) -> tuple[IntArray, IntArray, IntArray]:
    """Flat (i, k, d) index arrays over vehicles, steps ``first_k..last_k`` and axes."""
    i, k, d = np.meshgrid(np.arange(layout.num_vehicles), np.arange(first_k, last_k + 1), np.arange(3), indexing="ij")
    return i.ravel(), k.ravel(), d.ravel()


def dynamics_rows(layout: Layout) -> sp.csr_matrix:
    """Equality rows ``D x = 0``: ``p[k+1] - p[k] - h/2 (v[k] + v[k+1])`` for ``k = 0..K-1``
    (eqs. 1-2 with ``a_k = (v[k+1] - v[k]) / h``)."""
    import scipy.sparse as sp

    h = float(layout.step_s)
    i, k, d = _steps(layout, 0, layout.num_steps - 1)
    m = i.size
    r = np.arange(m)
    one = np.ones(m)
    rows = np.concatenate([r, r, r, r])
    cols = np.concatenate([layout.p(i, k + 1, d), layout.p(i, k, d), layout.v(i, k, d), layout.v(i, k + 1, d)])
    vals = np.concatenate([one, -one, -0.5 * h * one, -0.5 * h * one])
    return sp.csr_matrix((vals, (rows, cols)), shape=(m, layout.n_state))


def acceleration_rows(layout: Layout) -> sp.csr_matrix:
    """Rows ``a_k = (v[k+1] - v[k]) / h`` for ``k = 0..K-1``, times ``ROW_SCALE`` (bounds from
    ``acceleration_bounds``)."""
    import scipy.sparse as sp

    h = float(layout.step_s)
    i, k, d = _steps(layout, 0, layout.num_steps - 1)
    m = i.size
    rows = np.concatenate([np.arange(m), np.arange(m)])
    cols = np.concatenate([layout.v(i, k + 1, d), layout.v(i, k, d)])
    vals = np.concatenate([np.full(m, 1.0 / h), np.full(m, -1.0 / h)]) * ROW_SCALE
    return sp.csr_matrix((vals, (rows, cols)), shape=(m, layout.n_state))


def jerk_rows(layout: Layout) -> sp.csr_matrix:
    """Rows ``a_k - a_{k-1} = (v[k+1] - 2 v[k] + v[k-1]) / h`` for ``k = 1..K-1``, times
    ``ROW_SCALE`` (eq. 25; bounds ``+-h j_max`` from ``jerk_bounds``)."""
    import scipy.sparse as sp

    h = float(layout.step_s)
    i, k, d = _steps(layout, 1, layout.num_steps - 1)
    m = i.size
    r = np.arange(m)
    rows = np.concatenate([r, r, r])
    cols = np.concatenate([layout.v(i, k + 1, d), layout.v(i, k, d), layout.v(i, k - 1, d)])
    vals = np.concatenate([np.full(m, 1.0 / h), np.full(m, -2.0 / h), np.full(m, 1.0 / h)]) * ROW_SCALE
    return sp.csr_matrix((vals, (rows, cols)), shape=(m, layout.n_state))


def jerk_limit_can_bind(step_s: float, acceleration_max_mps2: PerAxis, jerk_max_mps3: PerAxis) -> bool:
    """Whether the jerk rows can be active: ``|a_k - a_{k-1}| <= |a_k| + |a_{k-1}| <= 2 a_max``
    (acceleration box, eqs. 23-24), so where ``h j_max >= 2 a_max`` on every axis eq. 25 follows
    from the box and its rows are left out of the QP. They are a fifth of its rows, and their
    three-term stencil widens the KKT factor: without them a 20-vehicle QP solved in 0.5-0.7x
    the time (docs/performance.md)."""
    a = np.broadcast_to(np.asarray(acceleration_max_mps2, float), (3,))
    j = np.broadcast_to(np.asarray(jerk_max_mps3, float), (3,))
    return bool(np.any(step_s * j < 2.0 * a))


def velocity_limit_can_bind(
    num_steps: int, step_s: float, acceleration_max_mps2: PerAxis, velocity_max_mps: PerAxis
) -> BoolArray:
    """Per axis, whether the velocity box (eqs. 21-22) can be active. From rest (``v_1 = 0``)
    and back to rest (``v_K = 0``) under the acceleration box, ``|v_k| <= h a_max min(k - 1, K - k)
    <= h a_max floor((K - 1) / 2)``; where ``v_max`` is at least that, the box follows from the
    acceleration box and is left out of the QP (its bounds become infinite). Far-off finite bounds
    cost an interior-point method iterations: without the benchmark's 1,000 m/s box, PIQP took
    15-17 iterations on 20-vehicle joint QPs instead of 21-22, 24 % less time."""
    a = np.broadcast_to(np.asarray(acceleration_max_mps2, float), (3,))
    v = np.broadcast_to(np.asarray(velocity_max_mps, float), (3,))
    return v < step_s * a * ((num_steps - 1) // 2)


def jerk_bounds(layout: Layout, jerk_max_mps3: FloatArray) -> FloatArray:
    """Upper bound ``h j_max`` (per axis, times ``ROW_SCALE``) of every jerk row, in ``jerk_rows`` order."""
    N, K = layout.num_vehicles, layout.num_steps
    return np.tile(layout.step_s * np.asarray(jerk_max_mps3, float), N * (K - 1)) * ROW_SCALE


def state_bounds(
    layout: Layout,
    starts_m: FloatArray,
    goals_m: FloatArray,
    position_min_m: PerAxis,
    position_max_m: PerAxis,
    velocity_max_mps: PerAxis,
) -> tuple[FloatArray, FloatArray]:
    """Lower and upper bounds for every p and v variable: boundary conditions and boxes.

    ``p_0 = p_1 = start`` (at rest with ``a_0 = 0``), ``p_K = goal``, ``v_0 = v_1 = v_K = 0``;
    boxes on the other samples.
    """
    N, K = layout.num_vehicles, layout.num_steps
    shape = (N, K + 1, 3)
    pmin = np.broadcast_to(np.asarray(position_min_m, float), shape).copy()
    pmax = np.broadcast_to(np.asarray(position_max_m, float), shape).copy()
    vmax = np.broadcast_to(np.asarray(velocity_max_mps, float), shape).copy()
    for k in (0, 1):
        pmin[:, k] = pmax[:, k] = starts_m
    pmin[:, K] = pmax[:, K] = goals_m
    vmin = -vmax
    for k in (0, 1, K):
        vmin[:, k] = vmax[:, k] = 0.0
    return np.concatenate([pmin.ravel(), vmin.ravel()]), np.concatenate([pmax.ravel(), vmax.ravel()])


def acceleration_bounds(layout: Layout, acceleration_max_mps2: PerAxis, jerk_max_mps3: PerAxis) -> FloatArray:
    """Upper bound of every acceleration row (the lower is its negative; times ``ROW_SCALE``), in
    ``acceleration_rows`` order: ``a_max``, except ``a_0 = 0`` (hover at the start) and ``|a_{K-1}| <= min(a_max,
    h j_max)`` (the final hover ``a_K = 0`` seen through the jerk limit)."""
    N, K = layout.num_vehicles, layout.num_steps
    amax = np.broadcast_to(np.asarray(acceleration_max_mps2, float), (N, K, 3)).copy()
    amax[:, 0] = 0.0
    amax[:, K - 1] = np.minimum(amax[:, K - 1], layout.step_s * np.asarray(jerk_max_mps3, float))
    return amax.ravel() * ROW_SCALE


def effort_hessian(layout: Layout) -> sp.csc_matrix:
    """``P`` with ``x^T P x / 2 = h sum ||a||^2 = (1/h) sum ||v[k+1] - v[k]||^2``: ``(2/h) G^T G``
    with ``G = h a`` the velocity differences."""
    import scipy.sparse as sp

    G = acceleration_rows(layout) * layout.step_s / ROW_SCALE
    return sp.csc_matrix((2.0 / layout.step_s) * (G.T @ G))


def effort(accelerations_mps2: FloatArray, step_s: float) -> float:
    """Control effort ``h * sum ||a||^2`` over interval accelerations (any leading shape, last axis 3)."""
    a = np.asarray(accelerations_mps2)
    return float(np.sum(a * a) * step_s)


@functools.lru_cache(maxsize=16)
def _end_condition_matrix(num_steps: int, step_s: float) -> tuple[FloatArray, FloatArray]:
    """``M`` (2, K-1) of ``project_end_conditions`` and ``(M M^T)^{-1}``, once per grid (read-only)."""
    K, h = num_steps, step_s
    k = np.arange(1, K)
    M = np.vstack([h * np.ones(K - 1), h * h * (K - k - 0.5)])  # (2, K-1)
    MMt_inv = np.linalg.inv(M @ M.T)
    M.flags.writeable = False
    MMt_inv.flags.writeable = False
    return M, MMt_inv


def project_end_conditions(
    accelerations_mps2: FloatArray, starts_m: FloatArray, goals_m: FloatArray, step_s: float
) -> FloatArray:
    """Smallest change to the interval accelerations that meets ``p_K = goal`` and ``v_K = 0`` exactly.

    Per vehicle and axis the end state is linear in ``a_1..a_{K-1}`` (``a_0 = 0`` stays fixed)::

        v_K = h sum_k a_k                          = 0
        p_K = p_0 + h^2 sum_k (K - k - 1/2) a_k    = goal

    so ``M a = r`` with a 2 x (K-1) matrix ``M``; the minimum-norm correction is
    ``a += M^T (M M^T)^{-1} (r - M a)``. This removes solver tolerance from the exported plan:
    re-integrating the result reaches the goal to float rounding (~1e-14 m).
    """
    a = np.array(accelerations_mps2, dtype=float)
    a[:, 0] = 0.0
    N, K, _ = a.shape
    M, MMt_inv = _end_condition_matrix(K, float(step_s))
    inner = a[:, 1:, :]  # (N, K-1, 3)
    r = np.stack([np.zeros((N, 3)), goals_m - starts_m], axis=1)  # (N, 2, 3)
    residual = r - np.einsum("ck,nkd->ncd", M, inner)
    correction = np.einsum("kc,ce,ned->nkd", M.T, MMt_inv, residual)
    a[:, 1:, :] = inner + correction
    return a
