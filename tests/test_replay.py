"""``gs replay`` on real recordings: one flight through the loopback simulator, recorded once.

The plan is four vehicles in lanes 0.8 m apart passing head-on, so what the plan implies is known
exactly: every vehicle's closest approach is 0.8 m, to its neighbour in the next lane.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import numpy as np
import pytest
from support.cli import gs
from support.flying import HOST, free_base  # noqa: E402

from groundstation.errors import FlightAborted
from groundstation.mavlink.flight import FlightOptions, fly, resolve_links
from groundstation.mission import Mission, Origin, Vehicle
from groundstation.recording import FlightRecorder, read_flight
from groundstation.replay import analyse_flight, resend
from groundstation.sim.fleet import SimFleet
from groundstation.trajectory import Plan, Trajectory

REPO = Path(__file__).resolve().parent.parent
LANE_M = 0.8


def _rest_to_rest(vehicle_id, start, goal, duration_s, step_s=0.1):
    K = int(round(duration_s / step_s))
    m = (K - 2) // 2
    d = np.asarray(goal, float) - np.asarray(start, float)
    a = np.zeros((K, 3))
    a[1 : 1 + m] = d / (m * step_s) ** 2
    a[1 + m : 1 + 2 * m] = -d / (m * step_s) ** 2
    return Trajectory.from_accelerations(vehicle_id, start, a, step_s)


def _plan() -> Plan:
    ys = [-1.2, -0.4, 0.4, 1.2]
    vehicles = tuple(
        Vehicle(
            f"uav{i + 1}",
            np.array([-2.0 if i % 2 == 0 else 2.0, y, 1.5]),
            np.array([2.0 if i % 2 == 0 else -2.0, y, 1.5]),
        )
        for i, y in enumerate(ys)
    )
    mission = Mission("lanes-4", 4.0, 0.6, vehicles, step_s=0.1, origin=Origin(47.3977, 8.5456, 488.0))
    return Plan(mission, [_rest_to_rest(v.id, v.start_m, v.goal_m, 4.0) for v in vehicles])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "flight.mcap"
    plan = _plan()
    base = free_base(210)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST):
        with FlightRecorder(path, plan) as rec:
            report = fly(
                plan,
                resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                FlightOptions(start_lead_s=1.5, settle_s=0.5, status="off"),
                recorder=rec,
            )
    report.system_ids = {base + 1, base + 2, base + 3, base + 4}
    return path, report


def test_replay_reports_goal_error_tracking_and_the_closest_approach_the_plan_implies(recorded):
    path, flown = recorded
    r = gs("replay", path, "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["started"] and not doc["recovered"] and doc["aborts"] == []
    assert doc["planned_closest_approach_m"] == pytest.approx(LANE_M, abs=1e-6)
    assert doc["closest_approach_m"] == pytest.approx(LANE_M, abs=0.05)
    neighbours = {"uav1": "uav2", "uav2": {"uav1", "uav3"}, "uav3": {"uav2", "uav4"}, "uav4": "uav3"}
    for v, live in zip(doc["vehicles"], flown.vehicles):
        assert v["goal_error_m"] < 0.2
        assert v["rms_tracking_error_m"] < 0.1 and v["max_tracking_error_m"] < 0.2
        assert v["max_tracking_error_m"] >= v["rms_tracking_error_m"] > 0
        assert v["planned_closest_approach_m"] == pytest.approx(LANE_M, abs=1e-6)
        assert v["planned_closest_to"] in neighbours[v["id"]]
        assert v["closest_to"] in neighbours[v["id"]]
        assert v["rx_frames"] > 100 and v["tx_frames"] > 80
        # the replay and the live report measure the same flight
        assert v["goal_error_m"] == pytest.approx(live.goal_error_m, abs=0.02)
        assert v["closest_approach_m"] == pytest.approx(live.closest_approach_m, abs=0.05)


def test_replay_text_summary_and_plot(recorded, tmp_path):
    path, _ = recorded
    png = tmp_path / "flight.png"
    r = gs("replay", path, "--plot", png)
    assert r.returncode == 0, r.stderr
    assert "closest approach flown" in r.stdout and "uav4" in r.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replay_of_a_truncated_recording_says_how_much_it_recovered(recorded, tmp_path):
    path, _ = recorded
    cut = tmp_path / "cut.mcap"
    data = Path(path).read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    r = gs("replay", cut, "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["recovered"] and 0 < doc["bytes_read"] <= doc["bytes_total"] == int(len(data) * 0.6)
    assert "recovered" in r.stderr
    assert doc["message_count"] > 0


def test_replay_of_an_aborted_flight_names_the_reason(tmp_path):
    plan = _plan()
    path = tmp_path / "aborted.mcap"
    base = free_base(215)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, silence=["uav3@5.5"]):
        with FlightRecorder(path, plan) as rec:
            with pytest.raises(FlightAborted):
                fly(
                    plan,
                    resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                    FlightOptions(start_lead_s=1.5, settle_s=0.5, status="off"),
                    recorder=rec,
                )
    report = analyse_flight(read_flight(path))
    assert len(report.aborts) == 1
    assert report.aborts[0].vehicle_id == "uav3" and "silent" in report.aborts[0].reason
    assert "ABORT" in report.format()


def test_replay_to_a_udp_viewer_resends_the_vehicle_frames(recorded):
    import threading

    from groundstation.wire import mavlink2

    path, flown = recorded
    flight = read_flight(path)
    viewer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    viewer.bind(("127.0.0.1", 0))
    viewer.settimeout(1.0)
    port = viewer.getsockname()[1]
    parser = mavlink2.MAVLink(None)
    got, systems = [0], set()

    def watch():  # a viewer reading as the frames come, like QGroundControl would
        try:
            while True:
                for m in parser.parse_buffer(viewer.recv(65536)) or []:
                    got[0] += 1
                    systems.add(m.get_srcSystem())
        except TimeoutError:
            pass

    t = threading.Thread(target=watch)
    t.start()
    sent = resend(flight, f"udpout:127.0.0.1:{port}", speed=20.0)
    t.join()
    viewer.close()
    expected = sum(len(flight.mavlink[v]["rx"]) for v in flight.mavlink)
    assert sent == expected
    assert got[0] >= 0.95 * expected  # loopback UDP: essentially nothing lost
    assert systems == flown.system_ids
