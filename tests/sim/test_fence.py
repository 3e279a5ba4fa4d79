"""The geofence in the simulator, per dialect: uploaded with the MAVLink mission protocol
(MAV_MISSION_TYPE_FENCE), downloaded back item for item, enabled by the dialect's parameters
(PARAM_SET answered with PARAM_VALUE), and a vehicle flown out of it by a ground station
triggers the breach action (land)."""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest
from support.sim_station import ML, POSITION_ONLY, Gcs, Sim, indices, mission, px4_mode

from groundstation.geo import enu_to_geodetic
from groundstation.mission import Origin
from groundstation.sim.ardupilot import AC_GUIDED, AC_LAND
from groundstation.sim.px4 import PX4_AUTO, PX4_AUTO_LAND, PX4_OFFBOARD

ORIGIN = Origin(47.3977, 8.5456, 488.0)
FENCE = ML.MAV_MISSION_TYPE_FENCE


def box_items(half_m: float) -> list[tuple[int, int]]:
    """(lat, lon) degE7 of a square of side 2 * half_m about the mission origin, counter-clockwise."""
    h = half_m
    lat, lon, _ = enu_to_geodetic(np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], float), ORIGIN)
    return [(int(round(a * 1e7)), int(round(b * 1e7))) for a, b in zip(lat, lon)]


def upload_fence(gcs: Gcs, corners: list[tuple[int, int]]):
    """The mission protocol's upload (GCS side); returns the vehicle's MISSION_ACK."""
    gcs.conn.mav.mission_count_send(gcs.target, 1, len(corners), FENCE)
    while True:
        m = gcs.wait(["MISSION_REQUEST_INT", "MISSION_ACK"], timeout=2.0)
        if m.get_type() == "MISSION_ACK":
            return m
        assert m.mission_type == FENCE
        lat, lon = corners[m.seq]
        gcs.conn.mav.mission_item_int_send(
            gcs.target, 1, m.seq, ML.MAV_FRAME_GLOBAL, ML.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            0, 1, len(corners), 0, 0, 0, lat, lon, 0.0, FENCE,
        )  # fmt: skip


def download_fence(gcs: Gcs) -> list:
    gcs.conn.mav.mission_request_list_send(gcs.target, 1, FENCE)
    count = gcs.wait("MISSION_COUNT", lambda m: m.mission_type == FENCE).count
    items = []
    for seq in range(count):
        gcs.conn.mav.mission_request_int_send(gcs.target, 1, seq, FENCE)
        items.append(gcs.wait("MISSION_ITEM_INT", lambda m, seq=seq: m.seq == seq))
    gcs.conn.mav.mission_ack_send(gcs.target, 1, ML.MAV_MISSION_ACCEPTED, FENCE)
    return items


def set_param(gcs: Gcs, name: str, value: float, int32: bool, bytewise: bool) -> float:
    """PARAM_SET; returns the value of the PARAM_VALUE the vehicle answers with (decoded)."""
    wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if int32 and bytewise else float(value)
    ptype = ML.MAV_PARAM_TYPE_INT32 if int32 else ML.MAV_PARAM_TYPE_REAL32
    gcs.conn.mav.param_set_send(gcs.target, 1, name.encode(), wire, ptype)
    m = gcs.wait("PARAM_VALUE", lambda m: m.param_id == name)
    if int32 and bytewise:
        return float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
    return float(m.param_value)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_fence_uploads_with_the_mission_protocol_and_reads_back(autopilot):
    k = indices()
    with Sim(mission([0, 0, 1], origin=ORIGIN), autopilot=autopilot, instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet)
        corners = box_items(3.0)
        ack = upload_fence(gcs, corners)
        assert ack.type == ML.MAV_MISSION_ACCEPTED and ack.mission_type == FENCE
        items = download_fence(gcs)
        assert [(m.x, m.y) for m in items] == corners
        assert all(m.command == ML.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION and m.param1 == 4 for m in items)
        assert len(fleet.vehicle("uav1").fence_items) == 4
        # a mission (type 0) is still refused, and its list is still empty
        gcs.conn.mav.mission_count_send(gcs.target, 1, 1, ML.MAV_MISSION_TYPE_MISSION)
        assert gcs.wait("MISSION_ACK").type == ML.MAV_MISSION_UNSUPPORTED
        gcs.conn.mav.mission_request_list_send(gcs.target, 1, ML.MAV_MISSION_TYPE_MISSION)
        assert gcs.wait("MISSION_COUNT", lambda m: m.mission_type == 0).count == 0
        # clearing the fence empties it
        gcs.conn.mav.mission_clear_all_send(gcs.target, 1, FENCE)
        assert gcs.wait("MISSION_ACK").type == ML.MAV_MISSION_ACCEPTED
        assert download_fence(gcs) == [] and fleet.vehicle("uav1").fence_items == []
        gcs.close()


def _take_off_px4(gcs: Gcs, send) -> None:
    for _ in range(12):
        send()
        time.sleep(0.1)
    assert gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD).result == ML.MAV_RESULT_ACCEPTED
    assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED


def _take_off_ardupilot(gcs: Gcs, send) -> None:
    for msgid in (ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
        assert gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 50_000).result == ML.MAV_RESULT_ACCEPTED
    gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
    assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
    assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5).result == ML.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_vehicle_flown_out_of_the_fence_lands(autopilot):
    """The fence is a 6 m square about the vehicle; the ground station flies it 6 m east: on
    crossing the edge (3 m) the dialect's breach action (land: GF_ACTION 5, FENCE_ACTION 2) takes
    over, while the ground station keeps streaming the setpoint outside."""
    k = indices()
    px4 = autopilot == "px4"
    with Sim(mission([0, 0, 1], origin=ORIGIN), autopilot=autopilot, instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet)
        assert upload_fence(gcs, box_items(3.0)).type == ML.MAV_MISSION_ACCEPTED
        if px4:
            assert set_param(gcs, "GF_ACTION", 5, int32=True, bytewise=True) == 5
            assert set_param(gcs, "GF_MAX_VER_DIST", 10.0, int32=False, bytewise=True) == 10.0
        else:
            for name, value in (("FENCE_ENABLE", 1), ("FENCE_TYPE", 5), ("FENCE_ACTION", 2)):
                assert set_param(gcs, name, value, int32=True, bytewise=False) == value
            assert set_param(gcs, "FENCE_ALT_MAX", 10.0, int32=False, bytewise=False) == 10.0
        target = [(0.0, 0.0, -1.5)]

        def send():
            gcs.setpoint(target[0], mask=POSITION_ONLY)

        (_take_off_px4 if px4 else _take_off_ardupilot)(gcs, send)
        gcs.wait("LOCAL_POSITION_NED", lambda m: m.z < -1.3, timeout=6.0, during=send)
        assert fleet.vehicle("uav1").fw.mode_name in ("OFFBOARD", "GUIDED")  # inside: flies on
        target[0] = (0.0, 6.0, -1.5)  # north 0, east 6 m: out through the east edge
        text = gcs.wait("STATUSTEXT", lambda m: "ence" in m.text, timeout=8.0, during=send).text
        east = fleet.snapshot()[0].position_enu_m[0]
        assert 3.0 <= east < 3.6, east  # at the edge (checked at 20 Hz), not at the setpoint
        hb = gcs.fresh_heartbeat()
        assert (px4_mode(hb) == (PX4_AUTO, PX4_AUTO_LAND)) if px4 else (hb.custom_mode == AC_LAND), text
        gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == ML.MAV_LANDED_STATE_ON_GROUND, 8.0, send)
        assert math.isclose(fleet.snapshot()[0].position_enu_m[0], east, abs_tol=0.5)  # landed in place
        gcs.close()
