"""Flying plans against the loopback simulator: real sockets, real MAVLink 2 bytes, real MCAP files.

Every test starts its own ``SimFleet`` on its own instance range (ports 14540+n / 5760+10n and
system ids n+1 never collide between tests) on the loopback address ``HOST``, not 127.0.0.1, so
that a demo or a benchmark on the same machine cannot answer in its place. Each flies a short
hand-built plan: four vehicles in lanes 0.8 m apart, neighbours passing each other head-on,
T = 3 s. ``gs upload`` runs as a
subprocess where the behaviour under test is the command's (exit codes, signals, kill -9).
"""

from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest

from groundstation.errors import FlightAborted
from groundstation.mavlink.fleet import FlightOptions, fly, resolve_links
from groundstation.mavlink.setpoints import FleetSampler, FrameTransform
from groundstation.sim.fleet import SimFleet
from groundstation.mission import Mission, Origin, Vehicle
from groundstation.recording import FlightRecorder, read_flight, write_plan_mcap
from groundstation.trajectory import Plan

from support.flying import (FAST, HOST, ORIGIN, RADIUS_M, REPO, SIM_TRACKING_TOLERANCE_M, env,  # noqa: E402
                            free_base, gs, landed, lanes_plan)


# ---------------------------------------------------------------------------------------------
# Exact sampling and frames (no sockets)
# ---------------------------------------------------------------------------------------------

def test_fleet_sampler_equals_trajectory_sample_at_any_time():
    plan = lanes_plan()
    sampler = FleetSampler(plan)
    for t in np.linspace(0.0, plan.duration_s + 0.5, 397):
        p, v, a = sampler.sample(float(t))
        for i, tr in enumerate(plan.trajectories):
            ep, ev, ea = tr.sample(float(t))
            assert np.array_equal(p[i], ep) and np.array_equal(v[i], ev) and np.array_equal(a[i], ea)
            assert np.array_equal(sampler.position(i, float(t)), ep)
    p, v, a = sampler.sample(-1.0)  # before the start: at rest at the start, no feed-forward
    assert np.array_equal(p, plan.positions_m()[:, 0]) and not v.any() and not a.any()


def test_mission_enu_to_vehicle_ned_is_exact_on_wgs84():
    from groundstation import geo

    vehicle_origin = Origin(47.3990, 8.5470, 491.0)  # ~150 m away, 3 m higher
    tf = FrameTransform.between(ORIGIN, vehicle_origin)
    pts = np.array([[0.0, 0.0, 0.0], [3.0, -2.0, 1.5], [120.0, 80.0, 30.0]])
    for p in pts:
        assert np.allclose(tf.to_ned(p), geo.mission_enu_to_vehicle_ned(p, ORIGIN, vehicle_origin), atol=1e-6)
        assert np.allclose(tf.to_enu(tf.to_ned(p)), p, atol=1e-9)
    # a velocity is the difference of two nearby points
    p, v = pts[1], np.array([1.0, 2.0, -0.5])
    d = geo.mission_enu_to_vehicle_ned(p + 1e-3 * v, ORIGIN, vehicle_origin) - \
        geo.mission_enu_to_vehicle_ned(p, ORIGIN, vehicle_origin)
    assert np.allclose(tf.vector_to_ned(v), d / 1e-3, atol=1e-6)
    assert np.array_equal(FrameTransform.swap().to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])


# ---------------------------------------------------------------------------------------------
# Whole flights
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("autopilot, base, ekf_origin", [("px4", 100, "mission"), ("ardupilot", 110, "home")])
def test_four_vehicles_reach_their_goals_and_keep_apart(tmp_path, autopilot, base, ekf_origin):
    """ArduPilot flies with every vehicle's EKF origin at its own home, like separate SITLs: the
    setpoints must be converted into each vehicle's own local NED through WGS-84."""
    plan = lanes_plan()
    base = free_base(base, autopilot)
    with SimFleet(plan.mission, autopilot=autopilot, instance_base=base, host=HOST, ekf_delay_s=0.5,
                  ekf_origin=ekf_origin) as sim:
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
    with SimFleet(plan.mission, autopilot=autopilot, instance_base=base, host=HOST, loss=0.2, seed=7, ekf_delay_s=0.3) as sim:
        report = fly(plan, resolve_links(plan, autopilot_ports=autopilot, instance_base=base, host=HOST), FlightOptions(**FAST))
        assert sim.stats.packets_dropped_out > 100
    assert report.aborted is None
    assert all(v.goal_error_m < 0.2 for v in report.vehicles), report.format()


def _start_upload(tmp_path, plan, base, *extra):
    plan_file = tmp_path / "plan.mcap"
    write_plan_mcap(plan_file, plan)
    return subprocess.Popen(gs("upload", plan_file, "--autopilot-ports", "px4", "--instance-base", base, "--host", HOST,
                               "--record", tmp_path / "flight.mcap", "--status", "lines", "--start-lead", 1.5,
                               *extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(), cwd=REPO)


def _wait_until_mid_plan(sim: SimFleet, plan: Plan, proc, progress_m: float = 0.4,
                         timeout_s: float = 40.0) -> None:
    """Until every simulated vehicle has flown ``progress_m`` of its planned move (ground truth,
    not the mode: in OFFBOARD the upload may still be taking off or waiting for the start)."""
    starts, goals = plan.positions_m()[:, 0], plan.positions_m()[:, -1]
    unit = (goals - starts) / np.linalg.norm(goals - starts, axis=1, keepdims=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        p = np.array([s.position_enu_m for s in sim.snapshot()])
        if np.all(np.einsum("ij,ij->i", p - starts, unit) > progress_m):
            return
        time.sleep(0.02)
    raise AssertionError("the vehicles never got under way on the plan")


def test_silent_vehicle_makes_the_others_hold_and_land_and_upload_exits_4(tmp_path):
    base = free_base(130, "px4")
    plan = lanes_plan()
    # uav2 goes silent 5.5 s after it is armed: climb 1.2 m, 1.5 s of setpoints before OFFBOARD,
    # 1.5 s lead: the plan runs from about 4.5 s to 7.5 s after arming
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, silence=["uav2@5.5"]) as sim:
        proc = _start_upload(tmp_path, plan, base)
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
        proc = _start_upload(tmp_path, plan, base)
        _wait_until_mid_plan(sim, plan, proc)  # about 1.4 s into the 6 s plan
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


def test_kill_9_leaves_a_readable_recording(tmp_path):
    base = free_base(150, "px4")
    plan = lanes_plan(duration_s=6.0)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST) as sim:
        proc = _start_upload(tmp_path, plan, base)
        _wait_until_mid_plan(sim, plan, proc)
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


def test_a_straying_vehicle_aborts_and_with_abort_hold_everyone_brakes_and_holds():
    base = free_base(220, "px4")
    plan = lanes_plan()
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST) as sim:
        with pytest.raises(FlightAborted) as e:
            fly(plan, resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                FlightOptions(max_tracking_error_m=0.02, abort="hold", **FAST))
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


# ---------------------------------------------------------------------------------------------
# Signing
# ---------------------------------------------------------------------------------------------

KEY = bytes(range(32))


def test_signed_link_works_both_ways(tmp_path):
    """ArduPilot streams positions only when asked: a ready dry run proves our signed requests
    were accepted, and we accepted its signed telemetry."""
    base = free_base(160, "ardupilot")
    plan = lanes_plan()
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    with SimFleet(plan.mission, autopilot="ardupilot", instance_base=base, host=HOST, signing_key=KEY, ekf_delay_s=0.2):
        write_plan_mcap(tmp_path / "plan.mcap", plan)
        r = subprocess.run(gs("upload", tmp_path / "plan.mcap", "--autopilot-ports", "ardupilot",
                              "--instance-base", base, "--host", HOST, "--signing-key", key_file, "--dry-run", "--json"),
                           capture_output=True, text=True, env=env(), cwd=REPO, timeout=60)
    assert r.returncode == 0, r.stderr
    assert '"dry_run": true' in r.stdout and '"ok": false' not in r.stdout


@pytest.mark.parametrize("vehicle_key", [None, bytes(32 * [7])], ids=["unsigned", "wrong-key"])
def test_with_signing_unsigned_or_wrongly_signed_telemetry_is_dropped(tmp_path, vehicle_key):
    plan = lanes_plan()
    base = free_base(170 if vehicle_key is None else 175)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, signing_key=vehicle_key):
        with pytest.raises(FlightAborted) as e:
            fly(plan, resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                FlightOptions(heartbeat_timeout_s=2.0, status="off"), signing_key=KEY)
    text = str(e.value)
    assert "no heartbeat from uav1, uav2, uav3, uav4" in text
    assert "unsigned or wrongly signed" in text


# ---------------------------------------------------------------------------------------------
# Preflight, MAVSDK, demo
# ---------------------------------------------------------------------------------------------

def test_dry_run_fails_when_a_vehicle_is_not_below_its_start(tmp_path):
    base = free_base(180, "px4")
    plan = lanes_plan()
    moved = Mission("moved", plan.mission.duration_s, RADIUS_M,
                    (Vehicle("uav1", np.array([0.0, -1.2, 1.5]), plan.mission.vehicles[0].goal_m),
                     *plan.mission.vehicles[1:]), step_s=0.1, origin=ORIGIN)
    with SimFleet(moved, autopilot="px4", instance_base=base, host=HOST):  # uav1 stands 2 m from below its start
        with pytest.raises(FlightAborted) as e:
            fly(plan, resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                FlightOptions(dry_run=True, status="off"))
    assert "uav1: below start" in str(e.value)
    assert "uav2" not in str(e.value)
    failed = [c for c in e.value.report.checks if not c.ok]
    assert [(c.vehicle_id, c.name) for c in failed] == [("uav1", "below start")]


def test_missing_vehicle_is_named_and_exits_4(tmp_path):
    base = free_base(185, "px4")
    plan = lanes_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, vehicles=3):  # no uav4
        r = subprocess.run(gs("upload", tmp_path / "plan.mcap", "--autopilot-ports", "px4", "--instance-base", base,
                              "--host", HOST, "--heartbeat-timeout", 2, "--status", "off"),
                           capture_output=True, text=True, env=env(), cwd=REPO, timeout=60)
    assert r.returncode == 4
    last = r.stderr.strip().splitlines()[-1]
    assert "no heartbeat from uav4" in last and "uav1" not in last.split(":")[1]


def test_mavsdk_backend_flies_px4(tmp_path):
    base = free_base(190, "px4")
    plan = lanes_plan()
    from groundstation.mavlink.mavsdk_backend import fly_mavsdk

    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST):
        with FlightRecorder(tmp_path / "flight.mcap", plan) as rec:
            report = fly_mavsdk(plan, resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST),
                                FlightOptions(**FAST), recorder=rec)
    assert report.aborted is None
    assert all(v.goal_error_m < 0.2 and v.landed for v in report.vehicles), report.format()
    assert min(v.closest_approach_m for v in report.vehicles) >= RADIUS_M - SIM_TRACKING_TOLERANCE_M
    assert read_flight(tmp_path / "flight.mcap").vehicles["uav1"].t_ns.size > 50


def test_gs_demo_plans_flies_records_and_summarises(tmp_path):
    r = subprocess.run(gs("demo", "-o", tmp_path / "out", "--instance-base", free_base(200, "px4", count=5),
                          "--host", HOST),
                       capture_output=True, text=True, env=env(), cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "out" / "plan.mcap").stat().st_size > 0
    assert (tmp_path / "out" / "flight.mcap").stat().st_size > 0
    assert "closest approach flown" in r.stdout
    flight = read_flight(tmp_path / "out" / "flight.mcap")
    assert not flight.recovered and len(flight.plan.ids) == 5
