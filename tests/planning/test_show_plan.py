"""Planning a show: one verified ``groundstation.plan.v1`` plan over the whole show, holding every
formation, whose legs are each the plan of that leg planned alone as a mission; its plan file,
its export, its check and its figure carry the formations."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.cli import gs
from support.shows import DEMO_SHOW, small_show

from groundstation.errors import InfeasibleError
from groundstation.executors import InProcess
from groundstation.planning import plan_mission
from groundstation.planning.batch import PlanOptions, plan_one
from groundstation.planning.show import show_legs
from groundstation.planning.verify import verify_plan
from groundstation.plots import plan_figure
from groundstation.recording import read_plan_mcap, write_plan_mcap
from groundstation.scenarios import random_separated_points


def test_the_demo_show_is_one_verified_plan_holding_every_formation(demo_show, demo_plan):
    plan = demo_plan
    assert verify_plan(plan).ok
    h = demo_show.step_s
    assert [f.name for f in plan.formations] == ["cube", "wall", "ring"]
    left = 0.0
    for span, formation in zip(plan.formations, demo_show.formations):
        if not formation.auto:
            assert span.arrive_s - left == pytest.approx(formation.transition_s)
        assert span.leave_s - span.arrive_s == pytest.approx(formation.hold_s)
        ka, kl = round(span.arrive_s / h), round(span.leave_s / h)
        points = formation.points_m[list(span.assignment)]
        for i, tr in enumerate(plan.trajectories):  # at rest on its point for the whole hold
            assert np.abs(tr.position_m[ka : kl + 1] - points[i]).max() < 1e-9
            assert np.abs(tr.velocity_mps[ka : kl + 1]).max() < 1e-12 and not tr.acceleration_mps2[ka:kl].any()
        left = span.leave_s
    assert plan.duration_s == pytest.approx(plan.formations[-1].leave_s)
    assert plan.formations[1].assignment == tuple(range(8))  # the wall is assign: fixed
    # one step for the whole show, samples exact integrals across the joints
    p, v, a = plan.positions_m(), plan.velocities_mps(), plan.accelerations_mps2()
    assert np.abs(p[:, 1:] - (p[:, :-1] + h * v[:, :-1] + 0.5 * h * h * a[:, :-1])).max() < 1e-12
    assert plan.stats["min_separation_m"] >= demo_show.radius_m - 1e-9


def test_each_leg_is_the_plan_of_that_leg_planned_alone_as_a_mission(demo_show, demo_plan):
    """Effort per leg equal to the leg planned alone (same method): the same numbers, bit for bit."""
    h = demo_show.step_s
    k = 0
    for leg, span, stats in zip(show_legs(demo_show), demo_plan.formations, demo_plan.stats["legs"]):
        alone = plan_mission(replace(leg.mission, duration_s=stats["duration_s"]))
        steps = alone.trajectories[0].num_steps
        assert alone.effort() == stats["effort"]
        assert alone.stats["method"] == stats["method"]
        stitched = demo_plan.accelerations_mps2()[:, k : k + steps]
        assert np.array_equal(stitched, alone.accelerations_mps2()[:, :-1])
        k = round(span.leave_s / h)


def test_an_auto_transition_is_the_shortest_safe_one_on_the_shows_step(demo_show, demo_plan):
    cube = demo_plan.stats["legs"][0]
    assert cube["auto_duration"] and cube["duration_s"] == pytest.approx(demo_plan.formations[0].arrive_s)
    leg = show_legs(demo_show)[0]
    shorter = replace(leg.mission, duration_s=cube["duration_s"] - demo_show.step_s)
    with pytest.raises(InfeasibleError):  # one step less has no safe plan
        plan_mission(shorter)


def test_free_assignment_minimises_the_sum_of_squared_distances():
    rng = np.random.default_rng(4)
    starts = random_separated_points(rng, 6, [-3, -3, 1], [3, 3, 3], 1.0)
    goals = random_separated_points(rng, 6, [-3, -3, 1], [3, 3, 3], 1.0)
    leg = show_legs(small_show([goals], starts))[0]
    cost = np.sum((goals[list(leg.assignment)] - starts) ** 2)
    best = min(np.sum((goals[list(perm)] - starts) ** 2) for perm in itertools.permutations(range(6)))
    assert cost == pytest.approx(best, rel=1e-12)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.integers(3, 9))
def test_capt_formations_spaced_1_5_r_need_no_scp_iteration(seed, n):
    """What docs/planner.md relies on: with the free assignment, points at least sqrt(2) R apart
    (here 1.5 R) and limits that do not bind, every vehicle's own optimum (a straight line on the
    common time scaling) keeps R from every other, so no leg needs an SCP iteration."""
    rng = np.random.default_rng(seed)
    R = 0.5
    box = ([-4, -4, 1], [4, 4, 4])
    sets = [random_separated_points(rng, n, *box, 1.5 * R) for _ in range(3)]
    show = small_show(sets[1:], sets[0], radius_m=R, transition_s=8.0)
    plan = plan_one(show, PlanOptions(), InProcess())
    assert verify_plan(plan).ok
    assert [len(leg["iterations"]) - 1 for leg in plan.stats["legs"]] == [0, 0]


def test_a_leg_without_a_safe_plan_exits_3_naming_the_formation_and_the_vehicle(tmp_path):
    text = DEMO_SHOW.read_text().replace(
        "  - name: ring                 # octagon, radius 2.5 m", "  - name: ring                 # too far in 6 s"
    )
    text = text.replace("[2.5, 0.0, 2.5]", "[5.9, 0.0, 2.5]").replace(
        "transition_s: 6.0\n    hold_s: 2.0", "transition_s: 1.0\n    hold_s: 2.0"
    )
    path = tmp_path / "show.yaml"
    path.write_text(text)
    r = gs("plan", path, "-o", tmp_path / "show.mcap")
    assert r.returncode == 3, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: formation 'ring' (leg 3 of 3, from formation 'wall'): vehicle uav")
    assert "must travel" in last and "Traceback" not in r.stderr
    assert not (tmp_path / "show.mcap").exists()


def test_export_and_the_plan_file_carry_the_formations(tmp_path, demo_show, demo_plan):
    path = tmp_path / "show.mcap"
    write_plan_mcap(path, demo_plan)
    back = read_plan_mcap(path)
    assert back.to_json() == demo_plan.to_json() and back.show is not None
    assert verify_plan(back).ok
    doc = json.loads(gs("export", path).stdout)
    assert doc["format"] == "groundstation.plan.v1" and doc["duration_s"] == pytest.approx(19.2)
    assert [set(f) for f in doc["formations"]] == [{"name", "arrive_s", "leave_s", "assignment"}] * 3
    for f, formation in zip(doc["formations"], demo_show.formations):
        k = round(f["arrive_s"] / doc["step_s"])
        for i, v in enumerate(doc["vehicles"]):
            assert np.allclose(v["position_m"][k], formation.points_m[f["assignment"][i]], atol=1e-9)
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        events = [
            (m.log_time, json.loads(m.data)) for _, ch, m in make_reader(fh).iter_messages(topics=["/plan/formations"])
        ]
    assert [(e["event"], e["name"]) for _, e in events] == [
        ("arrive", "cube"),
        ("leave", "cube"),
        ("arrive", "wall"),
        ("leave", "wall"),
        ("arrive", "ring"),
        ("leave", "ring"),
    ]
    assert all(t == round((e["arrive_s"] if e["event"] == "arrive" else e["leave_s"]) * 1e9) for t, e in events)


def test_check_names_a_vehicle_that_is_off_its_point_during_a_hold(demo_plan):
    broken = replace(demo_plan, trajectories=[replace(tr) for tr in demo_plan.trajectories])
    span = broken.formations[1]
    k = round((span.arrive_s + span.leave_s) / 2 / broken.step_s)
    tr = broken.trajectories[3]
    tr.position_m = tr.position_m.copy()
    tr.position_m[k:, 0] += 0.02  # uav4 drifts 2 cm during the wall's hold (and stays consistent)
    report = verify_plan(broken)
    assert not report.ok
    assert any(v.startswith("uav4: 0.0200 m off its point 3 of formation 'wall'") for v in report.violations)


def test_gs_show_marks_the_formations(demo_plan):
    fig = plan_figure(demo_plan)
    texts = {t.get_text() for ax in fig.axes for t in ax.texts}
    assert {"1. cube", "2. wall", "3. ring"} <= texts
    assert "3 formations" in fig.texts[0].get_text() if fig.texts else fig._suptitle.get_text()
