"""Exact sampling and frames (no sockets): the setpoints are the plan sampled exactly, and the
mission's ENU becomes each vehicle's own local NED exactly, through WGS-84 (DESIGN.md, frames)."""

from __future__ import annotations

import numpy as np
from support.flying import ORIGIN, lanes_plan

from groundstation.mavlink.setpoints import FleetSampler, FrameTransform
from groundstation.mission import Origin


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
    d = geo.mission_enu_to_vehicle_ned(p + 1e-3 * v, ORIGIN, vehicle_origin) - geo.mission_enu_to_vehicle_ned(
        p, ORIGIN, vehicle_origin
    )
    assert np.allclose(tf.vector_to_ned(v), d / 1e-3, atol=1e-6)
    assert np.array_equal(FrameTransform.swap().to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
