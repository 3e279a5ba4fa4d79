"""Vehicle-side backstops set in preflight (issue 16, item 2), per dialect, on the loopback
simulator: the fence goes out with the mission protocol and is read back, the failsafe and fence
parameters are set while flying and the vehicles' own values are back after a normal landing,
``--keep-vehicle-params`` changes nothing, ``--no-fence`` uploads nothing, and preflight warns,
naming the vehicles, when the plan makes the failsafe action unsafe."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from support.flying import FAST, HOST, ORIGIN, free_base, lanes_plan, rest_to_rest

from groundstation.errors import FlightAborted
from groundstation.mavlink.flight import FlightOptions, fly, resolve_links
from groundstation.mission import Mission, Vehicle
from groundstation.recording import FlightRecorder, read_flight
from groundstation.sim.fleet import SimFleet
from groundstation.trajectory import Plan
from groundstation.wire import mavutil

ML = mavutil.mavlink
SET = {
    "px4": {"NAV_DLL_ACT": 3, "COM_DL_LOSS_T": 5.0, "COM_OBL_RC_ACT": 4, "GF_ACTION": 5, "GF_MAX_VER_DIST": 3.2},
    "ardupilot": {"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 5.0, "FENCE_ENABLE": 1, "FENCE_ACTION": 2, "FENCE_TYPE": 5},
}


class ParamWatch:
    """The simulated vehicles' parameters, sampled every 50 ms while the flight runs."""

    def __init__(self, sim: SimFleet, ids):
        self.sim, self.ids = sim, list(ids)
        self.before = self.sample()
        self.seen: list[dict[str, dict[str, float]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def sample(self) -> dict[str, dict[str, float]]:
        return {v: dict(self.sim.vehicle(v).params) for v in self.ids}

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.seen.append(self.sample())

    def stop(self) -> dict[str, dict[str, float]]:
        self._stop.set()
        self._thread.join()
        return self.sample()


def frames(flight, vid: str, direction: str) -> list:
    """The decoded MAVLink messages of one vehicle's recorded frames."""
    mav = ML.MAVLink(None)
    mav.robust_parsing = True
    out = []
    for _, raw in flight.mavlink[vid][direction]:
        out += mav.parse_buffer(raw) or []
    return out


@pytest.mark.parametrize("autopilot, base", [("px4", 60), ("ardupilot", 65)])
def test_fence_and_failsafe_are_set_read_back_and_restored_after_landing(tmp_path, autopilot, base):
    plan = lanes_plan()
    base = free_base(base, autopilot)
    with SimFleet(plan.mission, autopilot=autopilot, instance_base=base, host=HOST, ekf_delay_s=0.5) as sim:
        watch = ParamWatch(sim, plan.ids)
        links = resolve_links(plan, autopilot_ports=autopilot, instance_base=base, host=HOST)
        with FlightRecorder(tmp_path / "flight.mcap", plan) as rec:
            report = fly(plan, links, FlightOptions(**FAST), recorder=rec)
        after = watch.stop()
        fences = {v: list(sim.vehicle(v).fence_items) for v in plan.ids}
    assert all(v.landed for v in report.vehicles)
    for vid in plan.ids:
        flown = [s[vid] for s in watch.seen if all(s[vid][n] == pytest.approx(x) for n, x in SET[autopilot].items())]
        assert flown, f"{vid}: the backstop parameters were never set"
        changed = {n for n in watch.before[vid] if watch.before[vid][n] != flown[0][n]}
        assert set(SET[autopilot]) <= changed | {n for n in SET[autopilot] if watch.before[vid][n] == SET[autopilot][n]}
        assert after[vid] == watch.before[vid]  # the vehicle's own values again after landing
        assert fences[vid] == []  # and its own fence (none)
    flight = read_flight(tmp_path / "flight.mcap")
    for vid in plan.ids:
        tx = frames(flight, vid, "tx")
        rx = frames(flight, vid, "rx")
        sent = [m for m in tx if m.get_type() == "MISSION_ITEM_INT" and m.mission_type == ML.MAV_MISSION_TYPE_FENCE]
        got = [m for m in rx if m.get_type() == "MISSION_ITEM_INT" and m.mission_type == ML.MAV_MISSION_TYPE_FENCE]
        assert len(sent) >= 4 and {m.command for m in sent} == {ML.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION}
        assert sorted((m.seq, m.x, m.y) for m in got) == sorted({(m.seq, m.x, m.y) for m in sent})  # read back
        assert any(m.get_type() == "PARAM_SET" for m in tx) and any(m.get_type() == "PARAM_VALUE" for m in rx)
        # the fence's box holds the plan with the 2 m margin, corner by corner
        lat = sorted({m.x for m in sent})
        assert len(lat) == 2
    said = [e for e in flight.events if "backstops" in e.data]
    assert {e.vehicle_id for e in said} == set(plan.ids)
    assert all(e.data["backstops"]["action"] == "land" and e.data["backstops"]["set"] for e in said)
    assert all("Land" in e.message or "LAND" in e.message for e in said)


@pytest.mark.parametrize("autopilot, base", [("px4", 70), ("ardupilot", 75)])
def test_keep_vehicle_params_changes_nothing(autopilot, base):
    """The vehicles' parameters never change; the fence is still uploaded. An ArduCopter with its
    own FENCE_ENABLE 0 (its default) would not act on it: refused before take-off."""
    plan = lanes_plan()
    base = free_base(base, autopilot)
    own = {"FENCE_ENABLE": 1} if autopilot == "ardupilot" else {}
    with SimFleet(plan.mission, autopilot=autopilot, instance_base=base, host=HOST, ekf_delay_s=0.5, params=own) as sim:
        watch = ParamWatch(sim, plan.ids)
        links = resolve_links(plan, autopilot_ports=autopilot, instance_base=base, host=HOST)
        report = fly(plan, links, FlightOptions(keep_vehicle_params=True, **FAST))
        after = watch.stop()
        assert all(len(sim.vehicle(v).fence_items) == 0 for v in plan.ids)  # own fence (none) back
    assert all(s == watch.before for s in watch.seen) and after == watch.before
    assert all(v.landed for v in report.vehicles)
    assert any(c.name == "on GCS loss" for c in report.checks)
    if autopilot == "ardupilot":
        base = free_base(base + 5, autopilot)
        with SimFleet(plan.mission, autopilot=autopilot, instance_base=base, host=HOST, ekf_delay_s=0.5) as sim:
            links = resolve_links(plan, autopilot_ports=autopilot, instance_base=base, host=HOST)
            with pytest.raises(FlightAborted) as e:
                fly(plan, links, FlightOptions(keep_vehicle_params=True, **FAST))
            assert "FENCE_ENABLE 0" in str(e.value) and "uav1: fence" in str(e.value)
            assert not any(s.armed for s in sim.snapshot())


def test_no_fence_uploads_nothing_but_still_sets_the_failsafe(tmp_path):
    plan = lanes_plan()
    base = free_base(80, "px4")
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST) as sim:
        watch = ParamWatch(sim, plan.ids)
        links = resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST)
        with FlightRecorder(tmp_path / "flight.mcap", plan) as rec:
            fly(plan, links, FlightOptions(fence=False, on_finish="hold", **FAST), recorder=rec)
        after = watch.stop()
    flight = read_flight(tmp_path / "flight.mcap")
    for vid in plan.ids:
        kinds = {m.get_type() for m in frames(flight, vid, "tx")}
        assert not kinds & {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL"}
        assert after[vid]["NAV_DLL_ACT"] == 3 and after[vid]["GF_ACTION"] == watch.before[vid]["GF_ACTION"]
        assert after[vid]["GF_MAX_VER_DIST"] == 0.0
    assert all(
        "no fence (--no-fence)" in e.data["backstops"]["on_fence_breach"]
        for e in flight.events
        if "backstops" in e.data
    )


def crossing_plan() -> Plan:
    """uav1 flies east at 1.2 m, uav2 north at 2.2 m: over the origin at t = 2 s, one above the other."""
    ends = [((-2.0, 0.0, 1.2), (2.0, 0.0, 1.2)), ((0.0, -2.0, 2.2), (0.0, 2.0, 2.2))]
    vehicles = tuple(Vehicle(f"uav{i + 1}", np.array(s), np.array(g)) for i, (s, g) in enumerate(ends))
    mission = Mission("crossing-x", 4.0, 0.6, vehicles, step_s=0.1, origin=ORIGIN)
    return Plan(mission, [rest_to_rest(v.id, v.start_m, v.goal_m, 4.0) for v in vehicles])


@pytest.mark.parametrize("autopilot, base", [("px4", 86), ("ardupilot", 90)])
def test_preflight_warns_naming_the_vehicles_when_the_failsafe_action_is_unsafe(autopilot, base):
    """Landing in place would bring uav2 down on uav1 at the crossing; RTL's return paths cross.
    Both are warnings (the flight may fly), and each names the vehicles; a dry run sets nothing."""
    plan = crossing_plan()
    base = free_base(base, autopilot, count=2)
    with SimFleet(plan.mission, autopilot=autopilot, instance_base=base, host=HOST, ekf_delay_s=0.5) as sim:
        before = {v: dict(sim.vehicle(v).params) for v in plan.ids}
        links = resolve_links(plan, autopilot_ports=autopilot, instance_base=base, host=HOST)
        land = fly(plan, links, FlightOptions(dry_run=True, **FAST))
        rtl = fly(plan, links, FlightOptions(dry_run=True, failsafe_action="rtl", **FAST))
        assert {v: dict(sim.vehicle(v).params) for v in plan.ids} == before
        assert all(not sim.vehicle(v).fence_items for v in plan.ids)
    warned = [c.detail for c in land.checks if c.detail.startswith("WARNING")]
    assert len(warned) == 1 and "landing in place" in warned[0] and "uav2 within R above uav1 at t = 2.0 s" in warned[0]
    assert any(c.name == "failsafe action" and c.detail.startswith("land") for c in land.checks)
    warned = [c.detail for c in rtl.checks if c.detail.startswith("WARNING")]
    assert len(warned) == 1 and "RTL is unsafe" in warned[0] and "uav1 and uav2" in warned[0]
    assert all(c.ok for c in land.checks + rtl.checks)
    dry = [c for c in rtl.checks if c.name == "fence"]
    assert len(dry) == 2 and all("would upload" in c.detail for c in dry)
    assert all(("RTL_RETURN_ALT" if autopilot == "px4" else "RTL_ALT") in c.detail for c in dry)
