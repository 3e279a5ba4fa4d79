"""The ``gs`` command line: thin click commands that parse, call one function, and print.

Exit codes (DESIGN.md): 0 success, 1 a check found violations, 2 bad input or usage,
3 no safe plan found, 4 a flight was aborted. Library code raises ``groundstation.errors``
exceptions; ``main`` turns them into one short message on stderr and the exit code.
Progress goes to stderr, results to stdout.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2 everywhere; must be set before pymavlink loads

import click

from groundstation.errors import GroundstationError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="groundstation")
def cli() -> None:
    """groundstation: plan collision-free fleet trajectories and fly them over MAVLink."""


def main() -> None:
    """Console entry point: run the click group, map our exceptions to exit codes."""
    try:
        cli.main(standalone_mode=False)
    except click.exceptions.Exit as e:
        sys.exit(e.exit_code)
    except click.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as e:
        e.show()
        sys.exit(e.exit_code)
    except GroundstationError as e:
        click.echo(f"error: {e}", err=True)
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        sys.exit(130)
    sys.exit(0)


# ---------------------------------------------------------------------------------------------
# Planning: gs plan / gs check / gs export / gs show
# ---------------------------------------------------------------------------------------------

@cli.command()
@click.argument("mission_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False), default=None,
              help="Plan MCAP to write (default: MISSION name + .mcap in the current directory).")
@click.option("--solver", default="osqp", show_default=True, help="QP solver (any qpsolvers name).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
def plan(mission_file: str, output: str | None, solver: str, as_json: bool) -> None:
    """Plan collision-free trajectories for MISSION_FILE and write them to an MCAP plan file."""
    from groundstation.commands import plan_command

    sys.exit(plan_command(mission_file, output, solver=solver, as_json=as_json))


@cli.command()
@click.argument("plan_file", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON on stdout.")
def check(plan_file: str, as_json: bool) -> None:
    """Re-verify a plan file in continuous time (separation, limits, boundary conditions, obstacles)."""
    from groundstation.commands import check_command

    sys.exit(check_command(plan_file, as_json=as_json))


@cli.command()
@click.argument("plan_file", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["json", "csv"]), default="json", show_default=True)
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False), default=None,
              help="File to write (default: stdout).")
def export(plan_file: str, fmt: str, output: str | None) -> None:
    """Export a plan file as groundstation.plan.v1 JSON or CSV."""
    from groundstation.commands import export_command

    sys.exit(export_command(plan_file, fmt, output))


@cli.command()
@click.argument("plan_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False), default=None,
              help="PNG to write (default: PLAN_FILE with .png).")
def show(plan_file: str, output: str | None) -> None:
    """Plot a plan: 3D paths, pairwise distance against R, speed/acceleration, SCP convergence."""
    from groundstation.commands import show_command

    sys.exit(show_command(plan_file, output))


# ---------------------------------------------------------------------------------------------
# Flying: gs sim / gs upload / gs replay / gs demo   (filled in by issue 3)
# ---------------------------------------------------------------------------------------------
