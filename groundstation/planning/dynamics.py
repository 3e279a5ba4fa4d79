"""Discretised double integrator as a sparse QP block: variables, dynamics rows, limits, effort.

States are optimisation variables (not condensed away), so every matrix here is sparse and its
size grows linearly with ``N K``. For vehicle ``i``, step ``k`` and axis ``d`` the decision vector
``x`` holds, in this order::

    p[i, k, d]   k = 0..K      positions      (block P)
    v[i, k, d]   k = 0..K      velocities     (block V)
    a[i, k, d]   k = 0..K-1    accelerations  (block A), a_k held constant on [t_k, t_k+1)

Equality rows are the exact discretisation (seed report eqs. 1-2)::

    p[k+1] - p[k] - h v[k] - h^2/2 a[k] = 0
    v[k+1] - v[k] - h a[k]               = 0

Bounds (one identity row per variable) carry the boundary conditions ``p_0 = start``,
``p_K = goal``, ``v_0 = v_K = 0``, ``a_0 = 0`` (start and end at rest and at hover), the per-axis
boxes (eqs. 19-24) and the trust region on positions. Jerk rows ``|a_k - a_{k-1}| <= h j_max``
(eq. 25) for ``k = 1..K-1``; the step to the final hover ``a_K = 0`` is the bound
``|a_{K-1}| <= h j_max``.

The objective is the control effort ``h * sum_i sum_k ||a_i[k]||^2`` (the integral of
``||a||^2``). The seed report's ``sum ||a + g||^2`` (eq. 7) equals ``sum ||a||^2 + 2 g . sum a +
const``; with ``v_0 = v_K = 0`` we have ``sum_k a_k = (v_K - v_0) / h = 0``, so the two objectives
differ by a constant and have the same minimiser.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class Layout:
    """Index arithmetic for the decision vector of ``N`` vehicles over ``K`` steps."""

    num_vehicles: int
    num_steps: int

    @property
    def n_p(self) -> int:
        return self.num_vehicles * (self.num_steps + 1) * 3

    @property
    def n_a(self) -> int:
        return self.num_vehicles * self.num_steps * 3

    @property
    def n_state(self) -> int:
        """Number of p, v and a variables (slack variables come after them)."""
        return 2 * self.n_p + self.n_a

    def p(self, i, k, d=0):
        return (np.asarray(i) * (self.num_steps + 1) + np.asarray(k)) * 3 + np.asarray(d)

    def v(self, i, k, d=0):
        return self.n_p + self.p(i, k, d)

    def a(self, i, k, d=0):
        return 2 * self.n_p + (np.asarray(i) * self.num_steps + np.asarray(k)) * 3 + np.asarray(d)

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Split ``x`` into p (N, K+1, 3), v (N, K+1, 3), a (N, K, 3)."""
        N, K = self.num_vehicles, self.num_steps
        p = x[: self.n_p].reshape(N, K + 1, 3)
        v = x[self.n_p: 2 * self.n_p].reshape(N, K + 1, 3)
        a = x[2 * self.n_p: self.n_state].reshape(N, K, 3)
        return p, v, a

    def pack(self, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.concatenate([p.ravel(), v.ravel(), a.ravel()])


def dynamics_rows(layout: Layout, step_s: float) -> sp.csr_matrix:
    """Equality rows ``D x = 0`` of the discretised double integrator (eqs. 1-2)."""
    N, K, h = layout.num_vehicles, layout.num_steps, float(step_s)
    i, k, d = np.meshgrid(np.arange(N), np.arange(K), np.arange(3), indexing="ij")
    i, k, d = i.ravel(), k.ravel(), d.ravel()
    m = i.size
    rows_p = np.arange(m)
    rows_v = m + np.arange(m)
    one = np.ones(m)
    rows = np.concatenate([rows_p, rows_p, rows_p, rows_p, rows_v, rows_v, rows_v])
    cols = np.concatenate([
        layout.p(i, k + 1, d), layout.p(i, k, d), layout.v(i, k, d), layout.a(i, k, d),
        layout.v(i, k + 1, d), layout.v(i, k, d), layout.a(i, k, d),
    ])
    vals = np.concatenate([one, -one, -h * one, -0.5 * h * h * one, one, -one, -h * one])
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * m, layout.n_state))


def jerk_rows(layout: Layout) -> sp.csr_matrix:
    """Rows ``a_k - a_{k-1}`` for ``k = 1..K-1`` (eq. 25; bounds ``+-h j_max`` are set by the caller)."""
    N, K = layout.num_vehicles, layout.num_steps
    i, k, d = np.meshgrid(np.arange(N), np.arange(1, K), np.arange(3), indexing="ij")
    i, k, d = i.ravel(), k.ravel(), d.ravel()
    m = i.size
    rows = np.concatenate([np.arange(m), np.arange(m)])
    cols = np.concatenate([layout.a(i, k, d), layout.a(i, k - 1, d)])
    vals = np.concatenate([np.ones(m), -np.ones(m)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(m, layout.n_state))


def jerk_bounds(layout: Layout, step_s: float, jerk_max_mps3: np.ndarray) -> np.ndarray:
    """Upper bound ``h j_max`` (per axis) for every jerk row, in ``jerk_rows`` order."""
    N, K = layout.num_vehicles, layout.num_steps
    return np.tile(step_s * np.asarray(jerk_max_mps3, float), N * (K - 1))


def state_bounds(layout: Layout, starts_m: np.ndarray, goals_m: np.ndarray, step_s: float,
                 position_min_m, position_max_m, velocity_max_mps, acceleration_max_mps2,
                 jerk_max_mps3) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds for every p, v, a variable: boundary conditions and boxes.

    ``p_0 = p_1 = start`` (at rest with ``a_0 = 0``), ``p_K = goal``, ``v_0 = v_1 = v_K = 0``,
    ``a_0 = 0``; boxes on the other samples; ``|a_{K-1}| <= min(a_max, h j_max)`` (the final
    hover ``a_K = 0`` seen through the jerk limit).
    """
    N, K = layout.num_vehicles, layout.num_steps
    shape = (N, K + 1, 3)
    pmin = np.broadcast_to(np.asarray(position_min_m, float), shape).copy()
    pmax = np.broadcast_to(np.asarray(position_max_m, float), shape).copy()
    vmax = np.broadcast_to(np.asarray(velocity_max_mps, float), shape).copy()
    amax = np.broadcast_to(np.asarray(acceleration_max_mps2, float), (N, K, 3)).copy()
    for k in (0, 1):
        pmin[:, k] = pmax[:, k] = starts_m
    pmin[:, K] = pmax[:, K] = goals_m
    vmin = -vmax
    for k in (0, 1, K):
        vmin[:, k] = vmax[:, k] = 0.0
    amin = -amax
    amin[:, 0] = amax[:, 0] = 0.0
    last = np.minimum(amax[:, K - 1], step_s * np.asarray(jerk_max_mps3, float))
    amax[:, K - 1], amin[:, K - 1] = last, -last
    lower = np.concatenate([pmin.ravel(), vmin.ravel(), amin.ravel()])
    upper = np.concatenate([pmax.ravel(), vmax.ravel(), amax.ravel()])
    return lower, upper


def effort_hessian(layout: Layout, step_s: float, num_slack: int = 0) -> sp.csc_matrix:
    """``P`` with ``x^T P x / 2 = h sum ||a||^2``: ``2h`` on every acceleration, zero elsewhere."""
    diag = np.zeros(layout.n_state + num_slack)
    diag[2 * layout.n_p: layout.n_state] = 2.0 * step_s
    return sp.diags(diag, format="csc")


def effort(accelerations_mps2: np.ndarray, step_s: float) -> float:
    """Control effort ``h * sum ||a||^2`` over interval accelerations (any leading shape, last axis 3)."""
    a = np.asarray(accelerations_mps2)
    return float(np.sum(a * a) * step_s)


def project_end_conditions(accelerations_mps2: np.ndarray, starts_m: np.ndarray, goals_m: np.ndarray,
                           step_s: float) -> np.ndarray:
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
    h = float(step_s)
    k = np.arange(1, K)
    M = np.vstack([h * np.ones(K - 1), h * h * (K - k - 0.5)])  # (2, K-1)
    MMt_inv = np.linalg.inv(M @ M.T)
    inner = a[:, 1:, :]  # (N, K-1, 3)
    r = np.stack([np.zeros((N, 3)), goals_m - starts_m], axis=1)  # (N, 2, 3)
    residual = r - np.einsum("ck,nkd->ncd", M, inner)
    correction = np.einsum("kc,ce,ned->nkd", M.T, MMt_inv, residual)
    a[:, 1:, :] = inner + correction
    return a
