"""Frames: local ENU (plans) <-> local NED (MAVLink) <-> WGS-84 geodetic (GPS, GLOBAL_* messages).

DESIGN.md: plans are ENU (x east, y north, z up); MAVLink local frames are NED; the swap happens
exactly once, at the MAVLink edge, with ``north = y, east = x, down = -z``. Geodetic conversions
are WGS-84 (pymap3d), never a flat-earth shortcut.

All functions are pure and vectorised: a point is an array whose last axis has length 3 (any
leading shape), latitudes/longitudes are degrees, altitudes metres above the WGS-84 ellipsoid as
the ``origin`` gives them (MAVLink's AMSL altitudes are treated the same way: the sim and the
ground station use one convention, so the geoid offset cancels).

An ``origin`` is anything with ``lat_deg``, ``lon_deg`` and ``alt_m`` attributes, normally
``groundstation.mission.Origin``. Two origins appear when a vehicle's EKF origin (its local NED
frame's origin, reported in GPS_GLOBAL_ORIGIN) is not the mission's ENU origin:
``mission_enu_to_vehicle_ned`` / ``vehicle_ned_to_mission_enu`` go between them through WGS-84.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import pymap3d

__all__ = [
    "GeoOrigin",
    "enu_to_ned",
    "ned_to_enu",
    "enu_to_geodetic",
    "geodetic_to_enu",
    "ned_to_geodetic",
    "geodetic_to_ned",
    "enu_to_enu",
    "mission_enu_to_vehicle_ned",
    "vehicle_ned_to_mission_enu",
]


class GeoOrigin(Protocol):
    """What an origin must provide (``groundstation.mission.Origin`` does): read-only, so that
    frozen dataclasses provide it."""

    @property
    def lat_deg(self) -> float: ...

    @property
    def lon_deg(self) -> float: ...

    @property
    def alt_m(self) -> float: ...


def _xyz(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape[-1:] != (3,):
        raise ValueError(f"expected an array whose last axis has length 3, got shape {a.shape}")
    return a


def enu_to_ned(xyz) -> np.ndarray:
    """ENU ``(east, north, up)`` -> NED ``(north, east, down)``: ``(y, x, -z)``. Shape ``(..., 3)``."""
    p = _xyz(xyz)
    return np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)


def ned_to_enu(ned) -> np.ndarray:
    """NED ``(north, east, down)`` -> ENU ``(east, north, up)``: ``(e, n, -d)``. Shape ``(..., 3)``."""
    p = _xyz(ned)
    return np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)


def enu_to_geodetic(enu, origin: GeoOrigin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local ENU metres about ``origin`` -> ``(lat_deg, lon_deg, alt_m)`` on WGS-84.

    Each result has the leading shape of ``enu`` (a 0-d array for a single point).
    """
    p = _xyz(enu)
    lat, lon, alt = pymap3d.enu2geodetic(p[..., 0], p[..., 1], p[..., 2], origin.lat_deg, origin.lon_deg, origin.alt_m)
    return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float), np.asarray(alt, dtype=float)


def geodetic_to_enu(lat_deg, lon_deg, alt_m, origin: GeoOrigin) -> np.ndarray:
    """WGS-84 ``(lat_deg, lon_deg, alt_m)`` -> local ENU metres about ``origin``, shape ``(..., 3)``."""
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat_deg, dtype=float),
        np.asarray(lon_deg, dtype=float),
        np.asarray(alt_m, dtype=float),
        origin.lat_deg,
        origin.lon_deg,
        origin.alt_m,
    )
    return np.stack(
        np.broadcast_arrays(np.asarray(e, dtype=float), np.asarray(n, dtype=float), np.asarray(u, dtype=float)), axis=-1
    )


def ned_to_geodetic(ned, origin: GeoOrigin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local NED metres about ``origin`` (e.g. a vehicle's EKF origin) -> WGS-84 ``(lat, lon, alt)``."""
    return enu_to_geodetic(ned_to_enu(ned), origin)


def geodetic_to_ned(lat_deg, lon_deg, alt_m, origin: GeoOrigin) -> np.ndarray:
    """WGS-84 ``(lat, lon, alt)`` -> local NED metres about ``origin``, shape ``(..., 3)``."""
    return enu_to_ned(geodetic_to_enu(lat_deg, lon_deg, alt_m, origin))


def enu_to_enu(enu, from_origin: GeoOrigin, to_origin: GeoOrigin) -> np.ndarray:
    """A point in the ENU frame about ``from_origin`` expressed in the ENU frame about ``to_origin``.

    Exact on WGS-84 (through geodetic coordinates), so the axes rotate with the origins' tangent
    planes; identical origins return the input unchanged.
    """
    p = _xyz(enu)
    if _same_origin(from_origin, to_origin):
        return p.copy()
    return geodetic_to_enu(*enu_to_geodetic(p, from_origin), to_origin)


def mission_enu_to_vehicle_ned(enu, mission_origin: GeoOrigin, vehicle_origin: GeoOrigin) -> np.ndarray:
    """A point of the mission's ENU frame -> the vehicle's own local NED (about its EKF origin).

    This is what a setpoint in MAV_FRAME_LOCAL_NED must carry when the vehicle's GPS_GLOBAL_ORIGIN
    differs from the mission's ``origin``.
    """
    return enu_to_ned(enu_to_enu(enu, mission_origin, vehicle_origin))


def vehicle_ned_to_mission_enu(ned, vehicle_origin: GeoOrigin, mission_origin: GeoOrigin) -> np.ndarray:
    """A vehicle's LOCAL_POSITION_NED (about its EKF origin) -> the mission's ENU frame."""
    return enu_to_enu(ned_to_enu(ned), vehicle_origin, mission_origin)


def _same_origin(a: GeoOrigin, b: GeoOrigin) -> bool:
    return (
        float(a.lat_deg) == float(b.lat_deg)
        and float(a.lon_deg) == float(b.lon_deg)
        and float(a.alt_m) == float(b.alt_m)
    )
