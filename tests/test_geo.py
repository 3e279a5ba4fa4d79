"""ENU <-> NED <-> WGS-84: the frame conventions of DESIGN.md, exact round trips, known values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation import geo
from groundstation.mission import Origin

ZURICH = Origin(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)  # PX4 SITL's default origin
WGS84_A_M = 6378137.0


def test_enu_to_ned_swaps_north_east_and_flips_up():
    # ENU (east=1, north=2, up=3) is NED (north=2, east=1, down=-3)
    np.testing.assert_array_equal(geo.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(geo.ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])


def test_enu_ned_round_trip_keeps_leading_shape():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(4, 5, 3)) * 100
    ned = geo.enu_to_ned(p)
    assert ned.shape == p.shape
    np.testing.assert_array_equal(geo.ned_to_enu(ned), p)


def test_rejects_points_that_are_not_3_vectors():
    with pytest.raises(ValueError):
        geo.enu_to_ned([1.0, 2.0])


def test_geodetic_round_trip_to_micrometres():
    rng = np.random.default_rng(2)
    enu = rng.uniform(-2000, 2000, size=(200, 3))
    lat, lon, alt = geo.enu_to_geodetic(enu, ZURICH)
    back = geo.geodetic_to_enu(lat, lon, alt, ZURICH)
    assert np.max(np.abs(back - enu)) < 1e-6


def test_single_point_round_trip():
    lat, lon, alt = geo.enu_to_geodetic([10.0, -20.0, 3.0], ZURICH)
    assert lat.shape == ()
    np.testing.assert_allclose(geo.geodetic_to_enu(lat, lon, alt, ZURICH), [10.0, -20.0, 3.0], atol=1e-6)


def test_known_value_one_degree_of_longitude_on_the_equator():
    # On the equator the tangent plane at (0, 0) sees (0, 1 deg) at e = a sin(1deg), u = a (cos(1deg) - 1).
    origin = Origin(0.0, 0.0, 0.0)
    enu = geo.geodetic_to_enu(0.0, 1.0, 0.0, origin)
    one = math.radians(1.0)
    np.testing.assert_allclose(enu, [WGS84_A_M * math.sin(one), 0.0, WGS84_A_M * (math.cos(one) - 1)], atol=1e-6)


def test_known_value_north_and_up_near_zurich():
    # 1 m north moves latitude by 1 / M (meridian radius of curvature), up moves altitude exactly.
    lat, lon, alt = geo.enu_to_geodetic([0.0, 100.0, 50.0], ZURICH)
    e2 = 6.69437999014e-3
    phi = math.radians(ZURICH.lat_deg)
    meridian_m = WGS84_A_M * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5
    assert float(lat - ZURICH.lat_deg) == pytest.approx(math.degrees(100.0 / meridian_m), rel=1e-4)
    assert float(lon) == pytest.approx(ZURICH.lon_deg, abs=1e-12)
    assert float(alt) == pytest.approx(ZURICH.alt_m + 50.0, abs=1e-3)


def test_ned_geodetic_round_trip():
    ned = np.array([[2.0, 1.0, -3.0], [-500.0, 700.0, 20.0]])
    lat, lon, alt = geo.ned_to_geodetic(ned, ZURICH)
    np.testing.assert_allclose(geo.geodetic_to_ned(lat, lon, alt, ZURICH), ned, atol=1e-6)
    # and NED is ENU with the axes swapped: the same geodetic point
    lat2, lon2, alt2 = geo.enu_to_geodetic(geo.ned_to_enu(ned), ZURICH)
    np.testing.assert_array_equal(lat, lat2)


def test_mission_enu_to_vehicle_ned_with_a_shifted_ekf_origin():
    # the vehicle's EKF origin is the geodetic point of mission ENU (10, 20, 0)
    lat, lon, alt = geo.enu_to_geodetic([10.0, 20.0, 0.0], ZURICH)
    ekf = Origin(float(lat), float(lon), float(alt))
    ned = geo.mission_enu_to_vehicle_ned([11.0, 22.0, 3.0], ZURICH, ekf)
    # tens of metres apart: the tangent planes differ by micro-radians, so (north 2, east 1, down -3)
    np.testing.assert_allclose(ned, [2.0, 1.0, -3.0], atol=1e-3)
    back = geo.vehicle_ned_to_mission_enu(ned, ekf, ZURICH)
    np.testing.assert_allclose(back, [11.0, 22.0, 3.0], atol=1e-6)


def test_identical_origins_are_the_identity():
    p = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(geo.enu_to_enu(p, ZURICH, Origin(ZURICH.lat_deg, ZURICH.lon_deg, ZURICH.alt_m)), p)
    np.testing.assert_array_equal(geo.mission_enu_to_vehicle_ned(p, ZURICH, ZURICH), [2.0, 1.0, -3.0])
