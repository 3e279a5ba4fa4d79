"""``gs replay --plot``: planned (dashed) against flown (solid), as one PNG (matplotlib, Agg):
top view, altitude and tracking error over plan time, a show's holds shaded and named, aborts
marked."""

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
    fig = Figure(figsize=(15, 5), layout="constrained")
    ax_xy, ax_z, ax_e = fig.subplots(1, 3)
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
    for f, span in enumerate(plan.formations or []):  # a show: its holds, named
        for ax in (ax_z, ax_e):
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
            for ax in (ax_z, ax_e):
                ax.axvline(a.t_s, color="#c0392b", linestyle=":", linewidth=1.2)
    fig.suptitle(f"{report.mission}: flown vs planned" + (" (ABORTED)" if report.aborts else ""))
    fig.savefig(path, dpi=110)
