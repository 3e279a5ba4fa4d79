"""Each vehicle's own optimum in closed form (planning/own_optimum.py): the QP's answer where no
box binds, the QP where one does, and a `gs plan` that needs no QP loads no solver."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from support.cli import REPO
from support.missions import limits

from groundstation.mission import Mission, Vehicle
from groundstation.planning import plan_mission, problem_from_mission
from groundstation.planning.own_optimum import own_optima_if_unconstrained, unconstrained_own_optima, within_boxes
from groundstation.planning.scp import solve_scp
from groundstation.planning.verify import verify_plan


def mission(vehicles, duration_s=6.0, radius_m=0.5, step_s=0.2) -> Mission:
    return Mission("own", duration_s, radius_m, tuple(vehicles), step_s=step_s, limits=limits())


def _apart(n: int = 3) -> list[Vehicle]:
    """Vehicles on parallel lanes 2 m apart: their own optima never meet."""
    return [
        Vehicle(f"v{i}", np.array([-2.0, 2.0 * i - 2.0, 1.5]), np.array([2.0, 2.0 * i - 1.5, 2.0])) for i in range(n)
    ]


def test_the_closed_form_is_the_qps_own_optimum_where_no_box_binds():
    pb = problem_from_mission(mission(_apart()))
    optima = own_optima_if_unconstrained(pb)
    assert optima is not None
    qp = solve_scp(pb)  # the SCP's step 1 solves the QP without separation rows, and stops there
    assert qp.qp_solves == 1 and len(qp.iterations) == 1
    np.testing.assert_allclose(optima[2], qp.accelerations_mps2, atol=1e-5)
    closed = float(np.sum(optima[2] ** 2)) * pb.step_s
    solved = float(np.sum(qp.accelerations_mps2**2)) * pb.step_s
    assert closed <= solved * (1 + 1e-9)  # exact, so never above the solver's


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
    code = (
        "import sys\nfrom groundstation.cli import main\n"
        f"sys.argv = ['gs', 'plan', {str(path)!r}, '-o', {str(tmp_path / 'one.mcap')!r}]\n"
        "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'osqp', 'qpsolvers', 'piqp', "
        "'clarabel', 'matplotlib', 'pymavlink', 'mavsdk', 'rich'))\n"
        "print(heavy)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "[]", run.stdout
    assert (tmp_path / "one.mcap").stat().st_size > 0
