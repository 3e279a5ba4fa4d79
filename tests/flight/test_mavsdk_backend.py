"""``--backend mavsdk``: the same phases flown through MAVSDK complete a PX4 flight, over our own
sockets (MAVSDK on a raw connection): every frame both ways is recorded, each sent frame went to
the vehicle it names, and the backstops are set as with pymavlink."""

from __future__ import annotations

import random

import pytest
from support.flying import FAST, HOST, RADIUS_M, SIM_TRACKING_TOLERANCE_M, free_base, lanes_plan

from groundstation.mavlink.flight import FlightOptions, resolve_links
from groundstation.mavlink.mavsdk_backend import target_system
from groundstation.recording import FlightRecorder, read_flight
from groundstation.sim.fleet import SimFleet
from groundstation.wire import mavlink2 as M


def decoded(raws) -> list:
    mav = M.MAVLink(None)
    mav.robust_parsing = True
    out = []
    for _, raw in raws:
        out += [m for m in mav.parse_buffer(raw) or [] if m.get_type() != "BAD_DATA"]
    return out


def test_mavsdk_backend_flies_px4_and_records_every_frame(tmp_path):
    base = free_base(190, "px4")
    plan = lanes_plan()
    from groundstation.mavlink.mavsdk_backend import fly_mavsdk

    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, ekf_delay_s=0.5) as sim:
        before = {v: dict(sim.vehicle(v).params) for v in plan.ids}
        links = resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST)
        with FlightRecorder(tmp_path / "flight.mcap", plan) as rec:
            report = fly_mavsdk(plan, links, FlightOptions(**FAST), recorder=rec)
        after = {v: dict(sim.vehicle(v).params) for v in plan.ids}
    assert report.aborted is None
    assert all(v.goal_error_m < 0.2 and v.landed for v in report.vehicles), report.format()
    assert min(v.closest_approach_m for v in report.vehicles) >= RADIUS_M - SIM_TRACKING_TOLERANCE_M
    flight = read_flight(tmp_path / "flight.mcap")
    assert flight.vehicles["uav1"].t_ns.size > 50
    for i, vid in enumerate(plan.ids):
        sysid = links[i].system_id
        rx, tx = decoded(flight.mavlink[vid]["rx"]), decoded(flight.mavlink[vid]["tx"])
        assert {m.get_srcSystem() for m in rx} == {sysid}
        assert sum(m.get_type() == "LOCAL_POSITION_NED" for m in rx) > 50
        setpoints = [m for m in tx if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
        assert len(setpoints) > 50 and {m.target_system for m in setpoints} == {sysid}
        assert any(m.get_type() == "HEARTBEAT" and m.type == M.MAV_TYPE_GCS for m in tx)  # MAVSDK's
        assert {getattr(m, "target_system", sysid) for m in tx} <= {sysid, 0}  # nothing meant for another
        # the backstops, through our links as with pymavlink: the fence uploaded, parameters set
        fence = [m for m in tx if m.get_type() == "MISSION_ITEM_INT" and m.mission_type == M.MAV_MISSION_TYPE_FENCE]
        assert len(fence) >= 4
        assert any(m.get_type() == "PARAM_SET" for m in tx) and any(m.get_type() == "PARAM_VALUE" for m in rx)
    changed = {v: {n: (before[v][n], x) for n, x in after[v].items() if before[v].get(n) != x} for v in plan.ids}
    assert not any(changed.values()), changed  # the vehicles' own values back after landing
    said = [e for e in flight.events if "backstops" in e.data]
    assert {e.vehicle_id for e in said} == set(plan.ids) and all(e.data["backstops"]["set"] for e in said)


@pytest.mark.parametrize("version", [1, 2])
def test_target_system_is_read_from_the_frame_of_every_message_that_has_one(version):
    """Every message with a ``target_system`` field, packed by pymavlink with random field values
    (MAVLink 2 drops trailing zeros: a zero target is still read as 0)."""
    rng = random.Random(version)
    mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
    if version == 1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    classes = [c for c in M.mavlink_map.values() if "target_system" in c.ordered_fieldnames]
    assert len(classes) > 50
    checked = 0
    for cls in classes:
        if version == 1 and cls.id > 255:
            continue
        for target in (rng.randrange(1, 256), 0):
            args = []
            for name, ftype, length in zip(
                cls.fieldnames,
                cls.fieldtypes,
                [cls.array_lengths[cls.ordered_fieldnames.index(n)] for n in cls.fieldnames],
            ):
                if name == "target_system":
                    args.append(target)
                elif ftype == "char":
                    args.append(b"x" * max(1, length // 2))
                elif length:
                    args.append([0] * length)
                else:
                    args.append(0)
            frame = cls(*args).pack(mav)
            assert target_system(frame) == target, cls.msgname
            checked += 1
    assert checked > 100
    heartbeat = mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
    assert target_system(heartbeat) is None and target_system(b"\x00junk") is None
