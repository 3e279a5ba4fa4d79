"""Each vehicle's own optimum in closed form (planning/own_optimum.py): the QP's answer where no
box binds, the QP where one does, and a `gs plan` that needs no QP loads no solver."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from support.cli import gs_then_print
from support.missions import limits

from groundstation.mission import Mission, Vehicle
from groundstation.planning import plan_mission, problem_from_mission
from groundstation.planning.fleet_qp import FleetQP
from groundstation.planning.iterate import Iterate
from groundstation.planning.own_optimum import own_optima_if_unconstrained, unconstrained_own_optima, within_boxes
from groundstation.planning.qp import exact_solver, solve_qp
from groundstation.planning.rows import SegmentRows
from groundstation.planning.scp import solve_scp
from groundstation.planning.verify import verify_plan


def mission(vehicles, duration_s=6.0, radius_m=0.5, step_s=0.2) -> Mission:
    return Mission("own", duration_s, radius_m, tuple(vehicles), step_s=step_s, limits=limits())


def _apart(n: int = 3) -> list[Vehicle]:
    """Vehicles on parallel lanes 2 m apart: their own optima never meet."""
    return [
        Vehicle(f"v{i}", np.array([-2.0, 2.0 * i - 2.0, 1.5]), np.array([2.0, 2.0 * i - 1.5, 2.0])) for i in range(n)
    ]


def _own_optimum_qp(pb) -> np.ndarray:
    """The accelerations (N, K, 3) of the SCP's step-1 QP (no separation rows), solved."""
    fq = FleetQP(pb)
    N, K = pb.num_vehicles, pb.num_steps
    zero = Iterate.zeros(N, K)
    qp, _, _ = fq.build(SegmentRows.empty(), zero, np.inf, 0.0)
    res = solve_qp(qp, exact_solver("osqp"), eps=1e-6, polish=True)
    assert res.ok
    a: np.ndarray = fq.layout.unpack(res.solution)[2]
    return a


def test_the_closed_form_is_the_qps_own_optimum_where_no_box_binds():
    pb = problem_from_mission(mission(_apart()))
    optima = own_optima_if_unconstrained(pb)
    assert optima is not None
    solved_a = _own_optimum_qp(pb)
    np.testing.assert_allclose(optima[2], solved_a, atol=1e-5)
    closed = float(np.sum(optima[2] ** 2)) * pb.step_s
    solved = float(np.sum(solved_a**2)) * pb.step_s
    assert closed <= solved * (1 + 1e-9)  # exact, so never above the solver's


def test_the_scp_starts_from_the_closed_form_without_a_qp():
    """Where no box binds the SCP's step 1 takes the closed form (its own optima are safe here:
    it stops there, having solved no QP); where one binds it solves the QP."""
    pb = problem_from_mission(mission(_apart()))
    res = solve_scp(pb)
    assert res.qp_solves == 0 and len(res.iterations) == 1
    bound = problem_from_mission(replace(mission(_apart()), limits=limits(acceleration=0.6)))
    assert own_optima_if_unconstrained(bound) is None
    assert solve_scp(bound).qp_solves >= 1


@pytest.mark.parametrize(
    "box",
    [dict(velocity=0.9), dict(acceleration=0.6), dict(jerk=2.0)],
    ids=["velocity", "acceleration", "jerk"],  # (a straight rest-to-rest move never leaves the box of its ends)
)
def test_where_a_box_binds_the_closed_form_is_refused_and_the_qp_plans(box):
    m = replace(mission(_apart()), limits=limits(**box))
    pb = problem_from_mission(m)
    p, v, a = unconstrained_own_optima(pb)
    assert not within_boxes(pb, p, v, a).all()
    assert own_optima_if_unconstrained(pb) is None
    plan = plan_mission(m)  # binding, but not too tight for the move
    assert plan.stats["qp_solves"] >= 1 and verify_plan(plan).ok


def test_safe_own_optima_are_the_plan_without_a_qp():
    plan = plan_mission(mission(_apart()), method="scp")
    assert plan.stats["method"] == "scp" and plan.stats["qp_solves"] == 0
    assert plan.stats["iterations"][0]["start"] == "closed form"
    assert verify_plan(plan).ok


def test_own_optima_that_meet_go_to_the_scp():
    crossing = [
        Vehicle("a", np.array([-2.0, 0.0, 1.5]), np.array([2.0, 0.0, 1.5])),
        Vehicle("b", np.array([0.0, -2.0, 1.5]), np.array([0.0, 2.0, 1.5])),
    ]
    plan = plan_mission(mission(crossing))
    assert plan.stats["qp_solves"] >= 2 and verify_plan(plan).ok


def test_a_plan_that_needs_no_qp_loads_no_solver_and_no_scipy(tmp_path):
    path = tmp_path / "one.yaml"
    path.write_text(
        "name: one\nduration_s: 2.0\nstep_s: 0.1\navoidance:\n  radius_m: 0.5\n"
        "vehicles:\n  - id: a\n    start_m: [0, 0, 1]\n    goal_m: [1, 0, 1]\n"
    )
    heavy = gs_then_print(
        ["plan", path, "-o", tmp_path / "one.mcap"],
        "sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'osqp', 'qpsolvers', 'piqp', "
        "'clarabel', 'matplotlib', 'pymavlink', 'mavsdk', 'rich'))",
    )
    assert heavy == "[]", heavy
    assert (tmp_path / "one.mcap").stat().st_size > 0
