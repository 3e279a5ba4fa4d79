"""A show's formations in a recorded flight: how far each vehicle was from its formation point
while the formation was held (``formation_errors``), and the table ``gs replay`` prints of it
(``format_formations``). ``analysis.analyse_flight`` calls both with the flown tracks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class HoldError:
    """One vehicle in one formation of a show: how far it was from its point while the
    formation was held (every position received from ``arrive_s`` to ``leave_s``; with no hold,
    the position interpolated at ``arrive_s``)."""

    id: str
    point_m: list[float]
    samples: int
    rms_error_m: float | None
    max_error_m: float | None


@dataclass
class FormationReplay:
    name: str
    arrive_s: float
    leave_s: float
    vehicles: list[HoldError]

    @property
    def worst(self) -> HoldError | None:
        known = [v for v in self.vehicles if v.max_error_m is not None]
        return max(known, key=lambda v: v.max_error_m or 0.0) if known else None

    def rms_error_m(self) -> float | None:
        known = [(v.rms_error_m, v.samples) for v in self.vehicles if v.rms_error_m is not None]
        if not known:
            return None
        return math.sqrt(sum(rms**2 * samples for rms, samples in known) / sum(samples for _, samples in known))


def format_formations(formations: list[FormationReplay], f) -> list[str]:
    """Per formation the hold error (rms, max, who), then each vehicle's max error per formation
    (up to eight formations side by side)."""
    lines = [f"  {'formation':<16} {'arrive s':>8} {'leave s':>8} {'rms at point m':>14} {'max m':>7}  worst"]
    for fr in formations:
        w = fr.worst
        lines.append(
            f"  {fr.name[:16]:<16} {fr.arrive_s:8.2f} {fr.leave_s:8.2f} {f(fr.rms_error_m()):>14} "
            f"{f(w.max_error_m) if w else '-':>7}  {w.id if w else '-'}"
        )
    shown = formations[:8]
    lines.append("  max error at the formation point while holding it (m):")
    lines.append(f"  {'vehicle':<10} " + " ".join(f"{fr.name[:9]:>9}" for fr in shown))
    for i, v in enumerate(shown[0].vehicles):
        lines.append(f"  {v.id:<10} " + " ".join(f"{f(fr.vehicles[i].max_error_m):>9}" for fr in shown))
    return lines


def formation_errors(plan, tracks: dict, t0_ns: int, t_stop: float) -> list[FormationReplay]:
    """Each vehicle's distance from its point while each formation of a show was held, from the
    flown ``tracks`` (``flown_tracks``), up to an abort at plan time ``t_stop``."""
    out = []
    for span, formation in zip(plan.formations or [], getattr(plan.show, "formations", [])):
        if span.arrive_s > t_stop:
            break  # never reached: the flight was aborted before
        rows = []
        for i, vid in enumerate(plan.ids):
            point = formation.points_m[span.assignment[i]]
            track = tracks.get(vid)
            rms = mx = None
            n = 0
            if track is not None and track.t_ns.size:
                tp = (track.t_ns - t0_ns) / 1e9
                inside = (tp >= span.arrive_s) & (tp <= min(span.leave_s, t_stop))
                if inside.any():
                    err = np.linalg.norm(track.position_m[inside] - point, axis=1)
                elif tp.size >= 2 and tp.min() <= span.arrive_s <= tp.max():
                    order = np.argsort(tp)
                    at = [np.interp(span.arrive_s, tp[order], track.position_m[order, axis]) for axis in range(3)]
                    err = np.array([np.linalg.norm(np.array(at) - point)])
                else:
                    err = np.zeros(0)
                n = int(err.size)
                if n:
                    rms, mx = float(np.sqrt(np.mean(err * err))), float(err.max())
            rows.append(HoldError(vid, [float(x) for x in point], n, rms, mx))
        out.append(FormationReplay(span.name, span.arrive_s, span.leave_s, rows))
    return out
