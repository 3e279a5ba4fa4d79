"""Flight recordings: read back completely, raw MAVLink channels, on disk within a second, readable
when cut anywhere or when the recorder is killed with kill -9."""

from __future__ import annotations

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
from support.plans import assert_same_bits, crossing_plan

from groundstation.recording import FlightRecorder, read_flight, write_plan_mcap

REPO = Path(__file__).resolve().parents[2]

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
                rec.position(
                    vid, t + 2, [k * 0.1, i, 1.5], velocity_enu_mps=[5.0, 0, 0], setpoint_enu_m=[k * 0.1 + 0.05, i, 1.5]
                )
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
        ("arm", "uav1", "armed"),
        ("land", None, "all landed"),
    ]
    assert flight.events[0].data == {"mode": "GUIDED"}
    assert flight.message_counts["/mavlink/uav1/rx"] == 50
    assert flight.message_counts["/vehicles/uav1/pose"] == 50


def test_mavlink_channels_are_raw_mavlink2_without_schema(tmp_path):
    with FlightRecorder(tmp_path / "flight.mcap") as rec:
        rec.mavlink("uav1", "rx", b"\xfd\x01", 5)
        rec.mavlink("uav1", "tx", b"\xfd\x02", 6)
    with open(tmp_path / "flight.mcap", "rb") as f:
        got = [
            (c.topic, c.message_encoding, c.schema_id, m.log_time, m.data)
            for s, c, m in make_reader(f).iter_messages(topics=["/mavlink/uav1/rx", "/mavlink/uav1/tx"])
        ]
    assert got == [
        ("/mavlink/uav1/rx", "mavlink2", 0, 5, b"\xfd\x01"),
        ("/mavlink/uav1/tx", "mavlink2", 0, 6, b"\xfd\x02"),
    ]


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
        assert frames == full[: len(frames)]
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
    child = subprocess.Popen(
        [sys.executable, "-c", RECORDER_CHILD, str(path), str(tmp_path / "plan.mcap")],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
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
