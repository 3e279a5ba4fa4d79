"""Whole flights against the loopback simulator complete: every vehicle reaches its goal, keeps
its distance and lands, on both autopilots, with every frame recorded, and under packet loss.

Real sockets, real MAVLink 2 bytes, real MCAP files. Each test starts its own ``SimFleet`` on its
own instance range on the loopback address ``HOST`` (``support.flying``) and flies a short
hand-built plan: four vehicles in lanes 0.8 m apart, neighbours passing each other head-on,
T = 3 s.
"""

from __future__ import annotations

import numpy as np
import pytest
from support.flying import FAST, HOST, RADIUS_M, SIM_TRACKING_TOLERANCE_M, free_base, lanes_plan

from groundstation.mavlink.flight import FlightOptions, fly, resolve_links
from groundstation.recording import FlightRecorder, read_flight
from groundstation.sim.fleet import SimFleet


@pytest.mark.parametrize("autopilot, base, ekf_origin", [("px4", 100, "mission"), ("ardupilot", 110, "home")])
def test_four_vehicles_reach_their_goals_and_keep_apart(tmp_path, autopilot, base, ekf_origin):
    """ArduPilot flies with every vehicle's EKF origin at its own home, like separate SITLs: the
    setpoints must be converted into each vehicle's own local NED through WGS-84."""
    plan = lanes_plan()
    base = free_base(base, autopilot)
    with SimFleet(
        plan.mission, autopilot=autopilot, instance_base=base, host=HOST, ekf_delay_s=0.5, ekf_origin=ekf_origin
    ) as sim:
        links = resolve_links(plan, autopilot_ports=autopilot, instance_base=base, host=HOST)
        with FlightRecorder(tmp_path / "flight.mcap", plan) as rec:
            report = fly(plan, links, FlightOptions(**FAST), recorder=rec)
        truth = {s.vehicle_id: s for s in sim.snapshot()}
    goals = plan.positions_m()[:, -1]
    for i, v in enumerate(report.vehicles):
        assert v.autopilot == {"px4": "PX4", "ardupilot": "ArduPilot"}[autopilot]
        assert v.goal_error_m < 0.2, v
        assert v.closest_approach_m >= RADIUS_M - SIM_TRACKING_TOLERANCE_M, v
        assert v.landed and truth[v.id].landed_state == 1  # landed at the end (--on-finish land)
        # the sim's ground truth lands below the goal
        assert np.linalg.norm(truth[v.id].position_enu_m[:2] - goals[i, :2]) < 0.2
    # every deadline kept, give or take a stall of the (shared) machine
    assert report.stream.missed <= 0.01 * report.stream.ticks and report.stream.send_failures == 0
    flight = read_flight(tmp_path / "flight.mcap")
    assert not flight.recovered and flight.plan is not None
    kinds = {e.kind for e in flight.events}
    assert {"arm", "takeoff", "start", "land", "mode"} <= kinds
    for vid in plan.ids:  # every frame, both ways, raw MAVLink 2
        rx, tx = flight.mavlink[vid]["rx"], flight.mavlink[vid]["tx"]
        assert len(rx) > 100 and len(tx) > 80
        assert all(frame[0] == 0xFD for _, frame in rx[:50] + tx[:50])


@pytest.mark.parametrize("autopilot, base", [("px4", 120), ("ardupilot", 125)])
def test_packet_loss_of_20_percent_still_completes(autopilot, base):
    """Lost commands and acks are re-sent; a re-sent takeoff refused as "already flying" counts as
    done because the telemetry shows the vehicle taking off."""
    plan = lanes_plan()
    base = free_base(base, autopilot)
    with SimFleet(
        plan.mission, autopilot=autopilot, instance_base=base, host=HOST, loss=0.2, seed=7, ekf_delay_s=0.3
    ) as sim:
        report = fly(
            plan, resolve_links(plan, autopilot_ports=autopilot, instance_base=base, host=HOST), FlightOptions(**FAST)
        )
        assert sim.stats.packets_dropped_out > 100
    assert report.aborted is None
    assert all(v.goal_error_m < 0.2 for v in report.vehicles), report.format()
