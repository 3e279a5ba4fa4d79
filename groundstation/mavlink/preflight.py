"""Readiness and the preflight checks: what must hold before anything is armed.

``readiness`` says what keeps one vehicle from being ready to arm, from its telemetry alone (the
flight waits until it is empty for every vehicle; a backend may add problems of its own): among
them a flight sensor (gyroscope, accelerometer, magnetometer, barometer, GPS) that SYS_STATUS
reports unhealthy, named with what the vehicle last warned about.
``preflight_checks`` are the checks ``gs upload --dry-run`` prints and a flight must pass before
it arms: each vehicle ready, battery, landed and disarmed, below its plan start; the fleet no two
vehicles closer than R; with ``--on-finish land``, no vehicle that could only land on another.
``choose_failsafe_action`` picks what the vehicles do on their own when the ground station is
lost or the fence is breached (``backstops.py`` sets it): landing in place is unsafe where two
vehicles are within R horizontally one above the other (``land_in_place_conflicts``), RTL where
the straight return paths at one altitude pass within R (``rtl_conflicts``); a WARNING names them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from groundstation.mavlink.options import FlightOptions
from groundstation.mavlink.report import Check
from groundstation.mavlink.telemetry import VehicleState, battery_text
from groundstation.trajectory import Plan
from groundstation.wire import mavlink2 as M

#: The sensors a multicopter cannot fly without, by their SYS_STATUS bit (MAV_SYS_STATUS_SENSOR).
FLIGHT_SENSORS = {
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO: "gyroscope",
    M.MAV_SYS_STATUS_SENSOR_3D_ACCEL: "accelerometer",
    M.MAV_SYS_STATUS_SENSOR_3D_MAG: "magnetometer",
    M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE: "barometer",
    M.MAV_SYS_STATUS_SENSOR_GPS: "GPS",
}


def unhealthy_sensors(v: VehicleState) -> list[str]:
    """The flight sensors ``v``'s SYS_STATUS reports present and enabled but not healthy."""
    bad = v.sensors_present & v.sensors_enabled & ~v.sensors_health
    return [name for bit, name in FLIGHT_SENSORS.items() if bad & bit] if v.sys_status_seen else []


def said(v: VehicleState) -> str:
    """What ``v`` last warned about, for a failure message ('' when nothing)."""
    text = v.last_warning or v.last_text
    return f"; it said {text!r}" if text else ""


def readiness(v: VehicleState, need_origin: bool, now: float | None = None) -> list[str]:
    """What keeps ``v`` from being ready to arm (empty: ready), at monotonic time ``now``.
    ``need_origin``: its EKF origin must be known (the mission is placed on the Earth, or a fence
    is uploaded: its polygon is in WGS-84 from that origin)."""
    now = time.monotonic() if now is None else now
    problems = []
    if v.position_t is None or now - v.position_t > 1.0:
        problems.append("no position estimate (LOCAL_POSITION_NED)")
    if need_origin and v.ekf_origin is None:
        problems.append("EKF origin unknown (GPS_GLOBAL_ORIGIN)")
    if v.battery_pct is None and v.battery_v is None:
        problems.append("battery not reported")
    if v.global_position is None:
        problems.append("no global position (GLOBAL_POSITION_INT)")
    if v.landed_state is None:
        # the takeoff is confirmed by it when its ack is lost: a re-sent takeoff is refused
        # once the vehicle is climbing (a lost interval request left one vehicle without it,
        # and its takeoff "failed" for 60 s under 20 % packet loss)
        problems.append("landed state not reported (EXTENDED_SYS_STATE)")
    sick = unhealthy_sensors(v)
    if sick:  # e.g. PX4 SIH on a loaded machine: "No valid data from Baro 0", then no take-off
        problems.append(f"{' and '.join(sick)} unhealthy (SYS_STATUS){said(v)}")
    prearm = M.MAV_SYS_STATUS_PREARM_CHECK
    if v.sys_status_seen and (v.sensors_present & prearm) and not (v.sensors_health & prearm):
        problems.append("pre-arm checks failing" + (f" ({v.last_text})" if v.last_text else ""))
    return problems


def preflight_checks(
    plan: Plan,
    vehicles: Sequence[VehicleState],
    options: FlightOptions,
    radius_m: float,
    vertical_scale: float,
    readiness: Callable[[VehicleState], list[str]],
) -> list[Check]:
    """Readiness, battery, landed below the plan start, no two vehicles closer than R (mission
    metric: ``||(dx, dy, dz / vertical_scale)||``), and with ``--on-finish land`` the landing check."""
    checks: list[Check] = []
    starts = plan.positions_m()[:, 0]
    for v in vehicles:
        problems = readiness(v)
        checks.append(
            Check(
                v.id,
                "ready",
                not problems,
                "; ".join(problems)
                or f"{v.dialect.name}, mode {v.mode}, battery {battery_text(v)}"
                + (", EKF origin known" if v.ekf_origin else ""),
            )
        )
        if v.battery_pct is not None:
            checks.append(
                Check(
                    v.id,
                    "battery",
                    v.battery_pct >= options.min_battery_pct,
                    f"{v.battery_pct:.0f} % (minimum {options.min_battery_pct:.0f} %)",
                )
            )
        checks.append(
            Check(
                v.id,
                "landed",
                v.landed and not v.armed,
                "on the ground, disarmed"
                if v.landed and not v.armed
                else f"{'armed' if v.armed else 'disarmed'}, landed state {v.landed_state}",
            )
        )
        if v.position_enu is not None:
            dxy = float(np.linalg.norm(v.position_enu[:2] - starts[v.index, :2]))
            below = v.position_enu[2] <= starts[v.index, 2] + 0.05
            checks.append(
                Check(
                    v.id,
                    "below start",
                    dxy <= options.ground_tolerance_m and below,
                    f"{dxy:.2f} m horizontally from below its start (tolerance "
                    f"{options.ground_tolerance_m} m), z {v.position_enu[2]:.2f} m, "
                    f"start z {starts[v.index, 2]:.2f} m",
                )
            )
    known = [v.position_enu for v in vehicles if v.position_enu is not None]
    ids = [v.id for v in vehicles if v.position_enu is not None]
    worst = None
    for a in range(len(known)):
        for b in range(a + 1, len(known)):
            d = known[a] - known[b]
            d[2] /= vertical_scale
            dist = float(np.linalg.norm(d))
            if worst is None or dist < worst[0]:
                worst = (dist, ids[a], ids[b])
    if worst is not None:
        checks.append(
            Check(
                None,
                "separation",
                worst[0] >= radius_m,
                f"closest pair {worst[1]}-{worst[2]} {worst[0]:.2f} m apart (R = {radius_m} m)",
            )
        )
    if options.on_finish == "land":
        checks.append(landing_check(plan, radius_m))
    return checks


def landing_check(plan: Plan, radius_m: float) -> Check:
    """``--on-finish land`` lands every vehicle in place, lowest first: a vehicle that ends
    within R horizontally above another could only land on top of it (``landing.land_in_order``
    keeps it holding), so such a plan is refused before take-off."""
    ends = plan.positions_m()[:, -1]
    ids = plan.ids
    dxy = np.hypot(ends[:, None, 0] - ends[None, :, 0], ends[:, None, 1] - ends[None, :, 1])
    above = (dxy < radius_m) & (ends[:, None, 2] > ends[None, :, 2])  # i above j
    pairs = [(int(i), int(j)) for i, j in zip(*np.nonzero(above))]
    if not pairs:
        return Check(None, "land in place", True, "no vehicle ends above another within R horizontally")
    text = ", ".join(f"{ids[i]} above {ids[j]} ({dxy[i, j]:.2f} m)" for i, j in pairs[:5])
    more = f" and {len(pairs) - 5} more" if len(pairs) > 5 else ""
    return Check(
        None,
        "land in place",
        False,
        f"{len(pairs)} vehicle(s) end within R = {radius_m:g} m horizontally above another "
        f"and could only land on it: {text}{more}; end the plan where every vehicle has a "
        f"clear column below it, or fly with --on-finish hold",
    )


def land_in_place_conflicts(plan: Plan, radius_m: float, every_s: float = 0.5) -> list[tuple[int, int, float, float]]:
    """Pairs ``(upper, lower, t_s, dxy_m)``: at plan time ``t_s`` vehicle ``upper`` is within R
    horizontally above ``lower``, so landing both in place there (a failsafe's LAND, PX4's
    AUTO.LAND) would bring ``upper`` down onto ``lower``. The first time of each pair."""
    p = plan.positions_m()
    stride = max(1, int(round(every_s / plan.step_s)))
    found: dict[tuple[int, int], tuple[float, float]] = {}
    for k in range(0, p.shape[1], stride):
        q = p[:, k]
        dxy = np.hypot(q[:, None, 0] - q[None, :, 0], q[:, None, 1] - q[None, :, 1])
        for i, j in zip(*np.nonzero((dxy < radius_m) & (q[:, None, 2] > q[None, :, 2]))):
            found.setdefault((int(i), int(j)), (k * plan.step_s, float(dxy[i, j])))
    return [(i, j, t, d) for (i, j), (t, d) in found.items()]


def _segment_distances(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Shortest distance between 2-D segments a0-a1 and b0-b1 (arrays of shape (n, 2))."""

    def point_segment(p: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
        d = s1 - s0
        n2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
        u = np.clip(np.einsum("ij,ij->i", p - s0, d) / n2, 0.0, 1.0)
        return np.asarray(np.linalg.norm(s0 + u[:, None] * d - p, axis=1))

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.asarray((a[:, 0] - o[:, 0]) * (b[:, 1] - o[:, 1]) - (a[:, 1] - o[:, 1]) * (b[:, 0] - o[:, 0]))

    crossing = (np.sign(cross(a0, a1, b0)) * np.sign(cross(a0, a1, b1)) < 0) & (
        np.sign(cross(b0, b1, a0)) * np.sign(cross(b0, b1, a1)) < 0
    )
    d = np.minimum.reduce(
        [point_segment(a0, b0, b1), point_segment(a1, b0, b1), point_segment(b0, a0, a1), point_segment(b1, a0, a1)]
    )
    return np.where(crossing, 0.0, d)


def rtl_conflicts(plan: Plan, radius_m: float, every_s: float = 0.5) -> list[tuple[int, int, float, float]]:
    """Pairs ``(i, j, t_s, d_m)``: an RTL at plan time ``t_s`` (every vehicle climbs to one return
    altitude and flies home, the ground below its start, on a straight line) takes the two return
    paths within R of each other (``d_m``). The first time of each pair."""
    p = plan.positions_m()
    n = p.shape[0]
    if n < 2:
        return []
    homes = p[:, 0, :2]
    ii, jj = np.triu_indices(n, 1)
    stride = max(1, int(round(every_s / plan.step_s)))
    found: dict[tuple[int, int], tuple[float, float]] = {}
    for k in range(0, p.shape[1], stride):
        q = p[:, k, :2]
        d = _segment_distances(q[ii], homes[ii], q[jj], homes[jj])
        for m in np.flatnonzero(d < radius_m):
            found.setdefault((int(ii[m]), int(jj[m])), (k * plan.step_s, float(d[m])))
    return [(i, j, t, d) for (i, j), (t, d) in found.items()]


def choose_failsafe_action(plan: Plan, radius_m: float, choice: str) -> tuple[str, list[Check]]:
    """The action the vehicles take on their own (ground station lost, fence breached): ``choice``
    "land" or "rtl", or "auto": land in place unless the plan stacks two vehicles within R
    horizontally, then RTL unless the return paths cross, else land. The checks name the
    vehicles for which the action taken would be unsafe (a WARNING: the flight still flies)."""
    ids = plan.ids
    land = land_in_place_conflicts(plan, radius_m)
    rtl = rtl_conflicts(plan, radius_m) if choice != "land" and (choice == "rtl" or land) else []
    action = choice if choice in ("land", "rtl") else ("rtl" if land and not rtl else "land")
    checks = [Check(None, "failsafe action", True, f"{action} ({'chosen' if choice == action else 'from the plan'})")]

    def listed(pairs: list[tuple[int, int, float, float]], word: str) -> str:
        text = ", ".join(f"{ids[i]} {word} {ids[j]} at t = {t:.1f} s ({d:.2f} m)" for i, j, t, d in pairs[:5])
        return text + (f" and {len(pairs) - 5} more" if len(pairs) > 5 else "")

    if action == "land" and land:
        text = f"landing in place is unsafe for this plan: {listed(land, 'within R above')} (R = {radius_m:g} m)"
        checks.append(Check(None, "failsafe action", True, f"WARNING: {text}; a vehicle would land on another"))
    if action == "rtl" and rtl:
        text = f"RTL is unsafe for this plan: return paths of {listed(rtl, 'and')} pass within R = {radius_m:g} m"
        checks.append(Check(None, "failsafe action", True, f"WARNING: {text} at one altitude"))
    return action, checks
