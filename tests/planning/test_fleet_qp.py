"""The QP of one SCP iteration in PIQP's form (fleet_qp.FleetQP.build_interior_point): the same
QP that qp.interior_point_form derives from the rows form, array for array, and PIQP's answer to
it is the same."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import load_mission
from groundstation.planning.decoupled import own_trajectories
from groundstation.planning.fleet_qp import FleetQP
from groundstation.planning.iterate import make_iterate, pair_segments
from groundstation.planning.planner import problem_from_mission
from groundstation.planning.problem import SCPSettings
from groundstation.planning.qp import interior_point_form, solve_qp
from groundstation.planning.rows import pair_rows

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
