"""``gs upload --record`` killed with SIGKILL mid-flight still leaves a readable recording: the
recorder process finishes the file when its input closes."""

from __future__ import annotations

import time

from support.flying import HOST, free_base, lanes_plan, start_upload, wait_until_mid_plan

from groundstation.recording import read_flight
from groundstation.sim.fleet import SimFleet


def test_kill_9_leaves_a_readable_recording(tmp_path):
    base = free_base(150, "px4")
    plan = lanes_plan(duration_s=6.0)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST) as sim:
        proc = start_upload(tmp_path, plan, base)
        wait_until_mid_plan(sim, plan, proc)
        killed_ns = time.time_ns()
        proc.kill()
        proc.communicate(timeout=10)
    flight = read_flight(tmp_path / "flight.mcap")
    # the recorder process saw its input close and finished the file (a crash of the recorder
    # itself would leave it without footer: read_flight reads that too, tests/test_recording.py)
    assert flight.plan is not None and flight.bytes_read > 0
    assert any(e.kind == "start" for e in flight.events)
    assert all(len(flight.mavlink[v]["rx"]) > 50 and len(flight.mavlink[v]["tx"]) > 50 for v in plan.ids)
    # about the last second is lost (the recorder makes chunks durable once a second)
    t_last = max(tr.t_ns[-1] for tr in flight.vehicles.values())
    assert (killed_ns - t_last) / 1e9 < 1.5
