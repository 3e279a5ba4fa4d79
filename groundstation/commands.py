"""Command implementations behind ``gs``: load inputs, call the library, format the results.

Each function returns the process exit code; errors are raised as ``groundstation.errors``
exceptions and mapped to exit codes by ``groundstation.cli.main``.
"""

from __future__ import annotations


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
