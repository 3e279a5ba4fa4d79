"""``--backend mavsdk``: the same phases flown through MAVSDK complete a PX4 flight."""

from __future__ import annotations

from support.flying import FAST, HOST, RADIUS_M, SIM_TRACKING_TOLERANCE_M, free_base, lanes_plan

from groundstation.mavlink.flight import FlightOptions, resolve_links
from groundstation.recording import FlightRecorder, read_flight
from groundstation.sim.fleet import SimFleet


def test_mavsdk_backend_flies_px4(tmp_path):
    base = free_base(190, "px4")
    plan = lanes_plan()
    from groundstation.mavlink.mavsdk_backend import fly_mavsdk

    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST):
        with FlightRecorder(tmp_path / "flight.mcap", plan) as rec:
            report = fly_mavsdk(
                plan,
                resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                FlightOptions(**FAST),
                recorder=rec,
            )
    assert report.aborted is None
    assert all(v.goal_error_m < 0.2 and v.landed for v in report.vehicles), report.format()
    assert min(v.closest_approach_m for v in report.vehicles) >= RADIUS_M - SIM_TRACKING_TOLERANCE_M
    assert read_flight(tmp_path / "flight.mcap").vehicles["uav1"].t_ns.size > 50
