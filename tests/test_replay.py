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


def _fly_recorded(plan: Plan, path: Path, preferred_base: int):
    """Fly ``plan`` on loopback PX4 vehicles, recording to ``path``: the flight's report, and the
    instance base the vehicles stood on."""
    base = free_base(preferred_base)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST):
        with FlightRecorder(path, plan) as rec:
            report = fly(
                plan,
                resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                FlightOptions(start_lead_s=1.5, settle_s=0.5, status="off"),
                recorder=rec,
            )
    return report, base


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "flight.mcap"
    report, base = _fly_recorded(_plan(), path, 210)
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


def _record_flown(path, plan, flown_position, rate_hz=20.0):
    """A recording of ``plan`` in which vehicle i was at ``flown_position(i, t)`` at plan time t."""
    t0 = 1_700_000_000_000_000_000
    with FlightRecorder(path, plan, start_ns=t0) as rec:
        rec.event(t0, "start", None, "synchronised start", t0_ns=t0, settle_s=0.5)
        for k in range(int(plan.duration_s * rate_hz) + 1):
            t = k / rate_hz
            for i, vid in enumerate(plan.ids):
                rec.position(vid, t0 + int(round(t * 1e9)), flown_position(i, t))


def _crossing_at_one_height():
    """Three vehicles planned to cross at three heights (0.7 m apart, R = 0.6 m)."""
    from support.plans import crossing_plan

    plan = crossing_plan()
    return plan, (lambda i, t: plan.trajectories[i].sample(np.array([t]))[0][0] * [1, 1, 0] + [0, 0, 1.0])


def test_replay_says_below_r_when_the_flown_closest_approach_was_below_r(tmp_path):
    plan, at_one_height = _crossing_at_one_height()  # flown all at 1 m: they meet in the centre
    path = tmp_path / "close.mcap"
    _record_flown(path, plan, at_one_height)
    doc = json.loads(gs("replay", path, "--json").stdout)
    assert doc["closest_approach_below_r"] is True
    assert doc["closest_approach_m"] < 0.1 < 0.6 == doc["radius_m"]
    pairs = {tuple(b["pair"]) for b in doc["below_r"]}
    assert pairs == {("uav1", "uav2"), ("uav1", "uav3"), ("uav2", "uav3")}
    for b in doc["below_r"]:
        assert b["closest_m"] < 0.6 and 1.0 < b["t_s"] < 3.0  # they meet mid-plan
        assert b["planned_m"] >= 0.7 - 1e-6
    r = gs("replay", path, "--plot", tmp_path / "close.png")
    assert r.returncode == 0, r.stderr
    below = [line.strip() for line in r.stdout.splitlines() if line.strip().startswith("BELOW R:")]
    assert len(below) == 3 and all("m apart" in line and "(R = 0.6 m" in line for line in below), r.stdout
    assert "(BELOW R)" in r.stdout  # on the closest-approach line too
    assert (tmp_path / "close.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replay_says_nothing_below_r_when_separation_was_kept(tmp_path):
    plan, _ = _crossing_at_one_height()
    path = tmp_path / "kept.mcap"
    _record_flown(path, plan, lambda i, t: plan.trajectories[i].sample(np.array([t]))[0][0])
    doc = json.loads(gs("replay", path, "--json").stdout)
    assert doc["closest_approach_below_r"] is False and doc["below_r"] == []
    assert doc["closest_approach_m"] == pytest.approx(0.7, abs=0.02)
    assert "BELOW R" not in gs("replay", path).stdout


def test_the_plot_draws_flown_and_planned_separation_against_r(tmp_path):
    plan, at_one_height = _crossing_at_one_height()
    path = tmp_path / "close.mcap"
    _record_flown(path, plan, at_one_height)
    report = analyse_flight(read_flight(path))
    # what the separation panel draws: the closest pair at each instant, flown and planned
    assert report.flown_separation_m is not None and report.separation_t_s is not None
    assert report.flown_separation_m.shape == report.separation_t_s.shape
    assert np.nanmin(report.flown_separation_m) < 0.1 and np.nanmax(report.flown_separation_m) > 3.0
    assert np.nanmin(report.planned_separation_m) == pytest.approx(0.7, abs=0.01)
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from groundstation.replay.plot import _separation_panel

    ax = Figure().subplots()
    _separation_panel(ax, report)
    labels = [line.get_label() for line in ax.get_lines()]
    assert {"planned", "flown", "R = 0.6 m"} <= set(labels)
    flown_line = next(line for line in ax.get_lines() if line.get_label() == "flown")
    assert np.nanmin(flown_line.get_ydata()) < 0.1


def test_a_flight_closer_than_r_says_below_r_in_the_upload_report_and_the_replay(tmp_path):
    """The lanes plan flown with R = 1.0 m: the neighbours pass 0.8 m apart, below R."""
    lanes = _plan()
    m = lanes.mission
    mission = Mission(m.name, m.duration_s, 1.0, m.vehicles, step_s=m.step_s, origin=m.origin)
    plan = Plan(mission, lanes.trajectories)
    path = tmp_path / "below.mcap"
    report, _ = _fly_recorded(plan, path, 220)
    text, doc = report.format(), report.to_json()
    assert doc["closest_approach_below_r"] is True
    assert {tuple(b["pair"]) for b in doc["below_r"]} >= {("uav1", "uav2"), ("uav3", "uav4")}
    assert all(0.6 < b["closest_m"] < 1.0 for b in doc["below_r"])
    assert "BELOW R: uav1-uav2 flew 0." in text and "m apart (R = 1.0 m)" in text
    replayed = json.loads(gs("replay", path, "--json").stdout)
    assert replayed["closest_approach_below_r"] is True
    assert {tuple(b["pair"]) for b in replayed["below_r"]} >= {("uav1", "uav2"), ("uav3", "uav4")}
