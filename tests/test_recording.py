"""Plan files and flight recordings are real MCAP files that round-trip exactly and survive kill -9.

Test plans are built directly (no planner): straight rest-to-rest motions with a symmetric
bang-bang acceleration profile, hovering for one step at each end.
"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from groundstation.mission import Cylinder, Mission, Sphere, Vehicle, mission_to_dict
from groundstation.recording import (SCHEMAS, FlightRecorder, read_flight, read_plan_mcap,
                                     write_plan_mcap)
from groundstation.trajectory import Plan, Trajectory, trajectories_from_json

REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------------------
# Test plans
# ---------------------------------------------------------------------------------------------

def bang_bang(vehicle_id: str, start, goal, steps: int, step_s: float) -> Trajectory:
    """Rest to rest along a straight line: hover one step, +a for n steps, -a for n, hover one."""
    n = (steps - 2) // 2
    a = (np.asarray(goal, float) - np.asarray(start, float)) / (n * step_s) ** 2
    acc = np.zeros((steps, 3))
    acc[1:1 + n] = a
    acc[1 + n:1 + 2 * n] = -a
    return Trajectory.from_accelerations(vehicle_id, start, acc, step_s)


def crossing_plan(steps: int = 40, step_s: float = 0.1) -> Plan:
    """Three vehicles swap to antipodal points through the centre, at three heights."""
    vehicles = []
    for i in range(3):
        ang = 2 * np.pi * i / 3
        start = np.array([3 * np.cos(ang), 3 * np.sin(ang), 1.0 + 0.7 * i])
        vehicles.append(Vehicle(f"uav{i + 1}", start, np.array([-start[0], -start[1], start[2]])))
    mission = Mission("crossing-3", steps * step_s, 0.6, tuple(vehicles), step_s=step_s)
    stats = {"solver": "osqp", "solve_time_s": 0.21,
             "iterations": [{"iteration": k, "objective": 40.0 / (k + 1) + 10, "max_violation_m": 0.5 * 0.3 ** k,
                             "trust_region_m": 2.0 * 0.6 ** k, "time_s": 0.03} for k in range(6)]}
    trajectories = [bang_bang(v.id, v.start_m, v.goal_m, steps, step_s) for v in vehicles]
    return Plan(mission, trajectories, stats, assignment=[0, 1, 2])


def obstacle_plan(steps: int = 30, step_s: float = 0.2) -> Plan:
    """Two vehicles passing a sphere and two cylinders (one unbounded in z); no solver stats."""
    vehicles = (Vehicle("a", np.array([-4.0, 0.0, 1.0]), np.array([4.0, 0.5, 1.5])),
                Vehicle("b", np.array([-4.0, 2.0, 1.0]), np.array([4.0, -2.0, 2.0])))
    obstacles = (Sphere(np.array([0.0, 1.6, 2.6]), 0.8), Cylinder(np.array([1.5, -1.6]), 0.5, 0.0, 3.0),
                 Cylinder(np.array([-1.5, -1.2]), 0.4))
    mission = Mission("obstacles", steps * step_s, 0.5, vehicles, step_s=step_s, vertical_scale=2.0,
                      obstacles=obstacles)
    return Plan(mission, [bang_bang(v.id, v.start_m, v.goal_m, steps, step_s) for v in vehicles])


def assert_same_bits(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def gs(*args: str) -> subprocess.CompletedProcess:
    """Run the real CLI in a fresh interpreter."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "groundstation", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)


# ---------------------------------------------------------------------------------------------
# Plan files
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("make_plan", [crossing_plan, obstacle_plan])
def test_a_plan_file_reads_back_bit_for_bit(tmp_path, make_plan):
    plan = make_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    back = read_plan_mcap(tmp_path / "plan.mcap")

    assert mission_to_dict(back.mission) == mission_to_dict(plan.mission)
    assert back.stats == plan.stats
    assert back.assignment == plan.assignment
    assert back.ids == plan.ids
    for a, b in zip(plan.trajectories, back.trajectories):
        assert a.step_s == b.step_s
        assert_same_bits(a.position_m, b.position_m)
        assert_same_bits(a.velocity_mps, b.velocity_mps)
        assert_same_bits(a.acceleration_mps2, b.acceleration_mps2)


def test_a_plan_file_holds_foxglove_viewable_content(tmp_path):
    plan = crossing_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    with open(tmp_path / "plan.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        schemas = {c.topic: summary.schemas[c.schema_id] for c in channels.values()}
        messages: dict[str, list] = {}
        for _schema, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))

    assert set(channels) == {"/mission", "/plan", "/plan/stats", "/plan/paths", "/plan/poses",
                             "/plan/vehicles"}
    assert all(c.message_encoding == "json" for c in channels.values())
    assert all(s.encoding == "jsonschema" for s in schemas.values())
    assert schemas["/plan/paths"].name == "foxglove.SceneUpdate"
    assert schemas["/plan/vehicles"].name == "foxglove.SceneUpdate"
    assert schemas["/plan/poses"].name == "foxglove.PosesInFrame"
    assert json.loads(schemas["/plan/paths"].data)["title"] == "foxglove.SceneUpdate"

    # The plan document is groundstation.plan.v1 plus the goal assignment.
    (_, doc), = messages["/plan"]
    assert doc == {**plan.to_json(), "assignment": [0, 1, 2]}

    # One entity per vehicle: its path as a LINE_STRIP in the world frame, from start to goal
    # (drawings are written to 0.1 mm: recording._Template).
    (_, scene), = messages["/plan/paths"]
    paths = {e["id"]: e for e in scene["entities"]}
    assert set(paths) == {"path/uav1", "path/uav2", "path/uav3"}
    for tr in plan.trajectories:
        e = paths[f"path/{tr.vehicle_id}"]
        assert e["frame_id"] == "world"
        (line,) = e["lines"]
        assert line["type"] == 0
        first, last = line["points"][0], line["points"][-1]
        assert [first["x"], first["y"], first["z"]] == pytest.approx(tr.position_m[0].tolist(), abs=0.5e-4)
        assert [last["x"], last["y"], last["z"]] == pytest.approx(tr.position_m[-1].tolist(), abs=0.5e-4)

    # The timeline: 10 Hz, log time = plan time, every vehicle where the plan says it is then.
    poses = messages["/plan/poses"]
    assert [t for t, _ in poses] == [round(k * 1e8) for k in range(41)]
    t, msg = poses[20]
    assert msg["timestamp"] == {"sec": 2, "nsec": 0}
    for pose, tr in zip(msg["poses"], plan.trajectories):
        p = tr.sample(2.0)[0]
        assert [pose["position"][a] for a in "xyz"] == pytest.approx(p.tolist(), abs=0.5e-4)
    assert len(messages["/plan/vehicles"]) == len(poses)


def test_every_message_validates_against_its_schema(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    write_plan_mcap(tmp_path / "plan.mcap", obstacle_plan())
    with FlightRecorder(tmp_path / "flight.mcap", obstacle_plan()) as rec:
        rec.position("a", 10, [1, 2, 3], [0.1, 0.2, 0.3], [1, 2, 3.5])
        rec.position("b", 11, [1, 2, 3])
        rec.fix("a", 12, 47.39, 8.54, 490.0)
        rec.event(13, "abort", "b", "link lost", timeout_s=2.0)
        rec.mavlink("a", "rx", b"\xfd\x09", 14)
    from groundstation.executors import InProcess
    from groundstation.planning.batch import PlanOptions, plan_one
    from groundstation.show import load_show

    show = load_show(Path(__file__).resolve().parents[1] / "missions" / "show_demo.yaml")
    write_plan_mcap(tmp_path / "show.mcap", plan_one(show, PlanOptions(), InProcess()))
    checked = set()
    per_topic: dict[str, int] = {}
    for name in ("plan.mcap", "flight.mcap", "show.mcap"):
        with open(tmp_path / name, "rb") as f:
            for schema, channel, message in make_reader(f).iter_messages():
                if schema is None:
                    assert channel.message_encoding == "mavlink2"
                    continue
                per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
                if per_topic[channel.topic] <= 3:  # the timeline's messages all look alike
                    jsonschema.validate(json.loads(message.data), json.loads(schema.data))
                    checked.add(schema.name)
    assert checked == set(SCHEMAS)


@pytest.mark.parametrize("content, complaint", [
    (None, "no such file"),
    (b"hello, not mcap", "not an MCAP file"),
    (b"", "not an MCAP file"),
])
def test_reading_a_bad_plan_file_names_the_file_and_the_problem(tmp_path, content, complaint):
    from groundstation.errors import InputError

    path = tmp_path / "plan.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError) as err:
        read_plan_mcap(path)
    assert str(path) in str(err.value) and complaint in str(err.value)
    assert err.value.exit_code == 2


def test_a_flight_recording_without_a_plan_is_not_a_plan_file(tmp_path):
    from groundstation.errors import InputError

    with FlightRecorder(tmp_path / "flight.mcap") as rec:
        rec.mavlink("uav1", "rx", b"\xfd", 1)
    with pytest.raises(InputError, match="no /plan message"):
        read_plan_mcap(tmp_path / "flight.mcap")


# ---------------------------------------------------------------------------------------------
# gs export
# ---------------------------------------------------------------------------------------------

def test_gs_export_json_is_the_plan_v1_document_and_rebuilds_the_trajectories_exactly(tmp_path):
    plan = crossing_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    run = gs("export", str(tmp_path / "plan.mcap"), "--format", "json")
    assert run.returncode == 0, run.stderr
    doc = json.loads(run.stdout)
    assert doc == plan.to_json()
    assert list(doc) == ["format", "mission", "frame", "step_s", "duration_s", "vehicles"]
    assert doc["format"] == "groundstation.plan.v1" and doc["frame"] == "ENU"
    assert len(doc["vehicles"][0]["t_s"]) == 41 and doc["vehicles"][0]["t_s"][-1] == 4.0
    for a, b in zip(plan.trajectories, trajectories_from_json(doc)):
        assert b.vehicle_id == a.vehicle_id
        assert_same_bits(a.position_m, b.position_m)
        assert_same_bits(a.velocity_mps, b.velocity_mps)
        assert_same_bits(a.acceleration_mps2, b.acceleration_mps2)


def test_gs_export_csv_parses_back_to_the_same_numbers(tmp_path):
    plan = obstacle_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    run = gs("export", str(tmp_path / "plan.mcap"), "--format", "csv", "-o", str(tmp_path / "plan.csv"))
    assert run.returncode == 0, run.stderr
    assert run.stdout == ""
    rows = list(csv.reader(io.StringIO((tmp_path / "plan.csv").read_text())))
    assert rows[0] == ["vehicle_id", "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
                       "ax_mps2", "ay_mps2", "az_mps2"]
    body = rows[1:]
    assert len(body) == sum(tr.num_steps + 1 for tr in plan.trajectories)
    for tr in plan.trajectories:
        mine = [r for r in body if r[0] == tr.vehicle_id]
        numbers = np.array([[float(x) for x in r[1:]] for r in mine])
        assert numbers[:, 0].tolist() == pytest.approx(tr.t_s.tolist(), abs=1e-9)
        assert_same_bits(numbers[:, 1:4], tr.position_m)
        assert_same_bits(numbers[:, 4:7], tr.velocity_mps)
        assert_same_bits(numbers[:, 7:10], tr.acceleration_mps2)


def test_gs_export_of_a_missing_file_exits_2_naming_it(tmp_path):
    missing = tmp_path / "missing.mcap"
    run = gs("export", str(missing))
    assert run.returncode == 2
    assert str(missing) in run.stderr
    assert "Traceback" not in run.stderr and run.stdout == ""


def test_gs_export_of_a_truncated_plan_file_exits_2(tmp_path):
    write_plan_mcap(tmp_path / "plan.mcap", crossing_plan())
    data = (tmp_path / "plan.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:200])
    run = gs("export", str(tmp_path / "cut.mcap"))
    assert run.returncode == 2
    assert "cut.mcap" in run.stderr and "Traceback" not in run.stderr


# ---------------------------------------------------------------------------------------------
# Flight recordings
# ---------------------------------------------------------------------------------------------

def test_a_cleanly_closed_recording_reads_back_completely(tmp_path):
    plan = crossing_plan()
    path = tmp_path / "flight.mcap"
    t0 = 1_700_000_000_000_000_000
    with FlightRecorder(path, plan, start_ns=t0) as rec:
        rec.event(t0, "arm", "uav1", "armed", mode="GUIDED")
        for k in range(50):
            t = t0 + k * 20_000_000
            for i, vid in enumerate(plan.ids):
                rec.mavlink(vid, "rx", bytes([0xFD, k, i]) + b"\x00" * 9, t)
                rec.mavlink(vid, "tx", bytes([0xFD, k, i, 1]), t + 1)
                rec.position(vid, t + 2, [k * 0.1, i, 1.5], velocity_enu_mps=[5.0, 0, 0],
                             setpoint_enu_m=[k * 0.1 + 0.05, i, 1.5])
            rec.fix("uav1", t + 3, 47.0 + k * 1e-6, 8.5, 500.0)
        rec.event(t0 + 10**9, "land", None, "all landed")

    flight = read_flight(path)
    assert flight.recovered is False and flight.damage is None
    assert flight.bytes_read == flight.bytes_total == path.stat().st_size
    assert flight.start_ns == t0
    assert flight.plan is not None and flight.plan.ids == plan.ids
    assert_same_bits(flight.plan.trajectories[2].position_m, plan.trajectories[2].position_m)
    track = flight.vehicles["uav2"]
    assert track.position_m.shape == (50, 3)
    assert track.t_s[1] == pytest.approx(0.02 + 2e-9)
    assert track.position_m[10].tolist() == [1.0, 1.0, 1.5]
    assert track.setpoint_m[10].tolist() == [1.05, 1.0, 1.5]
    assert track.velocity_mps[10].tolist() == [5.0, 0.0, 0.0]
    assert flight.vehicles["uav1"].fix_lat_lon_alt.shape == (50, 3)
    rx = flight.mavlink["uav3"]["rx"]
    assert [frame for _, frame in rx] == [bytes([0xFD, k, 2]) + b"\x00" * 9 for k in range(50)]
    assert rx[7][0] == t0 + 7 * 20_000_000
    assert flight.mavlink["uav3"]["tx"][49] == (t0 + 49 * 20_000_000 + 1, bytes([0xFD, 49, 2, 1]))
    assert [(e.kind, e.vehicle_id, e.message) for e in flight.events] == [
        ("arm", "uav1", "armed"), ("land", None, "all landed")]
    assert flight.events[0].data == {"mode": "GUIDED"}
    assert flight.message_counts["/mavlink/uav1/rx"] == 50
    assert flight.message_counts["/vehicles/uav1/pose"] == 50


def test_mavlink_channels_are_raw_mavlink2_without_schema(tmp_path):
    with FlightRecorder(tmp_path / "flight.mcap") as rec:
        rec.mavlink("uav1", "rx", b"\xfd\x01", 5)
        rec.mavlink("uav1", "tx", b"\xfd\x02", 6)
    with open(tmp_path / "flight.mcap", "rb") as f:
        got = [(c.topic, c.message_encoding, c.schema_id, m.log_time, m.data)
               for s, c, m in make_reader(f).iter_messages(topics=["/mavlink/uav1/rx", "/mavlink/uav1/tx"])]
    assert got == [("/mavlink/uav1/rx", "mavlink2", 0, 5, b"\xfd\x01"),
                   ("/mavlink/uav1/tx", "mavlink2", 0, 6, b"\xfd\x02")]


def test_an_open_recording_is_on_disk_within_a_second(tmp_path):
    path = tmp_path / "flight.mcap"
    rec = FlightRecorder(path, flush_interval_s=1.0)
    try:
        for k in range(20):
            rec.mavlink("uav1", "rx", bytes([k]), k)
        time.sleep(1.6)
        flight = read_flight(path)  # while the recorder is still running
        assert flight.recovered is True
        assert [f for _, f in flight.mavlink["uav1"]["rx"]] == [bytes([k]) for k in range(20)]
    finally:
        rec.close()
    assert read_flight(path).recovered is False


def test_a_recording_cut_anywhere_reads_back_a_prefix(tmp_path):
    path = tmp_path / "flight.mcap"
    with FlightRecorder(path, crossing_plan(), chunk_size=2048) as rec:
        for k in range(400):
            rec.mavlink("uav1", "rx", k.to_bytes(4, "little"), 10_000 + k)
    data = path.read_bytes()
    full = [f for _, f in read_flight(path).mavlink["uav1"]["rx"]]
    assert len(full) == 400
    for cut in np.linspace(100, len(data) - 1, 25).astype(int):
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        flight = read_flight(tmp_path / "cut.mcap")
        frames = [f for _, f in flight.mavlink.get("uav1", {}).get("rx", [])]
        assert flight.recovered is True
        assert flight.bytes_read <= cut and flight.bytes_total == cut
        assert frames == full[:len(frames)]
    # Cut just before the summary: every message is still there.
    assert len(frames) == 400


def test_concurrent_writers_lose_nothing(tmp_path):
    path = tmp_path / "flight.mcap"
    with FlightRecorder(path, chunk_size=4096, flush_interval_s=0.05) as rec:
        def run(vid):
            for k in range(300):
                rec.mavlink(vid, "rx", k.to_bytes(2, "little"), k)
                rec.position(vid, k, [k, 0, 0])

        threads = [threading.Thread(target=run, args=(f"uav{i}",)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    flight = read_flight(path)
    for i in range(4):
        assert [f for _, f in flight.mavlink[f"uav{i}"]["rx"]] == [k.to_bytes(2, "little") for k in range(300)]
        assert flight.vehicles[f"uav{i}"].position_m[:, 0].tolist() == list(range(300))


RECORDER_CHILD = """
import sys, time
from groundstation.recording import FlightRecorder, read_plan_mcap
# Chunks far larger than a second of data: only the once-a-second flush puts them on disk.
rec = FlightRecorder(sys.argv[1], read_plan_mcap(sys.argv[2]), chunk_size=4 << 20, flush_interval_s=1.0)
print("recording", flush=True)
k = 0
while True:
    t = time.time_ns()
    rec.mavlink("uav1", "rx", k.to_bytes(8, "little") + bytes(24), t)
    if k % 4 == 0:
        rec.position("uav1", t, [k * 1e-3, 0.0, 1.5], setpoint_enu_m=[k * 1e-3, 0.0, 1.5])
    k += 1
    time.sleep(0.001)
"""


def test_kill_9_mid_recording_loses_at_most_about_the_last_second(tmp_path):
    write_plan_mcap(tmp_path / "plan.mcap", crossing_plan())
    path = tmp_path / "flight.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = subprocess.Popen([sys.executable, "-c", RECORDER_CHILD, str(path), str(tmp_path / "plan.mcap")],
                             cwd=REPO, env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "recording"
        time.sleep(3.3)
        killed_ns = time.time_ns()
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(timeout=10) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
        child.stdout.close()

    flight = read_flight(path)
    assert flight.recovered is True
    assert flight.bytes_read <= flight.bytes_total == path.stat().st_size
    assert flight.plan is not None and flight.plan.ids == ["uav1", "uav2", "uav3"]
    frames = flight.mavlink["uav1"]["rx"]
    counters = [int.from_bytes(f[:8], "little") for _, f in frames]
    assert counters == list(range(len(counters)))  # a gap-free prefix of what was written
    assert len(counters) > 500
    lost_s = (killed_ns - frames[-1][0]) / 1e9
    assert lost_s < 1.5, f"the last {lost_s:.2f} s before the kill were lost"
    track = flight.vehicles["uav1"]
    assert len(track.t_s) >= len(counters) // 4 - 1
    assert np.all(np.diff(track.t_s) > 0) and track.t_s[0] >= 0
