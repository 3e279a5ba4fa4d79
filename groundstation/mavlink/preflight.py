"""Readiness and the preflight checks: what must hold before anything is armed.

``readiness`` says what keeps one vehicle from being ready to arm, from its telemetry alone (the
flight waits until it is empty for every vehicle; a backend may add problems of its own).
``preflight_checks`` are the checks ``gs upload --dry-run`` prints and a flight must pass before
it arms: each vehicle ready, battery, landed and disarmed, below its plan start; the fleet no two
vehicles closer than R; with ``--on-finish land``, no vehicle that could only land on another.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from groundstation.mavlink.options import FlightOptions
from groundstation.mavlink.report import Check
from groundstation.mavlink.telemetry import VehicleState, battery_text
from groundstation.trajectory import Plan
from groundstation.wire import mavlink2 as M


def readiness(v: VehicleState, mission_origin: Any, now: float | None = None) -> list[str]:
    """What keeps ``v`` from being ready to arm (empty: ready), at monotonic time ``now``."""
    now = time.monotonic() if now is None else now
    problems = []
    if v.position_t is None or now - v.position_t > 1.0:
        problems.append("no position estimate (LOCAL_POSITION_NED)")
    if mission_origin is not None and v.ekf_origin is None:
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
