"""WGS-84 for the whole fleet at once: one vectorised pymap3d call where each vehicle would make one.

Every vehicle's position lives in its own local NED frame about its EKF origin (``layout``).
``FleetGeodesy`` converts them all together:

- ``geodetic(row, tick)``: (lat, lon, alt) of a vehicle, from one conversion of the whole fleet
  per physics tick (GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD, DO_SET_HOME read it);
- ``to_local_later`` / ``resolve_pending``: the global setpoints (SET_POSITION_TARGET_GLOBAL_INT)
  received in one pass of the loop, converted to local NED in one call at its end;
- ``enu(p_ned)``: ground truth in the mission's ENU frame (``SimFleet.snapshot``).

When every EKF origin is the mission origin (``ekf_origin="mission"``), local NED is the mission
ENU frame reordered, and no geodetic conversion is needed for ``enu``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from groundstation import geo
from groundstation.mission import Origin

#: called with the converted local NED point (a (3,) array)
Done = Callable[[np.ndarray], None]


class ArrayOrigin:
    """Per-vehicle origins as arrays, which pymap3d broadcasts (one conversion for the fleet).

    It stands in for a ``geo.GeoOrigin``; the fields are typed ``Any`` because they are arrays
    where the protocol names floats.
    """

    lat_deg: Any
    lon_deg: Any
    alt_m: Any

    def __init__(self, origins: Sequence[Origin]):
        self.lat_deg = np.array([o.lat_deg for o in origins], dtype=float)
        self.lon_deg = np.array([o.lon_deg for o in origins], dtype=float)
        self.alt_m = np.array([o.alt_m for o in origins], dtype=float)

    def take(self, rows: np.ndarray) -> ArrayOrigin:
        """The origins of ``rows`` only."""
        o = object.__new__(ArrayOrigin)
        o.lat_deg, o.lon_deg, o.alt_m = self.lat_deg[rows], self.lon_deg[rows], self.alt_m[rows]
        return o


class FleetGeodesy:
    """The fleet's conversions between local NED, WGS-84 and the mission ENU (module docstring)."""

    def __init__(self, mission_origin: Origin, ekf_origins: Sequence[Origin], same_origin: bool):
        self.mission_origin = mission_origin
        self.same_origin = same_origin
        self._origins = ArrayOrigin(ekf_origins)
        self._tick = -1
        self._geodetic: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._pending: list[tuple[int, float, float, float, Done]] = []

    def _ekf_origin(self) -> Origin | ArrayOrigin:
        return self.mission_origin if self.same_origin else self._origins

    def geodetic(self, p_ned: np.ndarray, row: int, tick: int) -> tuple[float, float, float]:
        """WGS-84 (lat_deg, lon_deg, alt_m) of vehicle ``row``, whose fleet is at ``p_ned`` at ``tick``."""
        if self._tick != tick or self._geodetic is None:
            lat, lon, alt = geo.ned_to_geodetic(p_ned, self._ekf_origin())
            self._geodetic = (np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt))
            self._tick = tick
        lat, lon, alt = self._geodetic
        return float(lat[row]), float(lon[row]), float(alt[row])

    def to_local_later(self, row: int, lat_deg: float, lon_deg: float, alt_m: float, done: Done) -> None:
        """Convert to vehicle ``row``'s local NED at the next ``resolve_pending``, then ``done(ned)``."""
        self._pending.append((row, lat_deg, lon_deg, alt_m, done))

    @property
    def pending(self) -> bool:
        return bool(self._pending)

    def resolve_pending(self) -> None:
        """Convert every point ``to_local_later`` was given, in one call, and hand each to its ``done``."""
        pending, self._pending = self._pending, []
        if not pending:
            return
        rows = np.array([p[0] for p in pending])
        origin = self.mission_origin if self.same_origin else self._origins.take(rows)
        ned = geo.geodetic_to_ned(
            np.array([p[1] for p in pending]),
            np.array([p[2] for p in pending]),
            np.array([p[3] for p in pending]),
            origin,
        ).reshape(-1, 3)
        for k, p in enumerate(pending):
            p[4](ned[k])

    def enu(self, p_ned: np.ndarray) -> np.ndarray:
        """The fleet's local NED positions ``p_ned`` (n, 3) in the mission's ENU frame."""
        if self.same_origin:
            return geo.ned_to_enu(p_ned)
        lat, lon, alt = geo.ned_to_geodetic(p_ned, self._origins)  # through WGS-84, all vehicles in one call
        return geo.geodetic_to_enu(lat, lon, alt, self.mission_origin).reshape(-1, 3)
