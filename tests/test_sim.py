"""The loopback simulator behaves like a PX4 / ArduCopter SITL to a real ground station.

Every test talks to the simulator over real sockets with real MAVLink 2 bytes: a pymavlink
connection as a ground station (``udpin:`` for PX4, ``tcp:`` for ArduPilot), and in one test an
independent implementation, MAVSDK. Each test uses its own vehicle indices, so ports and system
ids never collide.
"""

from __future__ import annotations



import functools
import itertools
import json
import socket
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from groundstation.wire import mavutil

from groundstation import geo
from groundstation.sim.fleet import DEFAULT_ORIGIN, SimFleet
from groundstation.sim.firmware import (
    AC_GUIDED, AC_LAND, AC_STABILIZE, PX4_AUTO, PX4_AUTO_LAND, PX4_AUTO_LOITER, PX4_OFFBOARD, px4_custom_mode)
from groundstation.signing_key import load_signing_key
from groundstation.mission import Limits, Mission, Origin, Vehicle, load_mission

ML = mavutil.mavlink
REPO = Path(__file__).resolve().parent.parent
NAN = math.nan

# type_masks (bit set = field ignored)
IGNORE_POS = 0b000000111
IGNORE_VEL = 0b000111000
IGNORE_ACC = 0b111000000
IGNORE_YAW = ML.POSITION_TARGET_TYPEMASK_YAW_IGNORE | ML.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
POSITION_ONLY = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW
VELOCITY_ONLY = IGNORE_POS | IGNORE_ACC | IGNORE_YAW
PVA = IGNORE_YAW

#: the tests' loopback address: DESIGN.md's ports, apart from other runs on 127.0.0.1 (the
#: machine may be shared; `gs sim --host` does the same)
HOST = "127.0.0.7"
Sim = functools.partial(SimFleet, host=HOST)
_next_index = itertools.count(20)


def _bindable(kind: int, host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind((host, port))
            return True
        except OSError:
            return False


def _free(k: int, host: str = HOST) -> bool:
    """Vehicle index k's ports are not in use (other runs may share this machine)."""
    return _bindable(socket.SOCK_DGRAM, host, 14540 + k) and _bindable(socket.SOCK_STREAM, host, 5760 + 10 * k)


def indices(n: int = 1) -> int:
    """First of ``n`` consecutive vehicle indices no other test uses and whose ports are free
    (ports 14540+k, 5760+10k; system id k+1)."""
    while True:
        first = next(_next_index)
        assert first + n <= 255, "out of vehicle indices"
        if all(_free(j) for j in range(first, first + n)):
            for _ in range(n - 1):
                next(_next_index)
            return first


def mission(*starts, origin=Origin(47.3977, 8.5456, 488.0), v_max=3.0, a_max=5.0) -> Mission:
    vehicles = tuple(Vehicle(f"uav{i + 1}", np.array(s, dtype=float), np.array(s, dtype=float))
                     for i, s in enumerate(starts))
    return Mission(name="test", duration_s=10.0, radius_m=0.5, vehicles=vehicles, origin=origin,
                   limits=Limits(velocity_max_mps=np.full(3, v_max), acceleration_max_mps2=np.full(3, a_max)))


class Gcs:
    """A minimal ground station on a real pymavlink connection to one simulated vehicle."""

    def __init__(self, fleet: SimFleet, i: int = 0, key: bytes | None = None, sysid: int = 255,
                 wait_heartbeat: bool = True):
        ep = fleet.endpoints()[i]
        self.target = ep.sysid
        self.conn = mavutil.mavlink_connection(ep.url, source_system=sysid, source_component=190)
        self.seen: dict[str, int] = {}  # every message type received from the vehicle, with counts
        self.texts: list[str] = []  # every STATUSTEXT
        self.last: dict = {}  # the latest message of each type
        self.conn.mav.set_callback(self._count)
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        if wait_heartbeat:
            self.wait(None)  # udpin: the first packet tells pymavlink where the vehicle is
            self.heartbeat = self.fresh_heartbeat()

    def _count(self, m) -> None:
        if m.get_srcSystem() == self.target:
            self.seen[m.get_type()] = self.seen.get(m.get_type(), 0) + 1
            self.last[m.get_type()] = m
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)

    def close(self) -> None:
        self.conn.close()

    def recv(self, types=None, timeout: float = 3.0):
        return self.conn.recv_match(type=types, blocking=True, timeout=timeout)

    def wait(self, types, cond=lambda m: True, timeout: float = 3.0, during=None):
        """The first message of ``types`` satisfying ``cond``; ``during()`` is called every 50 ms."""
        deadline = time.monotonic() + timeout
        next_call = 0.0
        while time.monotonic() < deadline:
            if during is not None and time.monotonic() >= next_call:
                during()
                next_call = time.monotonic() + 0.05
            m = self.conn.recv_match(type=types, blocking=True, timeout=0.02 if during else 0.2)
            if m is not None and m.get_srcSystem() == self.target and cond(m):
                if m.get_type() == "HEARTBEAT":
                    self.heartbeat = m
                return m
        raise AssertionError(f"no {types} satisfying the condition within {timeout} s")

    def command(self, command: int, *params: float, timeout: float = 2.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target, 1, command, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout)

    def fresh_heartbeat(self):
        """A HEARTBEAT sent on request now (MAV_CMD_REQUEST_MESSAGE), not the next 1 Hz one."""
        assert self.command(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_HEARTBEAT).result == 0
        return self.wait("HEARTBEAT", timeout=1.0)

    def send_heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def setpoint(self, ned=(NAN, NAN, NAN), vel=(NAN, NAN, NAN), acc=(NAN, NAN, NAN), mask=PVA,
                 frame=ML.MAV_FRAME_LOCAL_NED) -> None:
        self.conn.mav.set_position_target_local_ned_send(0, self.target, 1, frame, mask, *ned, *vel, *acc, 0.0, 0.0)

    def armed(self) -> bool:
        return bool(self.fresh_heartbeat().base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED)


def px4_mode(m) -> tuple[int, int]:
    return (m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF


def near(m, ned, tol: float) -> bool:
    return math.dist((m.x, m.y, m.z), ned) < tol


# ---------------------------------------------------------------------------------------------
# heartbeats, ports, identities
# ---------------------------------------------------------------------------------------------

def test_px4_vehicles_send_px4_heartbeats_on_their_own_ports_with_their_system_ids():
    k = indices(2)
    with Sim(mission([0, 0, 1.5], [2, 0, 1.5]), autopilot="px4", instance_base=k) as fleet:
        assert [e.url for e in fleet.endpoints()] == [f"udpin:{HOST}:{14540 + k}", f"udpin:{HOST}:{14541 + k}"]
        for i in range(2):
            gcs = Gcs(fleet, i)
            hb = gcs.heartbeat
            assert hb.get_srcSystem() == k + i + 1 and hb.get_srcComponent() == 1
            assert hb.autopilot == ML.MAV_AUTOPILOT_PX4 and hb.type == ML.MAV_TYPE_QUADROTOR
            assert hb.base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            assert not hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED
            assert hb.custom_mode == px4_custom_mode(PX4_AUTO, PX4_AUTO_LOITER) == 0x03040000  # Hold
            assert hb.system_status == ML.MAV_STATE_STANDBY
            assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
            hb = gcs.fresh_heartbeat()
            assert hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == ML.MAV_STATE_ACTIVE
            assert gcs.wait("HEARTBEAT", lambda m: m.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED, timeout=1.2)
            gcs.close()


def test_ardupilot_vehicle_serves_tcp_and_boots_in_stabilize():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0) as fleet:
        assert fleet.endpoints()[0].url == f"tcp:{HOST}:{5760 + 10 * k}"
        gcs = Gcs(fleet)
        hb = gcs.heartbeat
        assert hb.get_srcSystem() == k + 1
        assert hb.autopilot == ML.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == ML.MAV_TYPE_QUADROTOR
        assert hb.custom_mode == AC_STABILIZE and hb.base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED).result == 0
        hb = gcs.fresh_heartbeat()
        assert hb.custom_mode == AC_GUIDED and hb.base_mode & ML.MAV_MODE_FLAG_GUIDED_ENABLED
        gcs.close()


# ---------------------------------------------------------------------------------------------
# ArduCopter specifics
# ---------------------------------------------------------------------------------------------

def test_ardupilot_streams_nothing_but_heartbeat_timesync_home_origin_until_asked():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet, wait_heartbeat=False)  # says nothing: TCP needs no first packet
        deadline = time.monotonic() + 1.2
        while time.monotonic() < deadline:
            gcs.recv(timeout=0.2)
        seen = gcs.seen
        assert set(seen) <= {"HEARTBEAT", "TIMESYNC", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"}, seen
        assert {"HEARTBEAT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"} <= set(seen)

        ack = gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)  # 10 Hz
        assert ack.result == ML.MAV_RESULT_ACCEPTED
        gcs.wait("LOCAL_POSITION_NED", timeout=1.0)
        first = last = gcs.wait("LOCAL_POSITION_NED")
        count = 0
        while last.time_boot_ms - first.time_boot_ms < 1000:
            last = gcs.wait("LOCAL_POSITION_NED")
            count += 1
        assert 9 <= count <= 11  # 10 Hz by the vehicle's own clock (+-1: a tick of send jitter)

        assert gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1).result == 0
        while gcs.recv("LOCAL_POSITION_NED", timeout=0.05) is not None:
            pass
        assert gcs.recv("LOCAL_POSITION_NED", timeout=0.4) is None
        gcs.close()


def test_ardupilot_refuses_to_arm_until_its_position_estimate_is_ready():
    """Like ArduPilot SITL, the vehicle boots when its first TCP client connects, so the
    estimate's delay counts from the connection, not from the start of the sim."""
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=1.0) as fleet:
        time.sleep(1.2)
        gcs = Gcs(fleet)
        booted = fleet.vehicle("uav1").boot_time
        assert booted - fleet.start_time > 1.1
        ack = gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result in (ML.MAV_RESULT_FAILED, ML.MAV_RESULT_DENIED)
        assert "Arm: Need Position Estimate" in gcs.texts
        assert not gcs.armed()
        time.sleep(max(0.0, 1.1 - (time.monotonic() - booted)))
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        assert gcs.armed()
        gcs.close()


def test_ardupilot_disarms_itself_when_armed_and_not_taking_off():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0,
                  params={"DISARM_DELAY": 1}) as fleet:
        gcs = Gcs(fleet)
        gcs.conn.mav.param_request_read_send(gcs.target, 1, b"DISARM_DELAY", -1)
        assert gcs.wait("PARAM_VALUE").param_value == 1
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        armed_at = time.monotonic()
        assert gcs.armed()
        gcs.wait("STATUSTEXT", lambda m: "isarm" in m.text, timeout=3.0)
        assert 0.9 < time.monotonic() - armed_at < 1.3
        assert not gcs.armed()
        gcs.close()


def test_ardupilot_repeated_guided_does_not_cut_a_takeoff_short():
    """As Copter::set_mode: a request for the mode it is already in changes nothing (a ground
    station re-sending GUIDED after a lost ack must not stop the climb)."""
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet)
        gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000)
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.2).result == ML.MAV_RESULT_ACCEPTED
        gcs.wait("LOCAL_POSITION_NED", lambda m: m.z < -0.4, timeout=3.0)
        assert gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                           AC_GUIDED).result == ML.MAV_RESULT_ACCEPTED
        gcs.wait("LOCAL_POSITION_NED", lambda m: abs(m.z + 1.2) < 0.03 and abs(m.vz) < 0.05, timeout=4.0)
        gcs.close()


def test_ardupilot_takes_off_only_when_armed_in_guided():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet)
        gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000)
        # armed in STABILIZE: no takeoff
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5).result == ML.MAV_RESULT_FAILED
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == ML.MAV_RESULT_ACCEPTED
        # GUIDED but disarmed: no takeoff
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5).result == ML.MAV_RESULT_FAILED
        # a setpoint in GUIDED on the ground does not lift it either
        gcs.setpoint((0, 0, -2), mask=POSITION_ONLY)
        # armed in GUIDED: climbs to 1.2 m above home at about 1 m/s
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        time.sleep(0.3)
        assert gcs.wait("LOCAL_POSITION_NED").z == pytest.approx(0.0, abs=1e-6)
        t0 = time.monotonic()
        assert gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.2).result == ML.MAV_RESULT_ACCEPTED
        m = gcs.wait("LOCAL_POSITION_NED", lambda m: m.z < -0.6, timeout=3.0)
        assert 0.6 < time.monotonic() - t0 < 1.5 and m.vz == pytest.approx(-1.0, abs=0.15)
        gcs.wait("LOCAL_POSITION_NED", lambda m: abs(m.z + 1.2) < 0.03 and abs(m.vz) < 0.05, timeout=3.0)
        assert gcs.armed() and gcs.heartbeat.custom_mode == AC_GUIDED
        # in the air, GUIDED takes the position target (and keeps it: no stream needed)
        gcs.setpoint((0.6, 0.3, -1.5), mask=POSITION_ONLY)
        gcs.wait("LOCAL_POSITION_NED", lambda m: near(m, (0.6, 0.3, -1.5), 0.03), timeout=6.0)
        np.testing.assert_allclose(fleet.snapshot()[0].position_enu_m, [0.3, 0.6, 1.5], atol=0.05)
        gcs.close()


# ---------------------------------------------------------------------------------------------
# setpoints and the tracking controller
# ---------------------------------------------------------------------------------------------

def test_position_only_and_velocity_only_setpoints_in_local_ned():
    """uav1 gets a position-only setpoint north 2, east 1, down -3 and ends there, which is ENU
    (1, 2, 3); uav2 gets a velocity-only one whose ignored position and acceleration fields hold
    garbage, and flies exactly that velocity."""
    k = indices(2)
    with Sim(mission([0, 0, 1], [5, 0, 1]), autopilot="px4", instance_base=k) as fleet:
        pos, vel = Gcs(fleet, 0), Gcs(fleet, 1)

        def send():
            pos.setpoint((2.0, 1.0, -3.0), mask=POSITION_ONLY)
            vel.setpoint((1e9, NAN, -7e6), vel=(0.8, -0.4, -0.5), acc=(NAN, 99.0, NAN), mask=VELOCITY_ONLY)

        for _ in range(11):
            send()
            time.sleep(0.1)
        for g in (pos, vel):
            assert g.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD).result == ML.MAV_RESULT_ACCEPTED
            assert g.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED

        vel.wait("LOCAL_POSITION_NED", lambda m: m.z < -1.0, timeout=3.0, during=send)  # past the transient
        first = last = vel.wait("LOCAL_POSITION_NED", during=send)
        while last.time_boot_ms - first.time_boot_ms < 1000:
            last = vel.wait("LOCAL_POSITION_NED", during=send)
        for m in (first, last):
            assert (m.vx, m.vy, m.vz) == pytest.approx((0.8, -0.4, -0.5), abs=0.02)
        dt = (last.time_boot_ms - first.time_boot_ms) / 1000
        assert (last.x - first.x, last.y - first.y, last.z - first.z) == pytest.approx(
            (0.8 * dt, -0.4 * dt, -0.5 * dt), abs=0.03)

        m = pos.wait("LOCAL_POSITION_NED", lambda m: near(m, (2, 1, -3), 0.05), timeout=9.0, during=send)
        assert abs(m.vx) + abs(m.vy) + abs(m.vz) < 0.15
        truth = fleet.snapshot()[0]
        np.testing.assert_allclose(truth.position_enu_m, [1.0, 2.0, 3.0], atol=0.05)
        assert truth.mode == "OFFBOARD" and truth.armed
        pos.close()
        vel.close()


def test_controller_follows_a_consistent_trajectory_exactly_and_respects_the_limits():
    """Pure dynamics (no sockets): p+v+a of a trajectory of the plan's own form is tracked to
    round-off; a far position-only setpoint is flown at the velocity limit with the acceleration
    limit, per axis; the takeoff profile arrives at rest without overshoot."""
    from groundstation.sim.dynamics import FleetDynamics
    from groundstation.sim.vehicle import trapezoid_step

    dt = 0.01
    d = FleetDynamics([[0, 0, -1], [0, 0, -1]], velocity_max_mps=[2.0, 3.0, 1.0], acceleration_max_mps2=4.0,
                      ground_down_m=[0.0, 0.0])
    d.armed[:] = True
    p, v = np.array([0.0, 0.0, -1.0]), np.zeros(3)
    for k in range(300):  # row 0: piecewise-constant acceleration, exactly integrated
        a = np.array([math.sin(0.02 * k), math.cos(0.03 * k), 0.2 * math.sin(0.05 * k)])
        d.p_sp[0], d.v_sp[0], d.a_sp[0] = p, v, a
        d.p_sp[1] = (100.0, -100.0, -50.0)  # row 1: far away, position only
        d.step(dt)
        p, v = p + dt * v + 0.5 * dt * dt * a, v + dt * a
        assert np.abs(d.p[0] - p).max() < 1e-9 and np.abs(d.v[0] - v).max() < 1e-9
        assert np.all(np.abs(d.v[1]) <= [2.0 + 1e-12, 3.0 + 1e-12, 1.0 + 1e-12])
        assert np.all(np.abs(d.a[1]) <= 4.0 + 1e-12)
    np.testing.assert_allclose(d.v[1], [2.0, -3.0, -1.0], atol=0.02)  # approached at rate K_v

    pos, vel, peak = 0.0, 0.0, 0.0
    for _ in range(1000):
        pos, vel, acc = trapezoid_step(pos, vel, -2.0, 1.0, 1.0, dt)
        assert abs(acc) <= 1.0 and abs(vel) <= 1.0 and pos >= -2.0
        peak = max(peak, abs(vel))
    assert (pos, vel, peak) == (-2.0, 0.0, 1.0)


def test_position_velocity_acceleration_setpoints_track_tightly_and_position_only_lags():
    """Two vehicles follow the same smooth north trajectory (1 m/s^2 for 1 s, then 1 m/s): fed
    position + velocity + acceleration at 50 Hz one stays within a few cm of it; fed position only
    the other trails it by about v / K_p, as a real multicopter does."""
    k = indices(2)
    with Sim(mission([0, 0, 1], [0, 3, 1]), autopilot="px4", instance_base=k) as fleet:
        pva, pos = Gcs(fleet, 0), Gcs(fleet, 1)
        hover = {pva: (0.0, 0.0, -1.0), pos: (0.0, 3.0, -1.0)}
        t_start = [math.inf]

        def reference(g: Gcs, t: float):
            n0, e0, d0 = hover[g]
            tau = max(0.0, t - t_start[0])
            if tau < 1.0:
                return (n0 + 0.5 * tau ** 2, e0, d0), (tau, 0.0, 0.0), (1.0 if tau > 0 else 0.0, 0.0, 0.0)
            return (n0 + 0.5 + (tau - 1.0), e0, d0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)

        def send():
            now = time.monotonic()
            for g in (pva, pos):
                p, v, a = reference(g, now)
                g.setpoint(p, v, a, mask=PVA if g is pva else POSITION_ONLY)

        for _ in range(11):
            send()
            time.sleep(0.1)
        for g in (pva, pos):
            assert g.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD).result == ML.MAV_RESULT_ACCEPTED
            assert g.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        t_hover = time.monotonic() + 1.5
        while time.monotonic() < t_hover:  # climb towards 1 m (the ramp is horizontal)
            send()
            time.sleep(0.02)
        t_start[0] = time.monotonic()
        err_pva, lag_pos = [], []
        while time.monotonic() - t_start[0] < 2.2:
            send()
            time.sleep(0.02)  # setpoints at 50 Hz
            truth = fleet.snapshot()
            now = time.monotonic()
            err_pva.append(np.linalg.norm(truth[0].position_ned_m[:2] - np.array(reference(pva, now)[0][:2])))
            if now - t_start[0] > 1.6:
                lag_pos.append(reference(pos, now)[0][0] - truth[1].position_ned_m[0])
        assert max(err_pva) < 0.05, max(err_pva)
        assert min(lag_pos) > 0.5, min(lag_pos)
        pva.close()
        pos.close()


def test_global_setpoint_and_an_ekf_origin_at_home():
    """With ekf_origin="home" each vehicle's local NED starts at 0 and GPS_GLOBAL_ORIGIN is its home;
    SET_POSITION_TARGET_GLOBAL_INT (relative altitude) still takes it to the right WGS-84 point, and
    GLOBAL_POSITION_INT is the WGS-84 image of LOCAL_POSITION_NED about GPS_GLOBAL_ORIGIN."""
    k = indices()
    m = mission([10.0, -4.0, 1.0])
    with Sim(m, autopilot="px4", instance_base=k, ekf_origin="home") as fleet:
        gcs = Gcs(fleet)
        gcs.command(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        origin = gcs.wait("GPS_GLOBAL_ORIGIN")
        lat, lon, alt = geo.enu_to_geodetic([10.0, -4.0, 0.0], m.origin)
        assert (origin.latitude, origin.longitude) == (round(float(lat) * 1e7), round(float(lon) * 1e7))
        lp = gcs.wait("LOCAL_POSITION_NED")
        assert (lp.x, lp.y, lp.z) == pytest.approx((0, 0, 0), abs=1e-6)
        # target: mission ENU (10.4, -3.7, 1.2) -> its WGS-84 point, altitude relative to home
        t_lat, t_lon, t_alt = geo.enu_to_geodetic([10.4, -3.7, 1.2], m.origin)
        rel_alt = float(t_alt) - float(alt)

        def send():
            gcs.conn.mav.set_position_target_global_int_send(
                0, gcs.target, 1, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSITION_ONLY,
                round(float(t_lat) * 1e7), round(float(t_lon) * 1e7), rel_alt, 0, 0, 0, 0, 0, 0, 0, 0)

        for _ in range(11):
            send()
            time.sleep(0.1)
        assert gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD).result == ML.MAV_RESULT_ACCEPTED
        assert gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        lp = gcs.wait("LOCAL_POSITION_NED", lambda p: near(p, (0.3, 0.4, -1.2), 0.03), timeout=6.0, during=send)
        np.testing.assert_allclose(fleet.snapshot()[0].position_enu_m, [10.4, -3.7, 1.2], atol=0.05)
        gpi = gcs.wait("GLOBAL_POSITION_INT")
        lp = gcs.last["LOCAL_POSITION_NED"]  # sent in the same tick, just before
        o = Origin(origin.latitude / 1e7, origin.longitude / 1e7, origin.altitude / 1000)
        g_lat, g_lon, g_alt = geo.ned_to_geodetic([lp.x, lp.y, lp.z], o)
        assert gpi.lat == pytest.approx(float(g_lat) * 1e7, abs=3) and gpi.lon == pytest.approx(float(g_lon) * 1e7, abs=3)
        assert gpi.alt == pytest.approx(float(g_alt) * 1000, abs=5)
        assert gpi.relative_alt == pytest.approx(rel_alt * 1000, abs=30)
        gcs.close()


# ---------------------------------------------------------------------------------------------
# PX4 offboard rules
# ---------------------------------------------------------------------------------------------

def test_px4_offboard_is_refused_without_a_setpoint_stream_and_accepted_after_one_second_of_it():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k) as fleet:
        gcs = Gcs(fleet)
        ack = gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD)
        assert ack.result in (ML.MAV_RESULT_TEMPORARILY_REJECTED, ML.MAV_RESULT_DENIED)
        assert any("Offboard" in t for t in gcs.texts), gcs.texts
        send = lambda: gcs.setpoint((0, 0, -1), mask=POSITION_ONLY)  # noqa: E731
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.4:
            send()
            time.sleep(0.1)
        assert gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD).result == ML.MAV_RESULT_TEMPORARILY_REJECTED
        while time.monotonic() - t0 < 1.2:
            send()
            time.sleep(0.1)
        assert gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD).result == ML.MAV_RESULT_ACCEPTED
        send()
        assert px4_mode(gcs.fresh_heartbeat()) == (PX4_OFFBOARD, 0)
        gcs.close()


def test_px4_offboard_loss_holds_then_lands_and_disarms():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k,
                  params={"COM_FAIL_ACT_T": 0.5, "COM_DISARM_LAND": 0.3}) as fleet:
        gcs = Gcs(fleet)
        last_sent = [0.0]

        def send():
            gcs.setpoint((0, 0, -0.5), mask=POSITION_ONLY)
            last_sent[0] = time.monotonic()

        for _ in range(11):
            send()
            time.sleep(0.1)
        gcs.command(ML.MAV_CMD_DO_SET_MODE, 1, PX4_OFFBOARD)
        gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.wait("LOCAL_POSITION_NED", lambda m: m.z < -0.3, timeout=4.0, during=send)
        # the ground station stops streaming (COM_OF_LOSS_T = 1 s): the loss counts from the last
        # setpoint sent, which can be up to one send interval before the wait above returned
        t_lost = last_sent[0]
        gcs.wait("STATUSTEXT", lambda m: "offboard" in m.text and "holding" in m.text, timeout=2.0)
        assert 0.95 < time.monotonic() - t_lost < 1.2
        hb = gcs.fresh_heartbeat()
        assert px4_mode(hb) == (PX4_AUTO, PX4_AUTO_LOITER) and hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == ML.MAV_STATE_CRITICAL
        gcs.wait("STATUSTEXT", lambda m: "landing" in m.text, timeout=1.0)
        assert 1.45 < time.monotonic() - t_lost < 1.75
        assert px4_mode(gcs.fresh_heartbeat()) == (PX4_AUTO, PX4_AUTO_LAND)
        gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == ML.MAV_LANDED_STATE_LANDING, timeout=1.0)
        gcs.wait("STATUSTEXT", lambda m: "Disarmed" in m.text, timeout=3.0)
        assert not gcs.armed()
        assert fleet.snapshot()[0].position_enu_m[2] == pytest.approx(0.0, abs=1e-6)
        gcs.close()


# ---------------------------------------------------------------------------------------------
# protocol: acks, signing, MAVSDK
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_every_command_long_gets_exactly_one_ack(autopilot):
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot=autopilot, instance_base=k, ekf_delay_s=0) as fleet:
        gcs = Gcs(fleet)
        commands = [
            (ML.MAV_CMD_DO_DIGICAM_CONTROL, (), {ML.MAV_RESULT_UNSUPPORTED}),
            (31000, (1, 2, 3), {ML.MAV_RESULT_UNSUPPORTED}),  # MAV_CMD_USER_1
            (ML.MAV_CMD_REQUEST_MESSAGE, (ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION,), {ML.MAV_RESULT_ACCEPTED}),
            (ML.MAV_CMD_REQUEST_MESSAGE, (395,), {ML.MAV_RESULT_DENIED, ML.MAV_RESULT_FAILED}),  # COMPONENT_INFORMATION
            (ML.MAV_CMD_SET_MESSAGE_INTERVAL, (99999, 1000), {ML.MAV_RESULT_DENIED, ML.MAV_RESULT_FAILED}),
            (ML.MAV_CMD_SET_MESSAGE_INTERVAL, (ML.MAVLINK_MSG_ID_ATTITUDE, 200_000), {ML.MAV_RESULT_ACCEPTED}),
            (ML.MAV_CMD_COMPONENT_ARM_DISARM, (0,), {ML.MAV_RESULT_ACCEPTED}),
            (ML.MAV_CMD_NAV_LAND, (), {ML.MAV_RESULT_ACCEPTED}),
            (ML.MAV_CMD_DO_SET_MODE, (0, 0), {ML.MAV_RESULT_DENIED, ML.MAV_RESULT_FAILED}),
        ]
        for command, params, expected in commands:
            p = list(params) + [0.0] * (7 - len(params))
            gcs.conn.mav.command_long_send(gcs.target, 1, command, 0, *p)
        acks = []
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline and len(acks) < len(commands):
            m = gcs.recv("COMMAND_ACK", timeout=0.1)
            if m is not None:
                acks.append(m)
        extra = gcs.recv("COMMAND_ACK", timeout=0.3)  # and no second ACK for any of them
        acks += [extra] if extra is not None else []
        assert [a.command for a in acks] == [c for c, _, _ in commands]
        for ack, (command, _, expected) in zip(acks, commands):
            assert ack.result in expected, (command, ack.result)
            assert (ack.target_system, ack.target_component) == (255, 190)
        assert gcs.last["AUTOPILOT_VERSION"].capabilities & ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        # COMMAND_INT too, and the SET_MODE message (acknowledged as each autopilot does)
        gcs.conn.mav.command_int_send(gcs.target, 1, ML.MAV_FRAME_GLOBAL, 31001, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert gcs.wait("COMMAND_ACK", lambda m: m.command == 31001).result == ML.MAV_RESULT_UNSUPPORTED
        hold = px4_custom_mode(PX4_AUTO, PX4_AUTO_LOITER) if autopilot == "px4" else AC_GUIDED
        gcs.conn.mav.set_mode_send(gcs.target, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, hold)
        ack_for = ML.MAV_CMD_DO_SET_MODE if autopilot == "px4" else ML.MAVLINK_MSG_ID_SET_MODE
        assert gcs.wait("COMMAND_ACK", lambda m: m.command == ack_for).result == ML.MAV_RESULT_ACCEPTED
        assert gcs.fresh_heartbeat().custom_mode == hold
        gcs.close()


def test_signing_ignores_unsigned_commands_and_obeys_signed_ones(tmp_path):
    key_file = tmp_path / "key.txt"
    key_file.write_text("correct horse battery staple\n")
    key = load_signing_key(key_file)
    assert len(key) == 32 and load_signing_key(tmp_path.joinpath("hex").write_text(key.hex()) and
                                              tmp_path / "hex") == key
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, signing_key=key) as fleet:
        plain = Gcs(fleet, wait_heartbeat=False)
        plain.heartbeat = plain.wait("HEARTBEAT")
        assert plain.heartbeat.get_header().incompat_flags & ML.MAVLINK_IFLAG_SIGNED  # it signs what it sends
        plain.conn.mav.command_long_send(plain.target, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert plain.recv("COMMAND_ACK", timeout=1.0) is None
        assert not fleet.snapshot()[0].armed and fleet.stats.bad_messages_in >= 1
        plain.close()

        wrong = Gcs(fleet, key=bytes(32), wait_heartbeat=False)  # cannot verify the vehicle's messages either
        got = wrong.recv(timeout=0.5)  # the vehicle's signed bytes do not verify with this key
        assert got is not None and got.get_type() == "BAD_DATA" and "signature" in got.reason
        wrong.conn.mav.command_long_send(wrong.target, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        time.sleep(0.5)
        assert not fleet.snapshot()[0].armed
        wrong.close()

        signed = Gcs(fleet, key=key)
        assert signed.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
        assert signed.armed()
        signed.close()


def test_mavsdk_connects_arms_takes_off_and_flies_offboard():
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action, ActionResult
    from mavsdk.plugins.offboard import AccelerationNed, Offboard, PositionNedYaw, VelocityNedYaw
    from mavsdk.plugins.telemetry import Telemetry

    k = indices()
    with Sim(mission([0, 0, 1], origin=None), autopilot="px4", instance_base=k,
                  params={"MIS_TAKEOFF_ALT": 1.0}) as fleet:
        config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        with mavsdk.Mavsdk(config) as client:
            assert client.add_any_connection(fleet.endpoints()[0].mavsdk_url) == mavsdk.ConnectionResult.SUCCESS
            system = client.first_autopilot(5.0)
            assert system is not None and system.get_system_id() == k + 1
            assert system.autopilot_type() == mavsdk.Autopilot.PX4
            telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
            deadline = time.monotonic() + 3.0
            while math.isnan(telemetry.position().latitude_deg) and time.monotonic() < deadline:
                time.sleep(0.05)
            pos = telemetry.position()
            assert pos.latitude_deg == pytest.approx(DEFAULT_ORIGIN.lat_deg, abs=1e-7)
            assert pos.longitude_deg == pytest.approx(DEFAULT_ORIGIN.lon_deg, abs=1e-7)
            assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.01)

            assert action.arm() == ActionResult.SUCCESS
            assert action.takeoff() == ActionResult.SUCCESS  # PX4: to MIS_TAKEOFF_ALT above home
            deadline = time.monotonic() + 4.0
            while telemetry.position().relative_altitude_m < 0.95 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert telemetry.position().relative_altitude_m == pytest.approx(1.0, abs=0.06)

            offboard.set_position_velocity_acceleration_ned(
                PositionNedYaw(0.6, 0.3, -1.2, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0), AccelerationNed(0.0, 0.0, 0.0))
            time.sleep(1.2)  # MAVSDK streams the setpoint at 20 Hz; PX4 needs a stream before OFFBOARD
            offboard.start()
            deadline = time.monotonic() + 6.0
            while time.monotonic() < deadline:
                truth = fleet.snapshot()[0]
                if np.linalg.norm(truth.position_ned_m - [0.6, 0.3, -1.2]) < 0.03:
                    break
                time.sleep(0.05)
            assert truth.mode == "OFFBOARD" and offboard.is_active()
            np.testing.assert_allclose(truth.position_ned_m, [0.6, 0.3, -1.2], atol=0.03)
            expected = geo.ned_to_geodetic([0.6, 0.3, -1.2], DEFAULT_ORIGIN)
            assert telemetry.position().latitude_deg == pytest.approx(float(expected[0]), abs=1e-6)


# ---------------------------------------------------------------------------------------------
# faults
# ---------------------------------------------------------------------------------------------

def test_twenty_percent_loss_still_delivers_heartbeats_and_most_telemetry():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, loss=0.2, seed=3) as fleet:
        gcs = Gcs(fleet, wait_heartbeat=False)
        gcs.wait(None)
        for _ in range(10):  # commands and acks are lost too: retry like a ground station would
            gcs.conn.mav.command_long_send(gcs.target, 1, ML.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                           ML.MAVLINK_MSG_ID_HEARTBEAT, 100_000, 0, 0, 0, 0, 0)
            if gcs.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2) is not None:
                break
        t0 = time.monotonic()
        gcs.seen.clear()
        while time.monotonic() - t0 < 1.5:
            gcs.recv(timeout=0.1)
        # 1.5 s of 10 Hz heartbeats and 30 Hz positions, 80 % of them arriving
        assert 7 <= gcs.seen.get("HEARTBEAT", 0) <= 15, gcs.seen
        assert 27 <= gcs.seen.get("LOCAL_POSITION_NED", 0) <= 44, gcs.seen
        assert fleet.stats.packets_dropped_out > 0 and fleet.stats.messages_dropped_in >= 0
        gcs.close()


def test_latency_delays_both_directions():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, latency_ms=150) as fleet:
        gcs = Gcs(fleet)
        t0 = time.monotonic()
        gcs.command(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert 0.28 < time.monotonic() - t0 < 0.6
        gcs.close()


def test_silence_after_start_stops_all_output():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, silence=["uav1@start+0.6"]) as fleet:
        gcs = Gcs(fleet)
        assert time.monotonic() - fleet.start_time < 0.6
        time.sleep(max(0.0, 0.65 - (time.monotonic() - fleet.start_time)))
        while gcs.recv(timeout=0.05) is not None:  # what was already on its way
            pass
        assert gcs.recv(timeout=0.8) is None
        assert fleet.snapshot()[0].link_down
        gcs.close()


def test_silence_after_arming_keeps_the_vehicle_flying_on_its_own():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0,
                  silence=["uav1@0.5"]) as fleet:
        gcs = Gcs(fleet)
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
        time.sleep(0.6)
        while gcs.recv(timeout=0.05) is not None:
            pass
        assert gcs.recv(timeout=1.0) is None
        truth = fleet.snapshot()[0]
        assert truth.link_down and truth.armed and truth.position_enu_m[2] > 0.3  # still climbing
        gcs.close()


def test_ardupilot_gcs_failsafe_lands_when_the_ground_station_heartbeat_stops():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0,
                  params={"FS_GCS_TIMEOUT": 1.0}) as fleet:
        gcs = Gcs(fleet)
        gcs.send_heartbeat()
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0)
        deadline = time.monotonic() + 2.0
        while fleet.snapshot()[0].position_enu_m[2] < 0.3 and time.monotonic() < deadline:
            gcs.send_heartbeat()  # 20 Hz, a lot more than it needs
            time.sleep(0.05)
        gcs.send_heartbeat()
        t_quiet = time.monotonic()
        gcs.wait("STATUSTEXT", lambda m: m.text == "GCS Failsafe", timeout=2.0)
        assert 0.95 < time.monotonic() - t_quiet < 1.2
        hb = gcs.fresh_heartbeat()
        assert hb.custom_mode == AC_LAND and hb.system_status == ML.MAV_STATE_CRITICAL
        gcs.close()


# ---------------------------------------------------------------------------------------------
# scale and the command line
# ---------------------------------------------------------------------------------------------

def test_two_hundred_vehicles_run_in_real_time_on_one_thread():
    # on 127.0.0.2, so that 200 vehicles' datagrams land in nobody's ground station on 127.0.0.1
    host = "127.0.0.2"
    base = next((b for b in range(0, 56) if all(_bindable(socket.SOCK_DGRAM, host, 14540 + j)
                                                 for j in range(b, b + 200))), None)
    if base is None:
        pytest.skip("no 200 free consecutive vehicle ports on 127.0.0.2")
    starts = [[2.0 * (i % 20), 2.0 * (i // 20), 1.0] for i in range(200)]
    with SimFleet(mission(*starts), autopilot="px4", instance_base=base, host=host) as fleet:
        time.sleep(1.2)
    s = fleet.stats
    # real time: (nearly) every 10 ms physics tick ran, none had to be skipped; how much of its
    # core the loop takes (0.8-0.92 here, by the day) is a figure for scripts/bench_stream.py
    assert s.ticks >= 0.9 * 100 * s.wall_s and s.resyncs == 0, s
    assert s.packets_out > 200 * 80 * 0.9 * s.wall_s, s  # every vehicle streams ~90 messages/s


def test_gs_sim_command_line_runs_a_mission_and_prints_its_endpoints():
    k = indices(5)
    port = 14540 + k
    gcs = mavutil.mavlink_connection(f"udpin:{HOST}:{port}", source_system=255)
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation", "sim", "--mission", str(REPO / "missions" / "demo.yaml"),
         "--instance-base", str(k), "--duration", "1.0", "--json", "--host", HOST],
        capture_output=True, text=True, timeout=30, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.splitlines()[0])
    ids = [v.id for v in load_mission(REPO / "missions" / "demo.yaml").vehicles]
    assert [v["id"] for v in out["vehicles"]] == ids
    assert out["vehicles"][0]["url"] == f"udpin:{HOST}:{port}" and out["vehicles"][0]["sysid"] == k + 1
    hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
    assert hb is not None and hb.get_srcSystem() == k + 1
    gcs.close()

    bad = subprocess.run([sys.executable, "-m", "groundstation", "sim", "--vehicles", "1",
                          "--silence", "nobody@1", "--instance-base", str(k), "--host", HOST],
                         capture_output=True, text=True, timeout=30, cwd=REPO)
    assert bad.returncode == 2 and "nobody" in bad.stderr and "Traceback" not in bad.stderr
