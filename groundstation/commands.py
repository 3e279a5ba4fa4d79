"""Command implementations behind ``gs``: load inputs, call the library, format the results.

Each function returns the process exit code; errors are raised as ``groundstation.errors``
exceptions and mapped to exit codes by ``groundstation.cli.main``.
"""

from __future__ import annotations

from groundstation.show import Show


def _progress_printer():
    """Per-SCP-iteration progress line on stderr (iteration, objective, worst violation, rho, time)."""
    import sys

    def show(entry: dict) -> None:
        rho = entry.get("trust_region_m")
        rho_txt = f"{rho:8.3f} m" if rho is not None else "       -  "
        stage = entry.get("stage") or ("accepted" if entry.get("accepted") else "rejected")
        if entry.get("start") == "closed form":
            stage = "each vehicle's own optimum, in closed form: no limit binds, no QP"
        if entry.get("start") == "coarse":
            stage = (
                f"start: the plan on {entry['coarse_steps']} coarse steps "
                f"({entry['coarse_iterations']} iterations, {entry['coarse_time_s']:.2f} s)"
            )
        print(
            f"  iter {entry['iteration']:3d}  effort {entry['objective']:12.4f}  worst violation "
            f"{entry['max_violation_m']:8.4f} m  trust region {rho_txt}  {entry['time_s']:7.2f} s"
            f"  {stage}",
            file=sys.stderr,
            flush=True,
        )

    return show


def plan_command(
    mission_files,
    output: str | None,
    solver: str = "osqp",
    as_json: bool = False,
    method: str = "auto",
    auto_duration: bool = False,
    workers: int | None = None,
    ray_address: str | None = None,
    freeze: bool = False,
) -> int:
    """``gs plan``: load and validate every input (a mission or a show), plan them on one
    executor (this process, ``--workers`` processes, or ``--ray``), verify, write the plan MCAP
    files, print the summary. One input raises its error (exit 2 or 3); with several, every
    input is validated first (exit 2 before anything is planned), the plans that succeed are
    written, and the summary table says what became of each (exit 3 if any has no safe plan).
    ``freeze``: this is a `gs` process of its own (``cli.main``), whose objects alive once the
    inputs are loaded live until it ends: ``gc.freeze()`` them (below)."""
    import gc
    import sys
    import time
    from pathlib import Path

    from groundstation.errors import InputError, MissionError
    from groundstation.executors import open_executor
    from groundstation.planning.batch import PlanOptions, Progress, plan_all
    from groundstation.recording import write_plan_mcap
    from groundstation.show import load_mission_or_show

    t_start = time.perf_counter()
    files = [mission_files] if isinstance(mission_files, str) else list(mission_files)
    if not files:
        raise InputError("gs plan: give at least one MISSION.yaml or SHOW.yaml")
    items = []
    for f in files:
        try:
            items.append(load_mission_or_show(f))
        except MissionError as e:
            if len(files) == 1:
                raise
            raise InputError(f"{f}: {e}") from None
    batch = len(files) > 1 or (output is not None and (output.endswith(("/", "\\")) or Path(output).is_dir()))
    if batch:
        directory = Path(output) if output else Path(".")
        targets = [directory / f"{Path(f).stem}.mcap" for f in files]
        seen: dict[Path, str] = {}
        for f, t in zip(files, targets):
            if t in seen:
                raise InputError(f"{f}: its plan would overwrite the plan of {seen[t]} ({t}): rename one")
            seen[t] = f
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"{directory}: cannot create the output directory: {e.strerror or e}") from None
    else:
        targets = [Path(output) if output else Path(f"{items[0].name}.mcap")]

    options = PlanOptions(method=method, solver=solver, auto_duration=auto_duration)
    if freeze:
        # what is alive now (the modules imported, the inputs loaded) lives until the process
        # ends: frozen, the collections while planning and the one at exit (cli.main) no longer
        # scan it (0.01-0.016 s of a twisted-swap process; docs/performance.md, "Sixth pass")
        gc.freeze()
    t_loaded = time.perf_counter()
    executor = open_executor(workers, ray_address)
    try:
        for f, item in zip(files, items):
            print(_describe(f, item, solver, batch), file=sys.stderr, flush=True)
        single_mission = not batch and not isinstance(items[0], Show)
        progress = Progress(iteration=_progress_printer(), probe=_probe_printer()) if single_mission else None
        outcomes = plan_all(files, items, options, executor, on_result=_leg_printer(files, items), progress=progress)
    finally:
        executor.close()
    if single_mission and auto_duration and outcomes[0].plan is not None:
        m = outcomes[0].plan.mission
        print(
            f"shortest safe duration: {m.duration_s:.1f} s (step {m.step_s:.4g} s, K = {m.num_steps})", file=sys.stderr
        )
    t_planned = time.perf_counter()
    for outcome, target in zip(outcomes, targets):
        if outcome.plan is not None:
            write_plan_mcap(target, outcome.plan)
    t_written = time.perf_counter()
    if not batch:
        outcome = outcomes[0]
        if outcome.error is not None:
            raise outcome.error
        code = _print_one(outcome.plan, targets[0], solver, as_json)
    else:
        code = _print_batch(outcomes, targets, as_json)
    # where this process's time went after start-up (docs/performance.md, "Whole process")
    verify_s = sum(o.plan.stats.get("verify_time_s", 0.0) for o in outcomes if o.plan is not None)
    print(
        f"times: loading {t_loaded - t_start:.2f} s, planning {t_planned - t_loaded:.2f} s (of which verifying "
        f"{verify_s:.2f} s), writing {t_written - t_planned:.2f} s, summary {time.perf_counter() - t_written:.2f} s",
        file=sys.stderr,
    )
    return code


def _probe_printer():
    """A line on stderr per duration tried by ``--auto-duration``."""
    import sys

    def probe(t, ok, msg):
        print(
            f"  T = {t:6.1f} s: {'safe plan' if ok else 'no safe plan (' + msg[:120] + ')'}",
            file=sys.stderr,
            flush=True,
        )

    return probe


def _describe(source: str, item, solver: str, batch: bool) -> str:
    where = f"{source}: " if batch else ""
    if isinstance(item, Show):
        timing = ", ".join(
            f"{f.name} ({'auto' if f.auto else f'{f.transition_s:g} s'}{f' + {f.hold_s:g} s' if f.hold_s else ''})"
            for f in item.formations
        )
        return (
            f"{where}planning show {item.name}: {len(item.vehicles)} vehicles, {len(item.formations)} "
            f"formations: {timing}; h = {item.step_s:g} s, R = {item.radius_m:g} m, solver {solver}"
        )
    return (
        f"{where}planning {item.name}: {len(item.vehicles)} vehicles, T = {item.duration_s:g} s, "
        f"h = {item.step_s:g} s (K = {item.num_steps}), R = {item.radius_m:g} m, solver {solver}"
    )


def _leg_printer(files, items):
    """A line on stderr as each job of a show or a batch ends."""
    import sys

    def show(index: int, result) -> None:
        item = items[index]
        if len(items) == 1 and not isinstance(item, Show):
            return  # a single mission: the per-iteration lines said it all
        head = f"{files[index]}: " if len(items) > 1 else ""
        if isinstance(item, Show):
            f = result.key[1]
            head += f"  leg {f + 1}/{len(item.formations)} to {item.formations[f].name!r}: "
        if result.plan is None:
            print(f"{head}no plan ({result.error})", file=sys.stderr, flush=True)
            return
        st = result.plan.stats
        print(
            f"{head}{result.seconds:.2f} s, {st.get('method')}, T = {result.plan.duration_s:g} s, "
            f"{max(len(st.get('iterations', [])) - 1, 0)} iterations, effort {result.plan.effort():.4f}",
            file=sys.stderr,
            flush=True,
        )

    return show


def _print_one(plan, out, solver: str, as_json: bool) -> int:
    """The summary of one plan (a mission's or a show's) on stdout."""
    import json

    from groundstation.planning.verify import plan_summary

    mission = plan.mission
    summary = plan_summary(plan)
    stats = plan.stats
    totals = {
        "plan_file": str(out),
        "mission": mission.name,
        "vehicles": len(mission.vehicles),
        "method": stats.get("method"),
        "solver": solver,
        "solve_time_s": stats.get("solve_time_s"),
        "iterations": _iterations(stats),
        "converged": stats.get("converged", all(leg.get("converged") for leg in stats.get("legs", []))),
        "effort": summary["effort"],
        "min_separation_m": summary["min_separation_m"],
        "radius_m": mission.radius_m,
        "duration_s": mission.duration_s,
        "step_s": mission.step_s,
        "assignment": plan.assignment,
    }
    doc = {"totals": totals, "vehicles": summary["vehicles"]}
    if plan.formations is not None:
        doc["formations"] = _formation_rows(plan)
    if as_json:
        print(json.dumps(doc, indent=2))
        return 0
    print(format_plan_table(summary["vehicles"]))
    if plan.formations is not None:
        print()
        print(format_formation_table(doc["formations"]))
    sep = totals["min_separation_m"]
    what = f"{len(plan.formations)} legs" if plan.formations is not None else totals["method"]
    print(
        f"\nsolve time {totals['solve_time_s']:.2f} s, {iteration_phrase(stats)} "
        f"({what}), effort {totals['effort']:.4f} m^2/s^3, min separation in continuous "
        f"time {'n/a' if sep is None else f'{sep:.4f} m'} (R = {mission.radius_m:g} m)"
    )
    print(f"plan written to {out}")
    return 0


def _iterations(stats: dict) -> int:
    if "legs" in stats:
        return sum(max(len(leg.get("iterations", [])) - 1, 0) for leg in stats["legs"])
    return len(stats.get("iterations", [])) - 1


#: How the summary names a pass of a method that works in passes (the ``stage`` of its entries).
_PASS_NAMES = {
    "sweep": ("sweep", "sweeps"),
    "priority": ("priority pass", "priority passes"),
    "blocks": ("block round", "block rounds"),
}


def iteration_phrase(stats: dict) -> str:
    """What the planner did, for the summary line: the passes of the methods that work in passes
    (sweeps, priority passes, block rounds: entries with a ``stage``), then the SCP iterations
    (entries without one, but for each SCP's iteration 0, its start), e.g. "3 sweeps" or "2
    sweeps, 9 SCP iterations"; a show's legs are added up."""
    entries = [e for leg in stats.get("legs", [stats]) for e in leg.get("iterations", [])]
    counts: dict[str, int] = {}
    for e in entries:
        if e.get("stage"):
            counts[e["stage"]] = counts.get(e["stage"], 0) + 1
    scp = sum(1 for e in entries if not e.get("stage") and e.get("iteration", 0) > 0)
    parts = []
    for stage, n in counts.items():
        one, many = _PASS_NAMES.get(stage, (f"{stage} pass", f"{stage} passes"))
        parts.append(f"{n} {one if n == 1 else many}")
    if scp or not parts:
        parts.append(f"{scp} SCP iteration{'' if scp == 1 else 's'}")
    return ", ".join(parts)


def _formation_rows(plan) -> list[dict]:
    """Per formation of a show's plan: timing, the leg that reaches it, its assignment."""
    legs = plan.stats.get("legs", [])
    rows = []
    for f, span in enumerate(plan.formations):
        leg = legs[f] if f < len(legs) else {}
        rows.append(
            {
                **span.to_json(),
                "transition_s": leg.get("duration_s"),
                "method": leg.get("method"),
                "auto_duration": leg.get("auto_duration"),
                "solve_time_s": leg.get("solve_time_s"),
                "iterations": max(len(leg.get("iterations", [])) - 1, 0),
                "effort": leg.get("effort"),
                "min_separation_m": leg.get("min_separation_m"),
            }
        )
    return rows


def format_formation_table(rows: list[dict]) -> str:
    """Fixed-width per-formation table of a show's plan."""
    head = (
        f"{'formation':<16} {'arrive s':>9} {'leave s':>9} {'leg s':>7} {'method':<10} {'iters':>5} "
        f"{'effort':>9} {'closest m':>9} {'time s':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        sep = "-" if r["min_separation_m"] is None else f"{r['min_separation_m']:.3f}"
        leg = f"{r['transition_s']:g}" + ("*" if r["auto_duration"] else "")
        lines.append(
            f"{r['name'][:16]:<16} {r['arrive_s']:9.2f} {r['leave_s']:9.2f} {leg:>7} "
            f"{str(r['method']):<10} {r['iterations']:5d} {r['effort']:9.4f} {sep:>9} "
            f"{r['solve_time_s']:7.2f}"
        )
    if any(r["auto_duration"] for r in rows):
        lines.append("* the shortest safe transition (transition_s: auto, or --auto-duration)")
    return "\n".join(lines)


def _print_batch(outcomes, targets, as_json: bool) -> int:
    """One row per input; exit 3 if any has no safe plan."""
    import json
    from pathlib import Path

    from groundstation.planning.verify import plan_summary

    rows = []
    for outcome, target in zip(outcomes, targets):
        item = outcome.item
        row = {
            "source": outcome.source,
            "name": item.name,
            "kind": "show" if isinstance(item, Show) else "mission",
            "vehicles": len(item.vehicles),
            "plan_file": None,
            "ok": outcome.plan is not None,
            "method": None,
            "duration_s": None,
            "iterations": None,
            "effort": None,
            "min_separation_m": None,
            "solve_time_s": outcome.seconds,
            "error": None if outcome.error is None else str(outcome.error),
            "exit_code": 0 if outcome.error is None else outcome.error.exit_code,
        }
        if outcome.plan is not None:
            plan = outcome.plan
            row.update(
                plan_file=str(target),
                method=plan.stats.get("method"),
                duration_s=plan.duration_s,
                iterations=_iterations(plan.stats),
                effort=plan.effort(),
                min_separation_m=plan_summary(plan)["min_separation_m"],
            )
        rows.append(row)
    failed = [r for r in rows if not r["ok"]]
    if as_json:
        print(json.dumps({"plans": rows}, indent=2))
    else:
        for r in rows:
            r["label"] = Path(r["source"]).name
        head = (
            f"{'input':<28} {'kind':<7} {'N':>4} {'method':<10} {'T s':>7} {'iters':>5} {'effort':>10} "
            f"{'closest m':>9} {'time s':>7}  result"
        )
        print(head)
        print("-" * len(head))
        for r in rows:
            if r["ok"]:
                sep = "-" if r["min_separation_m"] is None else f"{r['min_separation_m']:.3f}"
                print(
                    f"{r['label'][:28]:<28} {r['kind']:<7} {r['vehicles']:>4} {str(r['method']):<10} "
                    f"{r['duration_s']:7.2f} {r['iterations']:5d} {r['effort']:10.4f} {sep:>9} "
                    f"{r['solve_time_s']:7.2f}  {r['plan_file']}"
                )
            else:
                print(
                    f"{r['label'][:28]:<28} {r['kind']:<7} {r['vehicles']:>4} {'-':<10} {'-':>7} {'-':>5} "
                    f"{'-':>10} {'-':>9} {r['solve_time_s']:7.2f}  NO PLAN: {r['error']}"
                )
        print(f"\n{len(rows) - len(failed)} of {len(rows)} planned")
    return 3 if failed else 0


def format_plan_table(vehicles: list[dict]) -> str:
    """Fixed-width per-vehicle table: path length, max speed, max acceleration, closest approach."""
    head = f"{'vehicle':<12} {'path m':>8} {'max v m/s':>10} {'max a m/s2':>11} {'closest m':>10}  to (at s)"
    lines = [head, "-" * len(head)]
    for v in vehicles:
        close = "-" if v["closest_approach_m"] is None else f"{v['closest_approach_m']:.3f}"
        to = "-" if v["closest_to"] is None else f"{v['closest_to']} ({v['closest_at_s']:.2f})"
        lines.append(
            f"{v['id']:<12} {v['path_length_m']:8.2f} {v['max_speed_mps']:10.2f} "
            f"{v['max_acceleration_mps2']:11.2f} {close:>10}  {to}"
        )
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
            held = "" if plan.formations is None else f", {len(plan.formations)} formations reached and held"
            print(
                f"OK: {plan_file}: {len(plan.trajectories)} vehicles, min separation {sep_txt} in "
                f"continuous time (R = {m.radius_m:g} m); limits, boundary conditions and obstacles "
                f"hold{held}"
            )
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
        rows.writerow(
            ["vehicle_id", "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "ax_mps2", "ay_mps2", "az_mps2"]
        )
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
