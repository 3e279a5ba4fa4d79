"""The QP of one SCP iteration in PIQP's form (fleet_qp.FleetQP.build_interior_point): the same
QP that qp.interior_point_form derives from the rows form, array for array, and PIQP's answer to
it is the same, also where FleetQPs of the same sizes share its static pieces; and the rows
built from the closest-approach times the iterate's own search found are the rows found afresh."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from groundstation.mission import load_mission
from groundstation.planning.decoupled import _subproblem, own_trajectories
from groundstation.planning.fleet_qp import FleetQP, _csc_matrix
from groundstation.planning.iterate import make_iterate, other_segments, pair_segments
from groundstation.planning.planner import problem_from_mission
from groundstation.planning.problem import SCPSettings
from groundstation.planning.qp import interior_point_form, solve_qp
from groundstation.planning.rows import in_sorted, other_rows_for, pair_rows

DEMO = Path(__file__).resolve().parents[2] / "missions" / "demo.yaml"


@pytest.mark.parametrize("working_set", [False, True])
def test_the_interior_point_form_is_the_rows_form_split_row_for_row(working_set):
    """From the colliding own optima of missions/demo.yaml: soft rows with slacks, the
    acceleration box's working set or all its rows, and acceleration rows whose bounds are
    equal (zero at the ends: equalities, not inequalities)."""
    pb = problem_from_mission(load_mission(DEMO))
    fq = FleetQP(pb)
    it = make_iterate(pb, *own_trajectories(pb, SCPSettings()))
    assert it.max_violation_m > 0.0
    ci, cj, ck = pair_segments(pb, it.p, it.v, it.a, 1.2 * pb.radius_m)[:3]
    rows = pair_rows(pb, it, ci, cj, ck, pb.radius_m)
    acc = fq.acceleration_values(it.a) >= 0.5 * fq.acceleration_bound if working_set else None
    assert_same_qp(fq, rows, it, acc)


def assert_same_qp(fq, rows, it, acc=None):
    """``build_interior_point`` is ``interior_point_form(build(...))`` array for array, and PIQP
    solves both to the same solution."""
    direct, soft, need = fq.build_interior_point(rows, it, 0.3, 10.0, acc)
    qp, soft_rows_form, need_rows_form = fq.build(rows, it, 0.3, 10.0, acc)
    derived = interior_point_form(qp)
    assert soft.any() and np.array_equal(soft, soft_rows_form) and np.array_equal(need, need_rows_form)
    assert derived.A_eq.shape[0] > fq.n_dyn  # some rows with equal bounds became equalities
    for name in ("P_upper", "A_eq", "G"):
        a, b = getattr(direct, name), getattr(derived, name)
        assert a.shape == b.shape, name
        for part in ("indptr", "indices", "data"):
            np.testing.assert_array_equal(getattr(a, part), getattr(b, part), err_msg=f"{name}.{part}")
    for name in ("q", "b_eq", "h_l", "h_u", "x_l", "x_u"):
        np.testing.assert_array_equal(getattr(direct, name), getattr(derived, name), err_msg=name)
    first, second = solve_qp(direct, "piqp"), solve_qp(qp, "piqp")
    assert first.status == second.status == "solved"
    np.testing.assert_array_equal(first.solution, second.solution)


def test_an_interior_point_qp_is_for_piqp_only():
    pb = problem_from_mission(load_mission(DEMO))
    fq = FleetQP(pb)
    it = make_iterate(pb, *own_trajectories(pb, SCPSettings()))
    rows = pair_rows(pb, it, *pair_segments(pb, it.p, it.v, it.a, pb.radius_m)[:3], pb.radius_m)
    direct = fq.build_interior_point(rows, it, 0.3, 10.0)[0]
    with pytest.raises(ValueError, match="solved by piqp"):
        solve_qp(direct, "osqp")


def test_subproblems_of_the_same_sizes_share_the_static_pieces_and_still_build_their_own_qp():
    """Two vehicles' one-vehicle subproblems (the others fixed, as in the sweeps): one set of
    static pieces, and each QP (the second with slacks, after the first's were made) is still the
    rows form split row for row."""
    pb = problem_from_mission(load_mission(DEMO))
    p, v, a = own_trajectories(pb, SCPSettings())
    built = []
    for n in (0, 1):
        sub = _subproblem(pb, [n], [m for m in range(pb.num_vehicles) if m != n], a, p, v)
        fq = FleetQP(sub)
        it = make_iterate(sub, p[[n]], v[[n]], a[[n]])
        i, o, k, dist, tau = other_segments(sub, it.p, it.v, it.a, 1.2 * sub.radius_m)
        keep = k >= 1
        rows = other_rows_for(sub, it, i[keep], o[keep], k[keep], sub.radius_m, tau[keep])
        assert len(rows) and it.max_violation_m > 0.0
        assert_same_qp(fq, rows, it)
        built.append(fq._interior_point_static())
    assert built[0] is built[1]


def test_rows_from_the_iterates_own_closest_approach_times_are_the_rows_found_afresh():
    pb = problem_from_mission(load_mission(DEMO))
    it = make_iterate(pb, *own_trajectories(pb, SCPSettings()))
    ci, cj, ck, _, ctau = pair_segments(pb, it.p, it.v, it.a, 1.2 * pb.radius_m)[:5]
    sub = _subproblem(pb, [0], list(range(1, pb.num_vehicles)), it.a, it.p, it.v)
    sit = make_iterate(sub, it.p[[0]], it.v[[0]], it.a[[0]])
    oi, oo, ok, _, otau = other_segments(sub, sit.p, sit.v, sit.a, 1.2 * pb.radius_m)
    pairs = (pair_rows(pb, it, ci, cj, ck, pb.radius_m, ctau), pair_rows(pb, it, ci, cj, ck, pb.radius_m))
    others = (
        other_rows_for(sub, sit, oi, oo, ok, pb.radius_m, otau),
        other_rows_for(sub, sit, oi, oo, ok, pb.radius_m),
    )
    for given, afresh in (pairs, others):
        assert len(given) > 0
        for name in ("keys", "i", "j", "k", "g", "rhs", "mask"):
            np.testing.assert_array_equal(getattr(given, name), getattr(afresh, name), err_msg=name)


def test_in_sorted_is_isin_for_sorted_keys():
    rng = np.random.default_rng(3)
    keys = np.unique(rng.integers(0, 200, 60))
    values = rng.integers(-5, 210, 300)
    np.testing.assert_array_equal(in_sorted(values, keys), np.isin(values, keys))
    assert not in_sorted(values, keys[:0]).any() and in_sorted(values[:0], keys).size == 0


def test_the_direct_csc_matrix_is_scipys_from_the_same_triplets():
    """``_csc_matrix`` sorts the triplets itself: the same data, row indices and column pointers as
    scipy's COO route, here for the pair rows of demo.yaml's colliding own optima (rows of both
    vehicles of a pair, so a column's entries do not come in row order) and their slacks."""
    pb = problem_from_mission(load_mission(DEMO))
    fq = FleetQP(pb)
    it = make_iterate(pb, *own_trajectories(pb, SCPSettings()))
    ci, cj, ck = pair_segments(pb, it.p, it.v, it.a, 1.2 * pb.radius_m)[:3]
    rows = pair_rows(pb, it, ci, cj, ck, pb.radius_m)
    slot = np.where(np.arange(len(rows)) % 2 == 0, np.arange(len(rows)) // 2, -1)
    (r, c, v), nrow, _ = fq._rows_matrix(rows, slot)
    by_column = np.argsort(c, kind="stable")
    same_column = np.diff(c[by_column]) == 0
    assert nrow > 10 and np.any(np.diff(r[by_column])[same_column] < 0)  # some column out of row order
    shape = (nrow, fq.layout.n_state + int((slot >= 0).sum()))
    mine, scipys = _csc_matrix(r, c, v, shape), sp.csc_matrix((v, (r, c)), shape=shape)
    assert mine.shape == scipys.shape
    for name in ("data", "indices", "indptr"):
        assert np.array_equal(getattr(mine, name), getattr(scipys, name)), name
