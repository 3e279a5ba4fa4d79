"""The abort policy: a silent vehicle, Ctrl-C or a vehicle straying from its setpoint brakes
everyone to a hold; then the others land (``--abort land``) or hold (``--abort hold``), the reason
names the vehicle and ``gs upload`` exits 4 with a finished recording.

``gs upload`` runs as a subprocess where the behaviour under test is the command's (exit codes,
signals).
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from support.flying import FAST, HOST, free_base, landed, lanes_plan, start_upload, wait_until_mid_plan

from groundstation.errors import FlightAborted
from groundstation.mavlink.flight import FlightOptions, fly, resolve_links
from groundstation.recording import read_flight
from groundstation.sim.fleet import SimFleet


def test_silent_vehicle_makes_the_others_hold_and_land_and_upload_exits_4(tmp_path):
    base = free_base(130, "px4")
    plan = lanes_plan()
    # uav2 goes silent 5.5 s after it is armed: climb 1.2 m, 1.5 s of setpoints before OFFBOARD,
    # 1.5 s lead: the plan runs from about 4.5 s to 7.5 s after arming
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, silence=["uav2@5.5"]) as sim:
        proc = start_upload(tmp_path, plan, base)
        out, err = proc.communicate(timeout=90)
        others = ["uav1", "uav3", "uav4"]
        assert landed(sim, others), err
    assert proc.returncode == 4, err
    assert "uav2" in err.splitlines()[-1] and "silent" in err.splitlines()[-1]
    flight = read_flight(tmp_path / "flight.mcap")
    aborts = [e for e in flight.events if e.kind == "abort"]
    assert aborts and aborts[0].vehicle_id == "uav2"
    t_abort = aborts[0].t_ns
    start = next(e for e in flight.events if e.kind == "start")
    assert start.t_ns < t_abort  # it happened in flight
    landing = {e.vehicle_id for e in flight.events if e.kind == "land" and e.t_ns > t_abort}
    assert landing == set(others)
    # between the abort and the landing, the others were sent holds: position setpoints at rest
    from groundstation.wire import mavlink2

    parser = mavlink2.MAVLink(None)
    held = 0
    for t_ns, frame in flight.mavlink["uav1"]["tx"]:
        if t_ns > t_abort + 200_000_000:
            msg = parser.parse_buffer(frame)[0]
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                assert (msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz) == (0, 0, 0, 0, 0, 0)
                held += 1
    assert held > 5
    assert "ABORTED" in out and "uav2" in out  # the report still prints


def test_sigint_runs_the_abort_and_leaves_a_finished_recording(tmp_path):
    base = free_base(140, "px4")
    plan = lanes_plan(duration_s=6.0)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST) as sim:
        proc = start_upload(tmp_path, plan, base)
        wait_until_mid_plan(sim, plan, proc)  # about 1.4 s into the 6 s plan
        assert proc.poll() is None, "the upload ended before it could be interrupted"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        assert landed(sim, plan.ids)
        assert all(not s.armed or s.landed_state == 1 for s in sim.snapshot())
    assert proc.returncode == 4, err
    assert "interrupted" in err.splitlines()[-1]
    flight = read_flight(tmp_path / "flight.mcap")
    assert not flight.recovered  # closed properly: footer and summary written
    assert any(e.kind == "abort" and "interrupted" in e.message for e in flight.events)
    assert {e.vehicle_id for e in flight.events if e.kind == "land"} == set(plan.ids)


def test_a_straying_vehicle_aborts_and_with_abort_hold_everyone_brakes_and_holds():
    base = free_base(220, "px4")
    plan = lanes_plan()
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST) as sim:
        with pytest.raises(FlightAborted) as e:
            fly(
                plan,
                resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                FlightOptions(max_tracking_error_m=0.02, abort="hold", **FAST),
            )
        time.sleep(0.5)
        snap = sim.snapshot()
    assert "strayed" in str(e.value) and "--max-tracking-error 0.02" in str(e.value)
    report = e.value.report
    assert report.aborted and any(v.id in str(e.value) for v in report.vehicles)
    # braked and left in the autopilot's own hold, in the air, nowhere near the goals yet
    assert all(s.mode == "AUTO.LOITER" and s.armed and s.landed_state == 2 for s in snap)
    assert all(abs(s.velocity_enu_mps).max() < 0.3 for s in snap)
    goals = plan.positions_m()[:, -1]
    assert all(np.linalg.norm(s.position_enu_m - g) > 1.0 for s, g in zip(snap, goals))
