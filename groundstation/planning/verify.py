"""Independent checks of a plan (``gs check``): they use the plan's samples and the mission only.

Nothing here trusts the solver. Checks, all in continuous time where it matters:

- time grid: ``K + 1`` samples, ``t_k = k h`` with the mission's ``h`` and ``T``;
- consistency: samples are the exact integrals of the accelerations
  (``p[k+1] = p[k] + h v[k] + h^2/2 a[k]``, ``v[k+1] = v[k] + h a[k]``);
- boundary conditions: start and goal positions, ``v_0 = v_K = 0``, ``a_0 = a_K = 0``;
- per-axis limits: position box over the whole quadratic path, velocity (piecewise linear, so
  the samples bound it), acceleration, jerk ``(a_k - a_{k-1}) / h`` including the step to the
  final hover;
- separation ``||E (p_i(t) - p_j(t))|| >= R`` for all ``t`` and every pair (exact minimum per step);
- obstacle clearance for all ``t``;
- for a show's plan, every formation: reached ``transition_s`` after the one before is left (as
  the show says, or any whole number of steps for ``auto``), held ``hold_s``, each vehicle at rest
  (``v = 0``, ``a = 0``) on its assigned point for the whole hold, the assignment a permutation
  (the identity for ``assign: fixed``), and the plan ending when the last hold does.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from groundstation.arrays import FloatArray
from groundstation.mission import Sphere
from groundstation.planning import collisions as col
from groundstation.trajectory import Plan

#: Tolerances of the checks. Plans are exact integrals of their accelerations, so only float
#: rounding separates them from the constraints.
POSITION_TOL_M = 1e-6
RATE_TOL = 1e-6  # relative, for velocity / acceleration / jerk limits
SEPARATION_TOL_M = 1e-9


@dataclass
class VerifyReport:
    ok: bool
    violations: list[str] = field(default_factory=list)
    min_separation_m: float = float("inf")
    closest_pair: tuple[str, str] | None = None
    closest_time_s: float | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "violations": self.violations,
            "min_separation_m": None if not np.isfinite(self.min_separation_m) else self.min_separation_m,
            "closest_pair": list(self.closest_pair) if self.closest_pair else None,
            "closest_time_s": self.closest_time_s,
        }


def _position_extremes(p: FloatArray, v: FloatArray, a: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """Per vehicle, per axis: min and max of the quadratic path over all steps (exact)."""
    lo = np.minimum(p[:, :-1], p[:, 1:])
    hi = np.maximum(p[:, :-1], p[:, 1:])
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(a[:, :-1] != 0, -v[:, :-1] / a[:, :-1], -1.0)
    inside = (tau > 0) & (tau < h)
    ext = p[:, :-1] + v[:, :-1] * tau + 0.5 * a[:, :-1] * tau * tau
    lo = np.where(inside, np.minimum(lo, ext), lo)
    hi = np.where(inside, np.maximum(hi, ext), hi)
    return lo.min(axis=1), hi.max(axis=1)


def verify_plan(plan: Plan) -> VerifyReport:
    """Check ``plan`` against its mission."""
    m = plan.mission
    v_ = []
    ids = plan.ids
    h = float(m.step_s)
    K = m.num_steps
    if [tr.vehicle_id for tr in plan.trajectories] != m.ids:
        v_.append(f"vehicles: plan has {ids}, mission has {m.ids}")
        return VerifyReport(False, v_)
    for tr in plan.trajectories:
        if tr.position_m.shape != (K + 1, 3) or abs(tr.step_s - h) > 1e-12:
            v_.append(
                f"{tr.vehicle_id}: expected {K + 1} samples every {h:g} s, got "
                f"{tr.position_m.shape[0]} every {tr.step_s:g} s"
            )
    if v_:
        return VerifyReport(False, v_)
    p, v, a = plan.positions_m(), plan.velocities_mps(), plan.accelerations_mps2()
    goals = m.goals_m if plan.assignment is None else m.goals_m[np.asarray(plan.assignment)]
    lim = m.limits

    # consistency: exact integrals
    p_next = p[:, :-1] + h * v[:, :-1] + 0.5 * h * h * a[:, :-1]
    v_next = v[:, :-1] + h * a[:, :-1]
    scale_p = 1.0 + np.abs(p).max()
    for n, name in enumerate(ids):
        ep = np.abs(p_next[n] - p[n, 1:]).max()
        ev = np.abs(v_next[n] - v[n, 1:]).max()
        if ep > 1e-9 * scale_p or ev > 1e-9 * (1 + np.abs(v).max()):
            v_.append(
                f"{name}: samples are not the integrals of the accelerations "
                f"(position error {ep:.2e} m, velocity error {ev:.2e} m/s)"
            )

    # boundary conditions
    for n, name in enumerate(ids):
        if np.abs(p[n, 0] - m.starts_m[n]).max() > POSITION_TOL_M:
            v_.append(f"{name}: starts at {p[n, 0].round(4).tolist()}, mission start {m.starts_m[n].tolist()}")
        if np.abs(p[n, K] - goals[n]).max() > POSITION_TOL_M:
            v_.append(f"{name}: ends at {p[n, K].round(4).tolist()}, goal {goals[n].tolist()}")
        for k, what in ((0, "start"), (K, "end")):
            if np.abs(v[n, k]).max() > 1e-9:
                v_.append(f"{name}: not at rest at the {what} (v = {v[n, k].round(6).tolist()} m/s)")
            if np.abs(a[n, k]).max() > 1e-9:
                v_.append(f"{name}: not hovering at the {what} (a = {a[n, k].round(6).tolist()} m/s^2)")

    # limits
    axes = "xyz"
    lo, hi = _position_extremes(p, v, a, h)
    for n, name in enumerate(ids):
        for d in range(3):
            if lo[n, d] < lim.position_min_m[d] - POSITION_TOL_M:
                v_.append(
                    f"{name}: position {axes[d]} reaches {lo[n, d]:.4f} m below position_min_m "
                    f"{lim.position_min_m[d]:g}"
                )
            if hi[n, d] > lim.position_max_m[d] + POSITION_TOL_M:
                v_.append(
                    f"{name}: position {axes[d]} reaches {hi[n, d]:.4f} m above position_max_m "
                    f"{lim.position_max_m[d]:g}"
                )
    jerk = np.diff(a, axis=1) / h  # includes a_K = 0
    for label, arr, bound, unit in (
        ("velocity", v, lim.velocity_max_mps, "m/s"),
        ("acceleration", a, lim.acceleration_max_mps2, "m/s^2"),
        ("jerk", jerk, lim.jerk_max_mps3, "m/s^3"),
    ):
        peak = np.abs(arr).max(axis=1)  # (N, 3)
        for n, name in enumerate(ids):
            for d in range(3):
                if peak[n, d] > bound[d] * (1 + RATE_TOL) + 1e-12:
                    v_.append(f"{name}: {label} {axes[d]} reaches {peak[n, d]:.4f} {unit}, limit {bound[d]:g}")

    # separation, exact in continuous time
    scale = col.metric_scale(m.vertical_scale)
    R = float(m.radius_m)
    report = VerifyReport(True)
    if len(ids) > 1:
        dist, i, j, t, (bi, bj, bk, bd, bt) = col.closest_approach(
            p, v, a, h, R, scale, search_radius_m=max(R, 1.0) * 4
        )
        if np.isfinite(dist):
            report.min_separation_m = dist
            report.closest_pair = (ids[i], ids[j])
            report.closest_time_s = t
        bad = bd < R - SEPARATION_TOL_M
        order = np.argsort(bd[bad])
        seen: set[tuple[int, int]] = set()
        for idx in order:
            ii, jj = int(bi[bad][idx]), int(bj[bad][idx])
            if (ii, jj) in seen:
                continue
            seen.add((ii, jj))
            v_.append(
                f"{ids[ii]} and {ids[jj]}: {bd[bad][idx]:.4f} m apart at t = "
                f"{bk[bad][idx] * h + bt[bad][idx]:.3f} s, radius of avoidance {R:g} m"
            )

    # obstacles, exact in continuous time
    for o, ob in enumerate(m.obstacles):
        if isinstance(ob, Sphere):
            clr, tau = col.sphere_segment_distance(p, v, a, h, np.asarray(ob.center_m, float), ob.radius_m)
            kind = "sphere"
        else:
            clr, tau = col.cylinder_segment_distance(
                p, v, a, h, np.asarray(ob.center_m, float), ob.radius_m, ob.z_min_m, ob.z_max_m
            )
            kind = "cylinder"
        for n, name in enumerate(ids):
            worst = int(np.argmin(clr[n]))
            if clr[n, worst] < -POSITION_TOL_M:
                v_.append(
                    f"{name}: {-clr[n, worst]:.4f} m inside obstacles[{o}] ({kind}) at "
                    f"t = {worst * h + tau[n, worst]:.3f} s"
                )
    if plan.formations is not None:
        v_ += formation_violations(plan)
    report.violations = v_
    report.ok = not v_
    return report


def formation_violations(plan: Plan) -> list[str]:
    """The formation checks of a show's plan (module docstring, last item)."""
    show, spans = plan.show, plan.formations
    if spans is None:  # not a show's plan
        return []
    if show is None:
        return ["formations: the plan lists formations but holds no show to check them against"]
    if [f.name for f in spans] != [f.name for f in show.formations]:
        return [f"formations: plan has {[f.name for f in spans]}, show has {[f.name for f in show.formations]}"]
    h = float(plan.step_s)
    n = len(plan.ids)
    p, v, a = plan.positions_m(), plan.velocities_mps(), plan.accelerations_mps2()
    out: list[str] = []
    left = 0.0
    for span, formation in zip(spans, show.formations):
        tag = f"formation {span.name!r}"
        transition, hold = span.arrive_s - left, span.leave_s - span.arrive_s
        ka, kl = int(round(span.arrive_s / h)), int(round(span.leave_s / h))
        if (
            abs(ka * h - span.arrive_s) > 1e-6
            or abs(kl * h - span.leave_s) > 1e-6
            or not 0 < ka <= kl <= p.shape[1] - 1
        ):
            out.append(f"{tag}: arrive_s {span.arrive_s:g} / leave_s {span.leave_s:g} are not steps of the plan")
            break
        if formation.transition_s is not None and abs(transition - formation.transition_s) > 1e-6:
            out.append(
                f"{tag}: reached {transition:g} s after the previous one, transition_s is {formation.transition_s:g}"
            )
        if abs(hold - formation.hold_s) > 1e-6:
            out.append(f"{tag}: held {hold:g} s, hold_s is {formation.hold_s:g}")
        assignment = np.asarray(span.assignment, dtype=int)
        if assignment.shape != (n,) or sorted(assignment.tolist()) != list(range(n)):
            out.append(f"{tag}: assignment {span.assignment} is not a permutation of the {n} points")
            continue
        if formation.assign == "fixed" and (assignment != np.arange(n)).any():
            out.append(f"{tag}: assign is fixed, but the plan assigns {span.assignment}")
        target = formation.points_m[assignment]  # (n, 3)
        off = np.abs(p[:, ka : kl + 1] - target[:, None, :]).max(axis=(1, 2))
        moving = np.abs(v[:, ka : kl + 1]).max(axis=(1, 2))
        pushing = np.abs(a[:, ka:kl]).max(axis=(1, 2)) if kl > ka else np.zeros(n)
        for i, vid in enumerate(plan.ids):
            if off[i] > POSITION_TOL_M:
                out.append(f"{vid}: {off[i]:.4f} m off its point {assignment[i]} of {tag} while holding it")
            elif moving[i] > 1e-9 or pushing[i] > 1e-9:
                out.append(
                    f"{vid}: not at rest while holding {tag} (|v| {moving[i]:.2e} m/s, |a| {pushing[i]:.2e} m/s^2)"
                )
        left = span.leave_s
    if spans and abs(spans[-1].leave_s - plan.duration_s) > 1e-6:
        out.append(
            f"formations: the plan lasts {plan.duration_s:g} s, the last formation is left at {spans[-1].leave_s:g} s"
        )
    return out


def plan_summary(plan: Plan) -> dict[str, Any]:
    """Per-vehicle figures for the ``gs plan`` table and ``--json``: path length, peaks, closest."""
    m = plan.mission
    h = plan.step_s
    p, v, a = plan.positions_m(), plan.velocities_mps(), plan.accelerations_mps2()
    # path length: speed integrated exactly enough by 8 sub-samples per step
    sub = np.linspace(0.0, h, 9)
    pts = (
        p[:, :-1, None]
        + v[:, :-1, None] * sub[None, None, :, None]
        + 0.5 * a[:, :-1, None] * (sub**2)[None, None, :, None]
    )
    length = np.linalg.norm(np.diff(pts, axis=2), axis=-1).sum(axis=(1, 2))
    speed = np.linalg.norm(v, axis=-1).max(axis=1)
    accel = np.linalg.norm(a, axis=-1).max(axis=1)
    scale = col.metric_scale(m.vertical_scale)
    R = float(m.radius_m)
    d, j, t = col.closest_approach_per_vehicle(p, v, a, h, scale, search_radius_m=max(4 * R, 2.0))
    vehicles = []
    for n, name in enumerate(plan.ids):
        vehicles.append(
            {
                "id": name,
                "path_length_m": float(length[n]),
                "max_speed_mps": float(speed[n]),
                "max_acceleration_mps2": float(accel[n]),
                "closest_approach_m": float(d[n]) if np.isfinite(d[n]) else None,
                "closest_to": plan.ids[j[n]] if j[n] >= 0 else None,
                "closest_at_s": float(t[n]) if j[n] >= 0 else None,
            }
        )
    finite = [x["closest_approach_m"] for x in vehicles if x["closest_approach_m"] is not None]
    return {"vehicles": vehicles, "effort": plan.effort(), "min_separation_m": min(finite) if finite else None}
