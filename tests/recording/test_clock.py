"""The recording's clock (groundstation/clock.py): a step of the wall clock must not tear a
recording, and the recorder process must stamp its file on the flight process's clock."""

from __future__ import annotations

import time

from support.plans import crossing_plan

from groundstation import clock
from groundstation.mavlink.recorder_process import RecorderProcess
from groundstation.recording import read_flight


def test_a_wall_clock_step_does_not_move_the_recording_clock(monkeypatch):
    before = clock.wall_ns()
    real = time.time_ns
    monkeypatch.setattr(time, "time_ns", lambda: real() - 3_600_000_000_000)  # the clock steps back 1 h
    monkeypatch.setattr(time, "time", lambda: real() / 1e9 - 3600.0)
    time.sleep(0.05)
    after = clock.wall_ns()
    assert 0.04e9 < after - before < 1.0e9  # advanced by the monotonic clock, not stepped back
    assert abs(clock.wall_s() - after / 1e9) < 1.0


def test_the_recorder_process_stamps_its_file_on_the_flight_processes_clock(tmp_path, monkeypatch):
    """The child writes the file; its own wall clock may disagree with the parent's clock (a
    step since the parent started). The file's start and every record must be on the parent's."""
    shifted = clock.MONO_TO_WALL_NS - 7_200_000_000_000  # the parent's clock 2 h behind the child's
    monkeypatch.setattr(clock, "MONO_TO_WALL_NS", shifted)
    plan = crossing_plan()
    path = tmp_path / "flight.mcap"
    with RecorderProcess(path, plan) as rec:
        t = clock.wall_ns()
        rec.event(t, "info", None, "one")
        rec.position(plan.ids[0], t + 500_000_000, [0.0, 0.0, 1.0])
    flight = read_flight(path)
    assert flight.start_ns is not None
    assert abs(flight.start_ns - t) < 2e9  # not the child's own time.time_ns(), 2 h later
    (event,) = [e for e in flight.events if e.message == "one"]
    assert 0 <= event.t_ns - flight.start_ns < 2e9
    track = flight.vehicles[plan.ids[0]]
    assert 0.4 < track.t_s[0] < 2.5
