"""Faults as figures (docs/reliability.md): whole flights on the loopback simulator with a bad link
on every vehicle (20 % loss, 300 ms latency spikes, duplicated and reordered datagrams), and
with one vehicle's link lost mid-plan. Separation is measured on the simulator's ground truth,
not on the telemetry the faults delay; the time to a safe state is measured from the fault.

Each test prints one ``FIGURES`` line (``pytest -s``): what the table in docs/reliability.md holds.
"""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import pytest
from support.flying import FAST, HOST, RADIUS_M, SIM_TRACKING_TOLERANCE_M, free_base, lanes_plan

from groundstation.errors import FlightAborted
from groundstation.mavlink.flight import FlightOptions, fly, resolve_links
from groundstation.recording import FlightRecorder, read_flight
from groundstation.sim.faults import LinkShape
from groundstation.sim.fleet import SimFleet

BAD_LINK = dict(loss=0.2, shape=LinkShape(duplicate=0.05, reorder=0.05, spike_ms=300.0, spike_rate_hz=0.5))
#: A safe state: on the ground, or holding / landing / returning under the autopilot's own control.
SAFE_MODES = {"AUTO.LOITER", "AUTO.LAND", "AUTO.RTL", "LOITER", "LAND", "RTL", "BRAKE"}


class Truth(threading.Thread):
    """Samples the simulator's ground truth every 10 ms: the closest approach of any two vehicles
    (in the air), and when each vehicle first reached a safe state after the first link died."""

    def __init__(self, sim: SimFleet):
        super().__init__(daemon=True)
        self.sim = sim
        self.stop = threading.Event()
        self.closest_m = np.inf
        self.since: float | None = None
        self.safe_at: dict[str, float] = {}
        self.landed_at: dict[str, float] = {}
        self.link_down_at: dict[str, float] = {}

    def run(self) -> None:
        while not self.stop.is_set():
            now = time.monotonic()
            snap = self.sim.snapshot()
            flying = [s for s in snap if s.armed and s.position_enu_m[2] > 0.3]
            for a, b in itertools.combinations(flying, 2):
                self.closest_m = min(self.closest_m, float(np.linalg.norm(a.position_enu_m - b.position_enu_m)))
            for s in snap:
                if s.link_down:
                    self.link_down_at.setdefault(s.vehicle_id, now)
                    self.since = self.since or now
                if self.since is not None:
                    landed = s.landed_state == 1 or not s.armed
                    if landed:
                        self.landed_at.setdefault(s.vehicle_id, now)
                    if landed or s.mode in SAFE_MODES:
                        self.safe_at.setdefault(s.vehicle_id, now)
            time.sleep(0.01)


@pytest.mark.parametrize("autopilot, base", [("px4", 192), ("ardupilot", 196)])
def test_a_bad_link_on_every_vehicle_flies_safely(tmp_path, autopilot, base):
    """20 % loss, 300 ms spikes at 0.5 Hz per vehicle, 5 % duplicates, 5 % reordered: the flight
    completes (or the watchdog aborts it, and everyone lands) with the separation kept."""
    plan = lanes_plan()
    base = free_base(base, autopilot)
    with SimFleet(plan.mission, autopilot=autopilot, instance_base=base, host=HOST, seed=11, **BAD_LINK) as sim:
        truth = Truth(sim)
        truth.start()
        links = resolve_links(plan, autopilot_ports=autopilot, instance_base=base, host=HOST)
        t0 = time.monotonic()
        aborted = None
        with FlightRecorder(tmp_path / "flight.mcap", plan) as rec:
            try:
                report = fly(plan, links, FlightOptions(**FAST), recorder=rec)
            except FlightAborted as e:
                aborted, report = str(e), e.report  # type: ignore[attr-defined]
        took = time.monotonic() - t0
        deadline = time.monotonic() + 30
        while not all(s.landed_state == 1 for s in sim.snapshot()) and time.monotonic() < deadline:
            time.sleep(0.1)
        landed = all(s.landed_state == 1 for s in sim.snapshot())
        truth.stop.set()
        truth.join(1)
        counts = dict(sim.faults.counts)
        dropped = sim.stats.packets_dropped_out + sim.stats.messages_dropped_in
    assert landed, aborted
    assert truth.closest_m >= RADIUS_M - SIM_TRACKING_TOLERANCE_M, truth.closest_m
    if aborted is not None:  # only the watchdog may abort, and only for what it watches
        assert "silent" in aborted or "strayed" in aborted, aborted
    else:
        assert all(v.goal_error_m < 0.3 for v in report.vehicles), report.vehicles
    flight = read_flight(tmp_path / "flight.mcap")
    assert not flight.recovered and flight.plan is not None
    assert all(len(flight.mavlink[v]["rx"]) > 50 for v in plan.ids)
    # data lost: none. Every frame the ground station took from a vehicle is in the recording
    recorded = sum(len(flight.mavlink[v]["rx"]) for v in plan.ids)
    assert recorded == report.stream.rx_frames - report.stream.rx_rejected.unknown_system
    assert counts["duplicated"] > 0 and counts["reordered"] > 0 and counts["spikes"] > 0 and dropped > 0
    print(
        f"\nFIGURES bad-link {autopilot}: {'aborted: ' + aborted if aborted else 'completed'} in {took:.1f} s; "
        f"ground-truth closest {truth.closest_m:.3f} m (R {RADIUS_M}); "
        f"max tracking {max(v.max_tracking_error_m or 0 for v in report.vehicles):.3f} m; "
        f"goal error max {max(v.goal_error_m or 0 for v in report.vehicles):.3f} m; "
        f"faults {counts}, {dropped} lost; ground station refused {report.stream.rx_rejected.describe()}; "
        f"rx frames recorded {sum(len(flight.mavlink[v]['rx']) for v in plan.ids)}; "
        f"recording recovered={flight.recovered}"
    )


def test_one_vehicle_link_lost_mid_plan_brakes_everyone_and_all_reach_a_safe_state(tmp_path):
    """uav2's link dies mid-plan (``--silence``): after ``--link-timeout`` the watchdog brakes
    everyone to a hold and the others land; uav2, alone, takes its own offboard-loss failsafe."""
    base = free_base(200, "px4")
    plan = lanes_plan()
    opts = FlightOptions(**FAST)
    mono_to_wall_s = time.time() - time.monotonic()
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, silence=["uav2@5.5"]) as sim:
        truth = Truth(sim)
        truth.start()
        links = resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST)
        with FlightRecorder(tmp_path / "flight.mcap", plan) as rec:
            with pytest.raises(FlightAborted) as e:
                fly(plan, links, opts, recorder=rec)
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline and len(truth.landed_at) < 4:
            time.sleep(0.1)
        truth.stop.set()
        truth.join(1)
    t_fault = truth.link_down_at["uav2"]
    assert "uav2" in str(e.value) and "silent" in str(e.value)
    flight = read_flight(tmp_path / "flight.mcap")
    assert not flight.recovered
    abort = next(ev for ev in flight.events if ev.kind == "abort")
    start = next(ev for ev in flight.events if ev.kind == "start")
    assert start.t_ns < abort.t_ns
    to_safe = {vid: t - t_fault for vid, t in truth.safe_at.items()}
    to_landed = {vid: t - t_fault for vid, t in truth.landed_at.items()}
    assert set(to_safe) == set(plan.ids), to_safe
    others = ["uav1", "uav3", "uav4"]
    to_abort = abort.t_ns / 1e9 - mono_to_wall_s - t_fault
    # the watchdog braked everyone within the link timeout (+ its 100 ms period and some slack) ...
    assert opts.link_timeout_s - 0.05 < to_abort < opts.link_timeout_s + 0.4, to_abort
    # ... and the others were in the autopilot's land mode within a second of that
    assert all(to_safe[v] < to_abort + 1.5 for v in others), to_safe
    assert all(v in to_landed and to_landed[v] < 20.0 for v in others), to_landed
    assert truth.closest_m >= RADIUS_M - SIM_TRACKING_TOLERANCE_M, truth.closest_m
    assert {ev.vehicle_id for ev in flight.events if ev.kind == "land" and ev.t_ns > abort.t_ns} == set(others)
    print(
        f"\nFIGURES link-lost: abort '{abort.message}' {to_abort:.2f} s after the link died; "
        "time to safe state (autopilot hold/land/RTL, or landed) "
        + ", ".join(f"{v} {to_safe[v]:.2f} s" for v in plan.ids)
        + "; landed after "
        + ", ".join(f"{v} {to_landed[v]:.1f} s" for v in plan.ids if v in to_landed)
        + f"; ground-truth closest {truth.closest_m:.3f} m; recording recovered={flight.recovered}, "
        f"{flight.message_count} messages"
    )
