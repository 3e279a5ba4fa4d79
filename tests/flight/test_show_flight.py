"""Flying a show on the loopback simulator: one take-off, every formation, one landing.

``gs demo missions/show_demo.yaml`` runs the whole chain as a user would (plan the show, start
the simulated fleet, fly with recording, replay); the recording and the replay summary are then
checked: each vehicle armed and took off once and landed once, the formations were announced in
order at their planned instants, and every vehicle held its point.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from support.flying import HOST, REPO, env, free_base, gs

from groundstation.recording import read_flight
from groundstation.show import load_show

DEMO_SHOW = REPO / "missions" / "show_demo.yaml"


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    out = tmp_path_factory.mktemp("show") / "out"
    r = subprocess.run(
        gs("demo", DEMO_SHOW, "-o", out, "--instance-base", free_base(150, "px4", count=8), "--host", HOST, "--json"),
        capture_output=True,
        text=True,
        env=env(),
        timeout=180,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout), read_flight(out / "flight.mcap"), r.stderr


def test_a_show_is_one_take_off_every_formation_and_one_landing(flown):
    summary, flight, _ = flown
    ids = flight.plan.ids
    assert len(ids) == 8 and not flight.recovered and not summary["aborts"]
    armed = sorted(e.vehicle_id for e in flight.events if e.kind == "arm" and e.message.endswith(": armed"))
    assert armed == sorted(ids)  # each armed once (the state seen; the command has an event of its own)
    for kind in ("takeoff", "land"):  # each commanded once
        assert sorted(e.vehicle_id for e in flight.events if e.kind == kind) == sorted(ids), kind
    start = next(e for e in flight.events if e.kind == "start")
    t0_ns = start.data["t0_ns"]
    formations = [e for e in flight.events if e.kind == "formation"]
    assert [(e.data["event"], e.data["name"]) for e in formations] == [
        ("arrive", "cube"),
        ("leave", "cube"),
        ("arrive", "wall"),
        ("leave", "wall"),
        ("arrive", "ring"),
        ("leave", "ring"),
    ]
    for e in formations:  # recorded at the planned instant of plan time
        span = flight.plan.formations[e.data["index"]]
        t_s = span.arrive_s if e.data["event"] == "arrive" else span.leave_s
        assert abs((e.t_ns - t0_ns) / 1e9 - t_s) < 1e-6
    landings = [e.t_ns for e in flight.events if e.kind == "land"]
    assert min(landings) > formations[-1].t_ns  # landed after the last formation, not in between


def test_every_vehicle_held_its_point_in_every_formation(flown):
    summary, flight, _ = flown
    show = load_show(DEMO_SHOW)
    assert [f["name"] for f in summary["formations"]] == [f.name for f in show.formations]
    for f, formation, span in zip(summary["formations"], show.formations, flight.plan.formations):
        for i, v in enumerate(f["vehicles"]):
            assert v["samples"] > 10  # LOCAL_POSITION_NED at 20 Hz over a hold of at least 1 s
            assert np.allclose(v["point_m"], formation.points_m[span.assignment[i]])
            assert v["max_error_m"] < 0.1, (f["name"], v)
    assert summary["closest_approach_m"] >= show.radius_m - 0.05
    assert all(v["goal_error_m"] < 0.1 for v in summary["vehicles"])


def test_the_demo_prints_the_formations_it_flies(flown):
    _, _, stderr = flown
    for line in ("at formation 1 of 3: cube", "leaving formation 2 of 3: wall", "at formation 3 of 3: ring"):
        assert line in stderr


def test_gs_sim_takes_a_show(tmp_path):
    base = free_base(170, "px4", count=8)
    r = subprocess.run(
        gs("sim", "--mission", DEMO_SHOW, "--json", "--duration", "0.5", "--instance-base", base, "--host", HOST),
        capture_output=True,
        text=True,
        env=env(),
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    endpoints = json.loads(r.stdout.splitlines()[0])["vehicles"]
    assert [e["id"] for e in endpoints] == load_show(DEMO_SHOW).ids
    assert [e["sysid"] for e in endpoints] == list(range(base + 1, base + 9))
