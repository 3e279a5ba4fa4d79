"""An independent ground station, MAVSDK, connects to a simulated PX4, arms it, takes off and flies offboard."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from support.sim_station import Sim, indices, mission

from groundstation import geo
from groundstation.sim.layout import DEFAULT_ORIGIN


def test_mavsdk_connects_arms_takes_off_and_flies_offboard():
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action, ActionResult
    from mavsdk.plugins.offboard import AccelerationNed, Offboard, PositionNedYaw, VelocityNedYaw
    from mavsdk.plugins.telemetry import Telemetry

    k = indices()
    with Sim(
        mission([0, 0, 1], origin=None), autopilot="px4", instance_base=k, params={"MIS_TAKEOFF_ALT": 1.0}
    ) as fleet:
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
                PositionNedYaw(0.6, 0.3, -1.2, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0), AccelerationNed(0.0, 0.0, 0.0)
            )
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
