"""``gs show``: one PNG that tells whether a plan is good, at a glance.

Panels: (a) the 3D paths with starts (circles), goals (stars) and obstacles at equal scale on all
axes; (b) the smallest pairwise distance in the mission's metric ``||(dx, dy, dz / s)||`` over
time, sampled exactly between steps, against the avoidance radius ``R``; (c) each vehicle's speed
``||v||`` against the per-axis velocity limit; (d) each vehicle's largest per-axis acceleration
``max(|ax|, |ay|, |az|)`` against the acceleration limit; (e) SCP convergence per iteration.
For a show, (a) marks every formation's points and names it, (b)-(d) shade each hold and name its
formation, and (e) draws the legs' iterations one after the other.

Uses matplotlib's object API on an Agg canvas (no pyplot, no global state).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.layout_engine import ConstrainedLayoutEngine  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from groundstation.mission import Sphere  # noqa: E402
from groundstation.trajectory import Plan  # noqa: E402

LIMIT_STYLE = {"color": "#c0392b", "linestyle": "--", "linewidth": 1.4}
SHOW_LEGEND_UP_TO = 10  # vehicles; beyond that a legend is noise


def vehicle_colors(n: int) -> list:
    """tab10 for up to 10 vehicles (as in Foxglove, see recording.PALETTE_RGB), else a spread of turbo."""
    if n <= 10:
        return [matplotlib.colormaps["tab10"](i) for i in range(n)]
    return [matplotlib.colormaps["turbo"](x) for x in np.linspace(0.05, 0.95, n)]


def min_pairwise_distance(plan: Plan, subsamples: int | None = None):
    """Smallest distance over all vehicle pairs at finely sampled times.

    Distances are in the mission's metric ``||(dx, dy, dz / vertical_scale)||``; the paths are
    sampled exactly (``Trajectory.sample``) ``subsamples`` times per step. Returns ``(t_s, d_m,
    pair)``: times (n,), the minimum distance at each time (n,), and for each time the index pair
    ``(i, j)`` attaining it (n, 2). With fewer than two vehicles ``d_m`` is all ``inf``. The
    default ``subsamples`` is 10, fewer for big fleets and long plans (at most about 2e8 pair
    distances in all, at least one sample per step).
    """
    if subsamples is None:
        pairs_x_steps = len(plan.trajectories) ** 2 / 2 * plan.trajectories[0].num_steps
        subsamples = int(np.clip(2e8 // max(pairs_x_steps, 1), 1, 10))
    t = np.linspace(0.0, plan.duration_s, plan.trajectories[0].num_steps * subsamples + 1)
    scale = np.array([1.0, 1.0, 1.0 / plan.mission.vertical_scale])
    p = np.stack([tr.sample(t)[0] for tr in plan.trajectories]) * scale  # (N, n, 3)
    d_min = np.full(t.shape, np.inf)
    pair = np.zeros((t.size, 2), dtype=int)
    for i in range(len(p) - 1):
        d = np.linalg.norm(p[i + 1 :] - p[i], axis=2)  # (N-i-1, n)
        j = np.argmin(d, axis=0)
        d_i = d[j, np.arange(t.size)]
        better = d_i < d_min
        d_min[better] = d_i[better]
        pair[better] = np.column_stack([np.full(better.sum(), i), i + 1 + j[better]])
    return t, d_min, pair


def _per_axis_label(values: np.ndarray) -> list[tuple[float, str]]:
    """Distinct per-axis limit values with the axes they bound: [(3.0, 'x, y, z'), ...]."""
    out: dict[float, list[str]] = {}
    for axis, v in zip("xyz", np.asarray(values, float)):
        out.setdefault(float(v), []).append(axis)
    return [(v, ", ".join(axes)) for v, axes in out.items()]


# ---------------------------------------------------------------------------------------------
# Panels
# ---------------------------------------------------------------------------------------------


def _draw_obstacles(ax, mission, z_lo: float, z_hi: float) -> None:
    u = np.linspace(0, 2 * np.pi, 25)
    for ob in mission.obstacles:
        style = {"color": "0.35", "linewidth": 0.6, "alpha": 0.55}
        if isinstance(ob, Sphere):
            v = np.linspace(0, np.pi, 13)
            c, r = ob.center_m, ob.radius_m
            x = c[0] + r * np.outer(np.cos(u), np.sin(v))
            y = c[1] + r * np.outer(np.sin(u), np.sin(v))
            z = c[2] + r * np.outer(np.ones_like(u), np.cos(v))
            ax.plot_surface(x, y, z, color="0.6", alpha=0.12, linewidth=0, shade=False)
            ax.plot_wireframe(x, y, z, **style)
        else:
            lo, hi = max(ob.z_min_m, z_lo), min(ob.z_max_m, z_hi)
            if lo >= hi:
                continue
            zz = np.linspace(lo, hi, 5)
            x = ob.center_m[0] + ob.radius_m * np.cos(u)
            y = ob.center_m[1] + ob.radius_m * np.sin(u)
            X, Z = np.meshgrid(x, zz)
            Y, _ = np.meshgrid(y, zz)
            ax.plot_surface(X, Y, Z, color="0.6", alpha=0.12, linewidth=0, shade=False)
            ax.plot_wireframe(X, Y, Z, rstride=1, cstride=2, **style)


def _equal_3d_limits(ax, points: np.ndarray, min_fraction: float = 0.3) -> None:
    """Equal scale on x, y, z: limits around ``points`` (n, 3), a flat box grown to at least
    ``min_fraction`` of the largest span so that it stays readable, and a matching box aspect."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = np.maximum(hi - lo, 1e-6)
    span = np.maximum(span, min_fraction * span.max()) * 1.08
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - span[0] / 2, mid[0] + span[0] / 2)
    ax.set_ylim(mid[1] - span[1] / 2, mid[1] + span[1] / 2)
    ax.set_zlim(mid[2] - span[2] / 2, mid[2] + span[2] / 2)
    ax.set_box_aspect(tuple(span), zoom=0.95)


def _draw_paths(ax, plan: Plan, colors) -> None:
    t = np.linspace(0.0, plan.duration_s, plan.trajectories[0].num_steps * 4 + 1)
    paths = [tr.sample(t)[0] for tr in plan.trajectories]
    allp = np.concatenate(paths)
    z_lo, z_hi = allp[:, 2].min() - 0.5, allp[:, 2].max() + 0.5
    _draw_obstacles(ax, plan.mission, z_lo, z_hi)
    for tr, p, c in zip(plan.trajectories, paths, colors):
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=c, linewidth=1.8, label=tr.vehicle_id)
        ax.scatter(*p[0], color=c, marker="o", s=45, edgecolors="k", linewidths=0.6, depthshade=False)
        ax.scatter(*p[-1], color=c, marker="*", s=170, edgecolors="k", linewidths=0.6, depthshade=False)
    _draw_formation_points(ax, plan)
    bounds = [allp]
    for ob in plan.mission.obstacles:
        if isinstance(ob, Sphere):
            bounds.append(np.array([ob.center_m - ob.radius_m, ob.center_m + ob.radius_m]))
        else:
            r = ob.radius_m
            bounds.append(
                np.array(
                    [
                        [ob.center_m[0] - r, ob.center_m[1] - r, max(ob.z_min_m, z_lo)],
                        [ob.center_m[0] + r, ob.center_m[1] + r, min(ob.z_max_m, z_hi)],
                    ]
                )
            )
    _equal_3d_limits(ax, np.concatenate(bounds))
    ax.view_init(elev=28, azim=-60)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_zlabel("z up [m]")
    ax.set_title(
        "(a) paths: start ○, goal ★" + (", obstacles grey" if plan.mission.obstacles else ""), loc="left", fontsize=11
    )
    handles = [
        Line2D([], [], marker="o", color="0.3", linestyle="", markeredgecolor="k", label="start"),
        Line2D([], [], marker="*", color="0.3", linestyle="", markersize=12, markeredgecolor="k", label="goal"),
    ]
    if len(plan.trajectories) <= SHOW_LEGEND_UP_TO:
        handles = [
            Line2D([], [], color=c, linewidth=2, label=tr.vehicle_id) for tr, c in zip(plan.trajectories, colors)
        ] + handles
    ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.8, ncol=2 if len(handles) > 6 else 1)


def _draw_formation_points(ax, plan: Plan) -> None:
    """A show's formations on the 3D paths: every point as a small grey square, the formation's
    number and name above its points."""
    if plan.show is None:
        return
    for f, formation in enumerate(plan.show.formations):
        pts = formation.points_m
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], marker="s", s=14, color="0.45", alpha=0.7, depthshade=False)
        top = pts[np.argmax(pts[:, 2])]
        ax.text(
            pts[:, 0].mean(),
            pts[:, 1].mean(),
            top[2] + 0.4,
            f"{f + 1}. {formation.name}",
            fontsize=9,
            ha="center",
            color="0.2",
        )


def _shade_holds(ax, plan: Plan, label_y: float | None = None) -> None:
    """A show's holds as grey spans over time, each named (at ``label_y``, data units) once."""
    formations = plan.formations or []
    for f, span in enumerate(formations):
        if span.leave_s > span.arrive_s:
            ax.axvspan(span.arrive_s, span.leave_s, color="0.5", alpha=0.12, linewidth=0)
        else:
            ax.axvline(span.arrive_s, color="0.5", alpha=0.5, linewidth=1)
        if label_y is not None:
            ax.text(
                (span.arrive_s + span.leave_s) / 2,
                label_y,
                f"{f + 1}. {span.name}",
                ha="center",
                va="top",
                fontsize=8,
                color="0.3",
                rotation=90 if len(formations) > 6 else 0,
            )


def _draw_separation(ax, plan: Plan) -> None:
    mission = plan.mission
    R = mission.radius_m
    ax.set_title("(b) closest pair distance vs. R", loc="left", fontsize=11)
    ax.set_xlabel("t [s]")
    metric = "‖(dx, dy, dz)‖" if mission.vertical_scale == 1 else f"‖(dx, dy, dz/{mission.vertical_scale:g})‖"
    ax.set_ylabel(f"min over pairs {metric} [m]")
    if len(plan.trajectories) < 2:
        ax.text(0.5, 0.5, "one vehicle: no pairs", ha="center", va="center", transform=ax.transAxes)
        return
    t, d, pair = min_pairwise_distance(plan)
    ax.plot(t, d, color="#2c3e50", linewidth=1.6, label="closest pair (exact, 10 samples per step)")
    ax.axhline(R, label=f"R = {R:g} m", **LIMIT_STYLE)
    top = max(d.max(), R) * 1.5  # headroom for the legend and the note
    ax.fill_between(t, 0, R, color="#c0392b", alpha=0.07, linewidth=0)
    ax.set_ylim(0, top)
    ax.set_xlim(0, plan.duration_s)
    _shade_holds(ax, plan, label_y=top * 0.8)
    k = int(np.argmin(d))
    i, j = pair[k]
    ids = plan.ids
    ok = d[k] >= R * (1 - 1e-9)
    ax.plot(t[k], d[k], "o", color="#27ae60" if ok else "#c0392b", markersize=7, zorder=5)
    text = (
        f"closest: {ids[i]}–{ids[j]}\n{d[k]:.3f} m at t = {t[k]:.2f} s\n"
        f"({d[k] / R:.0%} of R{'' if ok else ', VIOLATION'})"
    )
    ax.annotate(
        text,
        (t[k], d[k]),
        xytext=(0.98, 0.96),
        textcoords="axes fraction",
        ha="right",
        va="top",
        fontsize=9,
        arrowprops={"arrowstyle": "->", "color": "0.4"},
        bbox={"boxstyle": "round", "fc": "white", "ec": "0.7"},
    )
    ax.legend(loc="upper left", fontsize=8)


def _draw_speed(ax, plan: Plan, colors) -> None:
    t = np.linspace(0.0, plan.duration_s, plan.trajectories[0].num_steps * 4 + 1)
    top = 0.0
    for tr, c in zip(plan.trajectories, colors):
        speed = np.linalg.norm(tr.sample(t)[1], axis=1)
        top = max(top, float(speed.max()))
        ax.plot(t, speed, color=c, linewidth=1.3)
    for value, axes in _per_axis_label(plan.mission.limits.velocity_max_mps):
        ax.axhline(value, label=f"per-axis limit |v_{axes.replace(', ', '|,|v_')}| ≤ {value:g} m/s", **LIMIT_STYLE)
    ax.plot([], [], color="0.3", label="speed ‖v‖ per vehicle (the norm may exceed a per-axis limit)")
    _shade_holds(ax, plan)
    ax.set_title("(c) speed", loc="left", fontsize=11)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖v‖ [m/s]")
    ax.set_xlim(0, plan.duration_s)
    ax.set_ylim(0, 1.3 * max(top, float(plan.mission.limits.velocity_max_mps.max())))
    ax.legend(loc="upper right", fontsize=8)


def _draw_acceleration(ax, plan: Plan, colors) -> None:
    t = plan.trajectories[0].t_s
    worst = 0.0
    for tr, c in zip(plan.trajectories, colors):
        a = np.abs(tr.acceleration_mps2).max(axis=1)
        worst = max(worst, float(a.max()))
        ax.step(t, a, where="post", color=c, linewidth=1.2)
    for value, axes in _per_axis_label(plan.mission.limits.acceleration_max_mps2):
        ax.axhline(value, label=f"limit on {axes}: {value:g} m/s²", **LIMIT_STYLE)
    ax.plot([], [], color="0.3", label="max(|ax|, |ay|, |az|) per vehicle (held over each step)")
    _shade_holds(ax, plan)
    ax.set_title(f"(d) acceleration (largest axis; worst {worst:.2f} m/s²)", loc="left", fontsize=11)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max-abs axis acceleration [m/s²]")
    ax.set_xlim(0, plan.duration_s)
    ax.set_ylim(0, 1.3 * max(worst, float(plan.mission.limits.acceleration_max_mps2.max())))
    ax.legend(loc="upper right", fontsize=8)


def _draw_convergence(ax, stats: dict) -> None:
    iterations = [it for it in (stats or {}).get("iterations") or [] if isinstance(it, dict)]
    legs = [leg for leg in (stats or {}).get("legs") or [] if isinstance(leg, dict)]
    starts = []  # a show: the legs' iterations one after the other, numbered on
    for leg in legs:
        starts.append((len(iterations), leg.get("formation", "")))
        iterations += [
            {**it, "iteration": len(iterations) + k}
            for k, it in enumerate(leg.get("iterations") or [])
            if isinstance(it, dict)
        ]
    solver = (stats or {}).get("solver")
    title = "(e) SCP convergence" + (f" ({solver})" if solver else "") + (", legs in turn" if legs else "")
    ax.set_title(title, loc="left", fontsize=11)
    if not iterations:
        ax.text(
            0.5,
            0.5,
            "no solver iterations recorded in this plan",
            ha="center",
            va="center",
            transform=ax.transAxes,
            color="0.4",
        )
        ax.set_xticks([])
        ax.set_yticks([])
        return

    def series(key):
        return np.array([float(it.get(key, np.nan)) if it.get(key) is not None else np.nan for it in iterations])

    k = series("iteration")
    k = np.where(np.isnan(k), np.arange(len(iterations)), k)
    violation, trust, objective = series("max_violation_m"), series("trust_region_m"), series("objective")
    handles = []
    if np.isfinite(violation).any():
        handles += ax.plot(k, violation, "o-", color="#c0392b", markersize=4, label="worst violation [m]")
    if np.isfinite(trust).any():
        handles += ax.plot(k, trust, "s-", color="#2980b9", markersize=4, label="trust-region radius [m]")
    # Log scale for metres, but zero violations (the usual end state) must stay visible: symlog,
    # linear below 0.1 mm.
    ax.set_yscale("symlog", linthresh=1e-4)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("SCP iteration")
    ax.set_ylabel("metres (log above 0.1 mm)")
    if np.isfinite(objective).any():
        ax2 = ax.twinx()
        handles += ax2.plot(k, objective, "^-", color="#27ae60", markersize=4, label="objective")
        obj = objective[np.isfinite(objective)]
        if obj.min() > 0 and obj.max() / obj.min() > 20:
            ax2.set_yscale("log")
        ax2.set_ylabel("objective", color="#27ae60")
    ax.xaxis.get_major_locator().set_params(integer=True)
    for k0, _name in starts[1:]:
        ax.axvline(k0 - 0.5, color="0.6", linewidth=0.8)
    for k0, name in starts:
        ax.text(k0, 1.0, name, transform=ax.get_xaxis_transform(), fontsize=7, color="0.35", va="bottom")
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, fontsize=8, frameon=False)


# ---------------------------------------------------------------------------------------------


def _title(plan: Plan) -> str:
    m = plan.mission
    line1 = (
        f"{m.name}:  N = {len(plan.trajectories)} vehicles,  T = {plan.duration_s:g} s,  "
        f"h = {plan.step_s:g} s,  R = {m.radius_m:g} m"
    )
    if plan.formations is not None:
        line1 += f",  {len(plan.formations)} formations"
    if m.vertical_scale != 1:
        line1 += f"  (vertical scale {m.vertical_scale:g})"
    facts = [f"effort ∫‖a‖² dt = {plan.effort():.3g} m²/s³"]
    stats = plan.stats or {}
    if stats.get("iterations"):
        facts.append(f"{len(stats['iterations'])} SCP iterations")
    if stats.get("legs"):
        facts.append(
            f"{sum(max(len(leg.get('iterations') or []) - 1, 0) for leg in stats['legs'])} SCP "
            f"iterations over {len(stats['legs'])} legs"
        )
    if isinstance(stats.get("solve_time_s"), (int, float)):
        facts.append(f"solved in {stats['solve_time_s']:.2f} s")
    return line1 + "\n" + ",  ".join(facts)


def plot_plan(plan: Plan, path_png, dpi: int = 110) -> Path:
    """Draw ``plan`` (panels in the module docstring) into the PNG ``path_png``; returns its path."""
    fig = plan_figure(plan, dpi)
    path = Path(path_png)
    fig.savefig(path, format="png")
    return path


def plan_figure(plan: Plan, dpi: int = 110) -> Figure:
    """The ``gs show`` figure of ``plan`` (panels in the module docstring)."""
    colors = vehicle_colors(len(plan.trajectories))
    fig = Figure(figsize=(19, 10), dpi=dpi, layout="constrained")
    engine = fig.get_layout_engine()
    assert isinstance(engine, ConstrainedLayoutEngine)  # layout="constrained"
    engine.set(wspace=0.05)  # room for the 3D panel's z label
    grid = fig.add_gridspec(2, 3, width_ratios=[1.45, 1, 1])
    _draw_paths(fig.add_subplot(grid[:, 0], projection="3d"), plan, colors)
    _draw_separation(fig.add_subplot(grid[0, 1]), plan)
    _draw_speed(fig.add_subplot(grid[0, 2]), plan, colors)
    _draw_acceleration(fig.add_subplot(grid[1, 1]), plan, colors)
    _draw_convergence(fig.add_subplot(grid[1, 2]), plan.stats)
    for ax in fig.axes:
        if ax.name != "3d":
            ax.grid(True, alpha=0.3)
    fig.suptitle(_title(plan), fontsize=14)
    return fig
