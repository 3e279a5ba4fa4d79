"""The flight's report: the preflight checks, per vehicle what was flown, the streaming statistics.

``gs upload`` prints ``FlightReport.format()`` on stdout, or ``to_json()`` with ``--json``
(docs/flying.md, "End"); an aborted flight's report rides on its ``FlightAborted`` as ``report``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from groundstation.mavlink.frame_filter import RxRejects
from groundstation.mavlink.telemetry import VehicleState


@dataclass
class Check:
    """One preflight check: a vehicle's (or the fleet's, ``vehicle_id`` None), passed or not."""

    vehicle_id: str | None
    name: str
    ok: bool
    detail: str

    def __post_init__(self) -> None:
        self.ok = bool(self.ok)

    def __str__(self) -> str:
        who = f"{self.vehicle_id}: " if self.vehicle_id else ""
        return f"{'ok  ' if self.ok else 'FAIL'} {who}{self.name}: {self.detail}"


@dataclass
class VehicleReport:
    id: str
    system_id: int
    autopilot: str
    goal_error_m: float | None
    max_tracking_error_m: float | None
    rms_tracking_error_m: float | None
    closest_approach_m: float | None
    closest_to: str | None
    final_mode: str
    landed: bool


@dataclass
class StreamStats:
    """What the setpoint stream did (written by the I/O thread): ticks, misses, send-time errors."""

    ticks: int = 0
    missed: int = 0
    setpoints_sent: int = 0
    send_failures: int = 0
    deadlines_s: list[float] = field(default_factory=list)  # each streamed tick's deadline (monotonic s)
    sent_per_tick: list[int] = field(default_factory=list)  # setpoints sent at that deadline
    first_error_s: list[float] = field(default_factory=list)  # first send of a tick - its deadline
    last_error_s: list[float] = field(default_factory=list)  # last send of a tick - its deadline
    rx_frames: int = 0
    rx_rejected: RxRejects = field(default_factory=RxRejects)  # frames refused, by reason (frame_filter)

    def percentile_ms(self, which: str, q: float) -> float | None:
        data = self.first_error_s if which == "first" else self.last_error_s
        return float(np.percentile(np.asarray(data) * 1e3, q)) if data else None


@dataclass
class FlightReport:
    mission: str
    vehicles: list[VehicleReport]
    checks: list[Check]
    aborted: str | None
    dry_run: bool
    stream: StreamStats
    duration_s: float
    radius_m: float

    def below_r(self) -> list[tuple[str, str, float]]:
        """Every pair whose flown closest approach was below R, closest first: (a, b, metres)."""
        pairs: dict[tuple[str, str], float] = {}
        for v in self.vehicles:
            m = v.closest_approach_m
            if m is not None and math.isfinite(m) and m < self.radius_m and v.closest_to:
                a, b = sorted((v.id, v.closest_to))
                pairs[(a, b)] = min(m, pairs.get((a, b), math.inf))
        return sorted(((a, b, m) for (a, b), m in pairs.items()), key=lambda p: p[2])

    def to_json(self) -> dict[str, Any]:
        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else round(float(x), 4)

        below = self.below_r()
        return {
            "mission": self.mission,
            "dry_run": self.dry_run,
            "aborted": self.aborted,
            "radius_m": self.radius_m,
            "closest_approach_below_r": bool(below),
            "below_r": [{"pair": [a, b], "closest_m": num(m)} for a, b, m in below],
            "checks": [
                {"vehicle_id": c.vehicle_id, "name": c.name, "ok": c.ok, "detail": c.detail} for c in self.checks
            ],
            "vehicles": [
                {
                    "id": v.id,
                    "system_id": v.system_id,
                    "autopilot": v.autopilot,
                    "goal_error_m": num(v.goal_error_m),
                    "max_tracking_error_m": num(v.max_tracking_error_m),
                    "rms_tracking_error_m": num(v.rms_tracking_error_m),
                    "closest_approach_m": num(v.closest_approach_m),
                    "closest_to": v.closest_to,
                    "final_mode": v.final_mode,
                    "landed": bool(v.landed),
                }
                for v in self.vehicles
            ],
            "stream": {
                "ticks": self.stream.ticks,
                "missed_deadlines": self.stream.missed,
                "setpoints_sent": self.stream.setpoints_sent,
                "send_failures": self.stream.send_failures,
                "send_error_p50_ms": self.stream.percentile_ms("last", 50),
                "send_error_p99_ms": self.stream.percentile_ms("last", 99),
                "rx_rejected": self.stream.rx_rejected.as_dict(),
            },
            "duration_s": round(self.duration_s, 3),
        }

    def format(self) -> str:
        def f(x: float | None, unit: str = "m") -> str:
            return "-" if x is None or not math.isfinite(x) else f"{x:.3f} {unit}"

        lines = []
        if self.dry_run:
            lines.append(f"dry run of {self.mission}: preflight checks")
            lines += [f"  {c}" for c in self.checks]
            return "\n".join(lines)
        head = (
            f"{'vehicle':<10} {'sys':>4} {'autopilot':<9} {'goal error':>11} {'max track':>11} "
            f"{'rms track':>11} {'closest':>10}  {'to':<8} {'final'}"
        )
        lines.append(f"flight {self.mission}: " + (f"ABORTED: {self.aborted}" if self.aborted else "completed"))
        lines.append(head)
        for v in self.vehicles:
            lines.append(
                f"{v.id:<10} {v.system_id:>4} {v.autopilot:<9} {f(v.goal_error_m):>11} "
                f"{f(v.max_tracking_error_m):>11} {f(v.rms_tracking_error_m):>11} "
                f"{f(v.closest_approach_m):>10}  {v.closest_to or '-':<8} "
                f"{v.final_mode}{' landed' if v.landed else ''}"
            )
        s = self.stream
        p50, p99 = s.percentile_ms("last", 50), s.percentile_ms("last", 99)
        lines.append(
            f"streamed {s.setpoints_sent} setpoints in {s.ticks} ticks, {s.missed} deadlines "
            f"missed, send error p50 {p50 or 0:.2f} ms p99 {p99 or 0:.2f} ms; R = {self.radius_m} m"
        )
        if s.rx_rejected.total:
            lines.append(f"rejected {s.rx_rejected.total} received frame(s): {s.rx_rejected.describe()}")
        for a, b, m in self.below_r():
            lines.append(f"BELOW R: {a}-{b} flew {m:.3f} m apart (R = {self.radius_m} m)")
        return "\n".join(lines)


def vehicle_report(v: VehicleState) -> VehicleReport:
    """What was flown by ``v``: goal error, tracking error (max, RMS), closest approach, final state."""
    rms = math.sqrt(v.err_sum_sq / v.err_n) if v.err_n else None
    return VehicleReport(
        v.id,
        v.system_id,
        v.autopilot.name if v.autopilot else "?",
        v.goal_error_m,
        v.err_max_m if v.err_n else None,
        rms,
        v.closest_m if math.isfinite(v.closest_m) else None,
        v.closest_to,
        v.mode,
        v.landed,
    )


def flight_report(
    mission_name: str,
    vehicles: Sequence[VehicleState],
    checks: list[Check],
    aborted: str | None,
    dry_run: bool,
    stream: StreamStats,
    duration_s: float,
    radius_m: float,
) -> FlightReport:
    """The report of a flight (flown, aborted or a dry run) as it stands."""
    return FlightReport(
        mission_name, [vehicle_report(v) for v in vehicles], checks, aborted, dry_run, stream, duration_s, radius_m
    )
