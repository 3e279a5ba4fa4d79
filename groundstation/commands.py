"""Command implementations behind ``gs``: load inputs, call the library, format the results.

Each function returns the process exit code; errors are raised as ``groundstation.errors``
exceptions and mapped to exit codes by ``groundstation.cli.main``.
"""

from __future__ import annotations


def _progress_printer():
    """Per-SCP-iteration progress line on stderr (iteration, objective, worst violation, rho, time)."""
    import sys

    def show(entry: dict) -> None:
        rho = entry.get("trust_region_m")
        rho_txt = f"{rho:8.3f} m" if rho is not None else "       -  "
        stage = entry.get("stage") or ("accepted" if entry.get("accepted") else "rejected")
        if entry.get("start") == "coarse":
            stage = (f"start: the plan on {entry['coarse_steps']} coarse steps "
                     f"({entry['coarse_iterations']} iterations, {entry['coarse_time_s']:.2f} s)")
        print(f"  iter {entry['iteration']:3d}  effort {entry['objective']:12.4f}  worst violation "
              f"{entry['max_violation_m']:8.4f} m  trust region {rho_txt}  {entry['time_s']:7.2f} s"
              f"  {stage}", file=sys.stderr, flush=True)

    return show


def plan_command(mission_file: str, output: str | None, solver: str = "osqp", as_json: bool = False,
                 method: str = "auto", auto_duration: bool = False) -> int:
    """``gs plan``: load and validate, plan, verify, write the plan MCAP, print the summary."""
    import json
    import sys
    from pathlib import Path

    from groundstation.mission import load_mission
    from groundstation.planning import plan_mission
    from groundstation.planning.verify import plan_summary
    from groundstation.recording import write_plan_mcap

    mission = load_mission(mission_file)
    out = Path(output) if output else Path(f"{mission.name}.mcap")
    print(f"planning {mission.name}: {len(mission.vehicles)} vehicles, T = {mission.duration_s:g} s, "
          f"h = {mission.step_s:g} s (K = {mission.num_steps}), R = {mission.radius_m:g} m, "
          f"solver {solver}", file=sys.stderr, flush=True)
    if auto_duration:
        from groundstation.planning.duration import shortest_duration

        def probe(t, ok, msg):
            print(f"  T = {t:6.1f} s: {'safe plan' if ok else 'no safe plan (' + msg[:120] + ')'}",
                  file=sys.stderr, flush=True)

        duration_s, plan = shortest_duration(
            mission, lambda m: plan_mission(m, solver=solver, method=method), progress=probe)
        mission = plan.mission
        print(f"shortest safe duration: {duration_s:.1f} s (step {mission.step_s:.4g} s, "
              f"K = {mission.num_steps})", file=sys.stderr)
    else:
        plan = plan_mission(mission, solver=solver, progress=_progress_printer(), method=method)
    write_plan_mcap(out, plan)
    summary = plan_summary(plan)
    stats = plan.stats
    totals = {"plan_file": str(out), "mission": mission.name, "vehicles": len(mission.vehicles),
              "method": stats.get("method"), "solver": solver,
              "solve_time_s": stats.get("solve_time_s"), "iterations": len(stats.get("iterations", [])) - 1,
              "converged": stats.get("converged"), "effort": summary["effort"],
              "min_separation_m": summary["min_separation_m"], "radius_m": mission.radius_m,
              "duration_s": mission.duration_s, "step_s": mission.step_s,
              "assignment": plan.assignment}
    if as_json:
        print(json.dumps({"totals": totals, "vehicles": summary["vehicles"]}, indent=2))
        return 0
    print(format_plan_table(summary["vehicles"]))
    sep = totals["min_separation_m"]
    print(f"\nsolve time {totals['solve_time_s']:.2f} s, {totals['iterations']} SCP iterations "
          f"({totals['method']}), effort {totals['effort']:.4f} m^2/s^3, min separation in continuous "
          f"time {'n/a' if sep is None else f'{sep:.4f} m'} (R = {mission.radius_m:g} m)")
    print(f"plan written to {out}")
    return 0


def format_plan_table(vehicles: list[dict]) -> str:
    """Fixed-width per-vehicle table: path length, max speed, max acceleration, closest approach."""
    head = f"{'vehicle':<12} {'path m':>8} {'max v m/s':>10} {'max a m/s2':>11} {'closest m':>10}  to (at s)"
    lines = [head, "-" * len(head)]
    for v in vehicles:
        close = "-" if v["closest_approach_m"] is None else f"{v['closest_approach_m']:.3f}"
        to = "-" if v["closest_to"] is None else f"{v['closest_to']} ({v['closest_at_s']:.2f})"
        lines.append(f"{v['id']:<12} {v['path_length_m']:8.2f} {v['max_speed_mps']:10.2f} "
                     f"{v['max_acceleration_mps2']:11.2f} {close:>10}  {to}")
    return "\n".join(lines)


def check_command(plan_file: str, as_json: bool = False) -> int:
    """``gs check``: re-verify a plan file; exit 0 when clean, 1 with the violations."""
    import json

    from groundstation.planning.verify import verify_plan
    from groundstation.recording import read_plan_mcap

    plan = read_plan_mcap(plan_file)
    report = verify_plan(plan)
    if as_json:
        print(json.dumps(report.to_json(), indent=2))
    else:
        m = plan.mission
        sep = report.min_separation_m
        sep_txt = "n/a" if sep == float("inf") else f"{sep:.4f} m"
        if report.ok:
            print(f"OK: {plan_file}: {len(plan.trajectories)} vehicles, min separation {sep_txt} in "
                  f"continuous time (R = {m.radius_m:g} m); limits, boundary conditions and obstacles hold")
        else:
            print(f"FAILED: {plan_file}: {len(report.violations)} violation(s)")
            for line in report.violations:
                print(f"  - {line}")
    return 0 if report.ok else 1


def export_command(plan_file: str, fmt: str, output: str | None) -> int:
    """``gs export``: the plan as ``groundstation.plan.v1`` JSON or as CSV, to ``output`` or stdout.

    CSV: header ``vehicle_id,t_s,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,ax_mps2,ay_mps2,az_mps2``, one
    row per vehicle and sample, floats written with ``repr`` so they parse back exactly.
    """
    import csv
    import io
    import json
    import sys

    from groundstation.errors import InputError
    from groundstation.recording import read_plan_mcap

    doc = read_plan_mcap(plan_file).to_json()
    if fmt == "json":
        text = json.dumps(doc) + "\n"
    elif fmt == "csv":
        buf = io.StringIO()
        rows = csv.writer(buf, lineterminator="\n")
        rows.writerow(["vehicle_id", "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
                       "ax_mps2", "ay_mps2", "az_mps2"])
        for v in doc["vehicles"]:
            for t, p, vel, a in zip(v["t_s"], v["position_m"], v["velocity_mps"], v["acceleration_mps2"]):
                rows.writerow([v["id"], repr(t), *map(repr, p), *map(repr, vel), *map(repr, a)])
        text = buf.getvalue()
    else:
        raise InputError(f"--format: expected json or csv, got {fmt!r}")
    if output is None:
        sys.stdout.write(text)
        return 0
    try:
        with open(output, "w", encoding="utf-8", newline="") as f:
            f.write(text)
    except OSError as e:
        raise InputError(f"{output}: cannot write: {e.strerror or e}") from None
    print(output, file=sys.stderr)
    return 0


def show_command(plan_file: str, output: str | None) -> int:
    """``gs show``: plot the plan to ``output`` (default: PLAN_FILE with ``.png``); prints the path."""
    from pathlib import Path

    import click

    from groundstation.errors import InputError
    from groundstation.plots import plot_plan
    from groundstation.recording import read_plan_mcap

    plan = read_plan_mcap(plan_file)
    target = Path(output) if output is not None else Path(plan_file).with_suffix(".png")
    try:
        plot_plan(plan, target)
    except OSError as e:
        raise InputError(f"{target}: cannot write: {e.strerror or e}") from None
    click.echo(str(target))
    return 0
