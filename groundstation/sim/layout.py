"""Where a simulated fleet stands when it boots: ids, homes, EKF origins and limits, from the mission.

``stand(mission, vehicles, ekf_origin)`` is everything the fleet takes from the mission (or show):
each vehicle lands directly below its ``start_m`` (ENU z = 0); the WGS-84 homes come from the
mission's ``origin`` (PX4 SITL's default home without one); the velocity and acceleration limits
are reordered from ENU axes to NED. With no mission, or more ``vehicles`` than it has, the extra
vehicles stand 2 m apart along east.

Each vehicle's EKF origin (``GPS_GLOBAL_ORIGIN``, the origin of its LOCAL_POSITION_NED) is either
the mission origin for all (``ekf_origin="mission"``: local NED is the mission ENU frame in NED,
``north = y, east = x, down = -z``) or its own home (``"home"``: each local frame starts at 0, as
with separate real SITLs).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation import geo
from groundstation.errors import InputError
from groundstation.mission import DEFAULT_ACCELERATION_MAX_MPS2, DEFAULT_VELOCITY_MAX_MPS, Mission, Origin
from groundstation.show import Show

#: PX4 SITL's default home, used when a mission has no ``origin``.
DEFAULT_ORIGIN = Origin(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)
#: east spacing of the vehicles a mission does not place
EXTRA_SPACING_M = 2.0


@dataclass(frozen=True)
class Stand:
    """The fleet at boot, one row per vehicle (in mission order)."""

    ids: list[str]
    origin: Origin  # the mission's ENU origin (snapshot() reports positions in that frame)
    homes_geodetic: list[tuple[float, float, float]]  # (lat_deg, lon_deg, alt_m) below each start
    home_ned_m: np.ndarray  # (n, 3) each home in its vehicle's local NED frame
    ekf_origins: list[Origin]
    same_origin: bool  # every EKF origin is ``origin``
    velocity_max_mps: np.ndarray  # (3,) per NED axis
    acceleration_max_mps2: np.ndarray  # (3,) per NED axis


def stand(mission: Mission | Show | None, vehicles: int | None, ekf_origin: str) -> Stand:
    """The ids, homes, EKF origins and limits of a fleet of ``vehicles`` (default: the mission's)."""
    ids, starts_enu = vehicle_layout(mission, vehicles)
    n = len(ids)
    origin = mission.origin if mission is not None and mission.origin is not None else DEFAULT_ORIGIN
    home_enu = starts_enu.copy()
    home_enu[:, 2] = 0.0  # landed, directly below the start point
    lat, lon, alt = geo.enu_to_geodetic(home_enu, origin)
    homes = [(float(lat[i]), float(lon[i]), float(alt[i])) for i in range(n)]
    if ekf_origin == "mission":
        ekf_origins = [origin] * n
        home_ned = geo.enu_to_ned(home_enu)
    else:
        ekf_origins = [Origin(*h) for h in homes]
        home_ned = np.zeros((n, 3))
    limits = mission.limits if mission is not None else None
    v_max = enu_axes_to_ned(limits.velocity_max_mps if limits is not None else DEFAULT_VELOCITY_MAX_MPS)
    a_max = enu_axes_to_ned(limits.acceleration_max_mps2 if limits is not None else DEFAULT_ACCELERATION_MAX_MPS2)
    return Stand(ids, origin, homes, home_ned, ekf_origins, ekf_origin == "mission", v_max, a_max)


def enu_axes_to_ned(value: float | Sequence[float] | np.ndarray) -> np.ndarray:
    """A per-axis limit given for (x east, y north, z up) reordered to (north, east, down)."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return np.full(3, float(a))
    return a.reshape(3)[[1, 0, 2]]


def vehicle_layout(mission: Mission | Show | None, count: int | None) -> tuple[list[str], np.ndarray]:
    """The vehicle ids and ENU start points: the mission's, capped or extended to ``count``."""
    ids: list[str] = []
    starts: list[np.ndarray] = []
    if mission is not None:
        for v in mission.vehicles:
            ids.append(v.id)
            starts.append(np.asarray(v.start_m, dtype=float).reshape(3))
    if count is not None:
        if count < 1:
            raise InputError(f"vehicles: expected at least 1, got {count}")
        ids, starts = ids[:count], starts[:count]
        taken = set(ids)
        k = 1
        while len(ids) < count:
            name = f"uav{k}"
            k += 1
            if name in taken:
                continue
            ids.append(name)
            starts.append(np.array([EXTRA_SPACING_M * (len(starts)), 0.0, 0.0]))
    if not ids:
        raise InputError("gs sim: give --mission or --vehicles")
    return ids, np.array(starts, dtype=float).reshape(-1, 3)
