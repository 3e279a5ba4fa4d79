"""Setpoints and the tracking controller: what a vehicle does with SET_POSITION_TARGET_*."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from support.sim_station import ML, NAN, POSITION_ONLY, PVA, VELOCITY_ONLY, Gcs, Sim, indices, mission, near

from groundstation import geo
from groundstation.mission import Origin
from groundstation.sim.px4 import PX4_OFFBOARD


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
            (0.8 * dt, -0.4 * dt, -0.5 * dt), abs=0.03
        )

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
    from groundstation.sim.guidance import trapezoid_step

    dt = 0.01
    d = FleetDynamics(
        [[0, 0, -1], [0, 0, -1]], velocity_max_mps=[2.0, 3.0, 1.0], acceleration_max_mps2=4.0, ground_down_m=[0.0, 0.0]
    )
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
                return (n0 + 0.5 * tau**2, e0, d0), (tau, 0.0, 0.0), (1.0 if tau > 0 else 0.0, 0.0, 0.0)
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
                0,
                gcs.target,
                1,
                ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                POSITION_ONLY,
                round(float(t_lat) * 1e7),
                round(float(t_lon) * 1e7),
                rel_alt,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )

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
        assert gpi.lat == pytest.approx(float(g_lat) * 1e7, abs=3)
        assert gpi.lon == pytest.approx(float(g_lon) * 1e7, abs=3)
        assert gpi.alt == pytest.approx(float(g_alt) * 1000, abs=5)
        assert gpi.relative_alt == pytest.approx(rel_alt * 1000, abs=30)
        gcs.close()
