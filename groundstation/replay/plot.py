"""``gs replay --plot``: planned (dashed) against flown (solid), as one PNG (matplotlib, Agg):
top view, altitude and tracking error over plan time, and the separation (the closest pair at
each instant, mission metric) flown and planned against R, with the pairs that flew below R
named; a show's holds shaded and named, aborts marked."""

from __future__ import annotations

import numpy as np

from groundstation.errors import InputError
from groundstation.recording import Flight
from groundstation.replay.analysis import ReplayReport, flown_tracks


def plot_flight(flight: Flight, report: ReplayReport, path) -> None:
    """Planned (dashed) vs flown (solid): top view, altitude and tracking error over plan time."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    plan = flight.plan
    if plan is None:
        raise InputError(f"{flight.path}: no plan in the recording: nothing to plot against")
    start = next((e for e in flight.events if e.kind == "start" and "t0_ns" in e.data), None)
    t0_ns = int(start.data["t0_ns"]) if start else flight.start_ns or 0
    n = len(plan.ids)
    cmap = matplotlib.colormaps["tab10" if n <= 10 else "turbo"]
    colors = [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]
    tracks = flown_tracks(flight)
    fig = Figure(figsize=(20, 5), layout="constrained")
    ax_xy, ax_z, ax_e, ax_s = fig.subplots(1, 4)
    T = plan.duration_s
    t_fine = np.linspace(0, T, plan.trajectories[0].num_steps * 5 + 1)
    for i, (vid, tr) in enumerate(zip(plan.ids, plan.trajectories)):
        c = colors[i]
        p = tr.sample(t_fine)[0]
        ax_xy.plot(p[:, 0], p[:, 1], "--", color=c, linewidth=1)
        ax_z.plot(t_fine, p[:, 2], "--", color=c, linewidth=1)
        track = tracks.get(vid)
        if track is None or not track.t_ns.size:
            continue
        tp = (track.t_ns - t0_ns) / 1e9
        ax_xy.plot(
            track.position_m[:, 0], track.position_m[:, 1], "-", color=c, linewidth=1.4, label=vid if n <= 10 else None
        )
        ax_z.plot(tp, track.position_m[:, 2], "-", color=c, linewidth=1.4)
        inside = (tp >= 0) & (tp <= T)
        if inside.any():
            err = np.linalg.norm(track.position_m[inside] - tr.sample(tp[inside])[0], axis=1)
            ax_e.plot(tp[inside], err, "-", color=c, linewidth=1.2)
    ax_xy.set(title="top view: planned (dashed) vs flown", xlabel="x east (m)", ylabel="y north (m)")
    ax_xy.set_aspect("equal", adjustable="datalim")
    if n <= 10:
        ax_xy.legend(fontsize=8)
    ax_z.set(title="altitude", xlabel="plan time (s)", ylabel="z up (m)")
    ax_e.set(title="tracking error vs plan", xlabel="plan time (s)", ylabel="m")
    _separation_panel(ax_s, report)
    for f, span in enumerate(plan.formations or []):  # a show: its holds, named
        for ax in (ax_z, ax_e, ax_s):
            ax.axvspan(span.arrive_s, max(span.leave_s, span.arrive_s + 0.05), color="0.5", alpha=0.12, linewidth=0)
        ax_z.text(
            (span.arrive_s + span.leave_s) / 2,
            1.0,
            f"{f + 1}. {span.name}",
            fontsize=8,
            ha="center",
            va="bottom",
            color="0.3",
            transform=ax_z.get_xaxis_transform(),
        )
    for a in report.aborts:
        if a.t_s is not None:
            for ax in (ax_z, ax_e, ax_s):
                ax.axvline(a.t_s, color="#c0392b", linestyle=":", linewidth=1.2)
    flags = [" (ABORTED)" if report.aborts else "", " (BELOW R)" if report.below_r else ""]
    fig.suptitle(f"{report.mission}: flown vs planned" + "".join(flags))
    fig.savefig(path, dpi=110)


def _separation_panel(ax, report: ReplayReport) -> None:
    """The closest pair at each instant, flown (solid) and planned (dashed), against R (red)."""
    if report.planned_separation_m is not None and report.planned_separation_t_s is not None:
        ax.plot(report.planned_separation_t_s, report.planned_separation_m, "--", color="0.35", label="planned")
    if report.flown_separation_m is not None and report.separation_t_s is not None:
        ax.plot(report.separation_t_s, report.flown_separation_m, "-", color="#1f77b4", linewidth=1.4, label="flown")
    if report.radius_m is not None:
        ax.axhline(report.radius_m, color="#c0392b", linewidth=1.2, label=f"R = {report.radius_m:g} m")
    for b in report.below_r[:5]:
        ax.plot([b.t_s], [b.closest_m], "v", color="#c0392b")
        ax.annotate(f"{b.pair[0]}-{b.pair[1]} {b.closest_m:.2f} m", (b.t_s, b.closest_m), fontsize=8, color="#c0392b")
    ax.set(title="separation (closest pair) vs R", xlabel="plan time (s)", ylabel="m (mission metric)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
