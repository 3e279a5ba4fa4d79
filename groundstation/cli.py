"""The ``gs`` command line: thin click commands that parse, call one function, and print.

Exit codes (DESIGN.md): 0 success, 1 a check found violations, 2 bad input or usage,
3 no safe plan found, 4 a flight was aborted. Library code raises ``groundstation.errors``
exceptions; ``main`` turns them into one short message on stderr and the exit code.
Progress goes to stderr, results to stdout.

Why this module is long: it is the CLI surface of DESIGN.md, every command with every option and
its help text, declared and nothing else; each command's body is one call into the library,
imported inside it so that ``gs --help`` and each command load only what they use.
"""

from __future__ import annotations

import atexit
import gc
import sys

import click

from groundstation.deferred_imports import defer_unused_numpy_submodules
from groundstation.errors import GroundstationError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="groundstation")
def cli() -> None:
    """groundstation: plan collision-free fleet trajectories and fly them over MAVLink."""


#: ``main``'s click context object: the command runs in a `gs` process of its own, not inside a
#: program that imports groundstation, so it may tune the process (``plan_command``'s ``freeze``).
OWN_PROCESS = {"own_process": True}


def _own_process() -> bool:
    """Whether this command runs in a `gs` process of its own (``main``), not through ``cli``
    called from another program."""
    return click.get_current_context().find_root().obj is OWN_PROCESS


def _collect_then_freeze() -> None:
    """At exit: collect the garbage there is (its finalisers run: a file in a reference cycle
    is closed), then freeze the rest. The interpreter's own collections at shutdown would scan
    every object numpy, scipy and the solvers made only to free them: 0.05-0.06 s of a `gs plan`
    process (docs/performance.md, "Third pass"). What is alive at exit is freed as before."""
    gc.collect()
    gc.freeze()


def main() -> None:
    """Console entry point: run the click group, map our exceptions to exit codes."""
    atexit.register(_collect_then_freeze)
    defer_unused_numpy_submodules()
    try:
        cli.main(standalone_mode=False, obj=OWN_PROCESS)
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
@click.argument("mission_files", nargs=-1, required=True, metavar="MISSION_OR_SHOW.yaml...")
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(),
    default=None,
    help="Plan MCAP to write (default: the mission's or show's name + .mcap); with several "
    "inputs, or ending in /, a directory: one DIR/<input name>.mcap each.",
)
@click.option("--solver", default="osqp", show_default=True, help="QP solver (any qpsolvers name).")
@click.option(
    "--method",
    default="auto",
    type=click.Choice(
        ["auto", "scp", "hybrid", "roundabout", "split", "decoupled", "refine", "blocks", "sweep", "sweep-scp"]
    ),
    show_default=True,
    help="Planning method (docs/planner.md); auto picks by fleet size.",
)
@click.option(
    "--auto-duration",
    is_flag=True,
    help="Find the shortest duration (to 0.1 s) with a safe plan and plan with it; for a show, every transition.",
)
@click.option(
    "--workers",
    type=int,
    default=None,
    help="Processes planning at once: the legs of shows and the inputs of a batch run in "
    "parallel (default: the number of cores).",
)
@click.option(
    "--ray",
    "ray_address",
    default=None,
    metavar="ADDRESS",
    help="Plan on a Ray cluster, as ray.init takes it: auto, HOST:PORT, ray://HOST:10001, or "
    "local (needs pip install 'groundstation[ray]').",
)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
def plan(
    mission_files: tuple[str, ...],
    output: str | None,
    solver: str,
    method: str,
    auto_duration: bool,
    workers: int | None,
    ray_address: str | None,
    as_json: bool,
) -> None:
    """Plan collision-free trajectories for missions or shows and write MCAP plan files.

    A show (a file with `formations`) is planned leg by leg, the legs in parallel, and stitched
    into one plan. Several files are planned on the same executor, one plan file each.
    """
    from groundstation.commands import plan_command

    sys.exit(
        plan_command(
            list(mission_files),
            output,
            solver=solver,
            as_json=as_json,
            method=method,
            auto_duration=auto_duration,
            workers=workers,
            ray_address=ray_address,
            freeze=_own_process(),
        )
    )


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
@click.option(
    "-o", "--output", "output", type=click.Path(dir_okay=False), default=None, help="File to write (default: stdout)."
)
def export(plan_file: str, fmt: str, output: str | None) -> None:
    """Export a plan file as groundstation.plan.v1 JSON or CSV."""
    from groundstation.commands import export_command

    sys.exit(export_command(plan_file, fmt, output))


@cli.command()
@click.argument("plan_file", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(dir_okay=False),
    default=None,
    help="PNG to write (default: PLAN_FILE with .png).",
)
def show(plan_file: str, output: str | None) -> None:
    """Plot a plan: 3D paths, pairwise distance against R, speed/acceleration, SCP convergence."""
    from groundstation.commands import show_command

    sys.exit(show_command(plan_file, output))


# ---------------------------------------------------------------------------------------------
# Flying: gs sim / gs upload / gs replay / gs demo   (filled in by issue 3)
# ---------------------------------------------------------------------------------------------


@cli.command()
@click.argument("plan_file", type=click.Path(dir_okay=False))
@click.option(
    "--connect",
    "connect",
    multiple=True,
    metavar="ID=URL",
    help="MAVLink URL of a vehicle (udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT); repeatable. "
    "Default: the mission's `connection`, else the loopback/SITL port of its instance.",
)
@click.option(
    "--sysid",
    "sysid",
    multiple=True,
    metavar="ID=N",
    help="System id a vehicle answers with (default: instance + 1); repeatable.",
)
@click.option(
    "--autopilot-ports",
    type=click.Choice(["auto", "px4", "ardupilot"]),
    default="auto",
    show_default=True,
    help="Default ports: PX4 udpin 14540+n, ArduPilot tcp 5760+10n; "
    "auto uses the ArduPilot TCP port when something listens there.",
)
@click.option(
    "--instance-base",
    type=int,
    default=0,
    show_default=True,
    help="Instance number n of the first vehicle (ports and system ids).",
)
@click.option(
    "--host",
    default="127.0.0.1",
    show_default=True,
    help="Address of the default ports (e.g. the 127.x.y.z a `gs sim --host` runs on, or a SITL machine's address).",
)
@click.option("--rate", "rate_hz", type=float, default=20.0, show_default=True, help="Setpoint rate (Hz).")
@click.option("--record", type=click.Path(dir_okay=False), default=None, help="Flight MCAP to write.")
@click.option(
    "--live",
    is_flag=False,
    flag_value="127.0.0.1:8765",
    default=None,
    metavar="HOST:PORT",
    help="Serve the flight live to Foxglove (WebSocket; --live alone: 127.0.0.1:8765, Foxglove's default).",
)
@click.option("--on-finish", type=click.Choice(["hold", "land"]), default="land", show_default=True)
@click.option(
    "--abort",
    "abort_action",
    type=click.Choice(["hold", "land"]),
    default="land",
    show_default=True,
    help="What the other vehicles do after braking when the flight aborts.",
)
@click.option("--dry-run", is_flag=True, help="Connect and run the preflight checks only.")
@click.option("--backend", type=click.Choice(["pymavlink", "mavsdk"]), default="pymavlink", show_default=True)
@click.option(
    "--signing-key",
    type=click.Path(dir_okay=False),
    default=None,
    help="MAVLink 2 signing key file (32 bytes, 64 hex digits, or a passphrase).",
)
@click.option(
    "--link-timeout", type=float, default=1.5, show_default=True, help="Abort when a vehicle is silent this long (s)."
)
@click.option(
    "--max-tracking-error",
    type=float,
    default=1.5,
    show_default=True,
    help="Abort when a vehicle is this far from its setpoint (m).",
)
@click.option("--heartbeat-timeout", type=float, default=10.0, show_default=True, help="(s)")
@click.option(
    "--ready-timeout",
    type=float,
    default=90.0,
    show_default=True,
    help="How long to wait for position estimates and pre-arm checks (s).",
)
@click.option(
    "--ground-tolerance",
    type=float,
    default=1.0,
    show_default=True,
    help="Preflight: max horizontal distance from below the plan start (m).",
)
@click.option(
    "--start-tolerance",
    type=float,
    default=0.3,
    show_default=True,
    help="In the air: max distance from the plan start before starting (m).",
)
@click.option(
    "--start-lead",
    type=float,
    default=3.0,
    show_default=True,
    help="The synchronised start is this far ahead of the moment all are at their starts (s).",
)
@click.option(
    "--status",
    type=click.Choice(["auto", "live", "lines", "off"]),
    default="auto",
    show_default=True,
    help="Live table (TTY), progress lines, or nothing, on stderr.",
)
@click.option(
    "--realtime",
    is_flag=True,
    help="Run the streaming thread at a real-time priority (Linux, needs CAP_SYS_NICE): "
    "no late setpoints on a loaded machine.",
)
@click.option("--no-fence", is_flag=True, help="Upload no geofence (the only way to fly without one).")
@click.option(
    "--fence-margin", type=float, default=2.0, show_default=True, help="Geofence: the plan's box plus this (m)."
)
@click.option(
    "--failsafe-action",
    type=click.Choice(["auto", "land", "rtl"]),
    default="auto",
    show_default=True,
    help="What each vehicle does on its own on GCS loss or fence breach (auto: from the plan's geometry).",
)
@click.option(
    "--gcs-timeout",
    type=float,
    default=5.0,
    show_default=True,
    help="The vehicles' GCS-loss failsafe acts this long after the last heartbeat (s).",
)
@click.option(
    "--keep-vehicle-params", is_flag=True, help="Set no failsafe or fence parameter: only read and report them."
)
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON on stdout.")
def upload(
    plan_file,
    connect,
    sysid,
    autopilot_ports,
    instance_base,
    host,
    rate_hz,
    record,
    live,
    on_finish,
    abort_action,
    dry_run,
    backend,
    signing_key,
    link_timeout,
    max_tracking_error,
    heartbeat_timeout,
    ready_timeout,
    ground_tolerance,
    start_tolerance,
    start_lead,
    status,
    realtime,
    no_fence,
    fence_margin,
    failsafe_action,
    gcs_timeout,
    keep_vehicle_params,
    as_json,
) -> None:
    """Fly PLAN_FILE: connect, preflight, arm, take off, start together, stream, land; report."""
    from groundstation.mavlink.options import FlightOptions
    from groundstation.mavlink.upload import upload_command

    options = FlightOptions(
        rate_hz=rate_hz,
        on_finish=on_finish,
        abort=abort_action,
        link_timeout_s=link_timeout,
        max_tracking_error_m=max_tracking_error,
        heartbeat_timeout_s=heartbeat_timeout,
        ready_timeout_s=ready_timeout,
        ground_tolerance_m=ground_tolerance,
        start_tolerance_m=start_tolerance,
        start_lead_s=start_lead,
        dry_run=dry_run,
        status=status,
        realtime=realtime,
        fence=not no_fence,
        fence_margin_m=fence_margin,
        failsafe_action=failsafe_action,
        gcs_timeout_s=gcs_timeout,
        keep_vehicle_params=keep_vehicle_params,
    )
    sys.exit(
        upload_command(
            plan_file,
            connect=connect,
            sysid=sysid,
            autopilot_ports=autopilot_ports,
            instance_base=instance_base,
            host=host,
            record=record,
            live=live,
            backend=backend,
            signing_key_file=signing_key,
            as_json=as_json,
            options=options,
        )
    )


@cli.command()
@click.argument("flight_file", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@click.option("--plot", "plot_file", type=click.Path(dir_okay=False), default=None, help="PNG of planned vs flown.")
@click.option(
    "--to",
    "to_url",
    default=None,
    metavar="URL",
    help="Re-send the recorded vehicle frames to URL (e.g. udpout:127.0.0.1:14550).",
)
@click.option(
    "--live",
    is_flag=False,
    flag_value="127.0.0.1:8765",
    default=None,
    metavar="HOST:PORT",
    help="Play the recording into a live Foxglove view (WebSocket; --live alone: 127.0.0.1:8765).",
)
@click.option("--speed", type=float, default=1.0, show_default=True, help="Replay speed factor for --to and --live.")
def replay(flight_file, as_json, plot_file, to_url, live, speed) -> None:
    """Summarise a flight recording against its plan; plot it; re-send it to a viewer."""
    from groundstation.replay import replay_command

    sys.exit(replay_command(flight_file, as_json=as_json, plot_file=plot_file, to_url=to_url, speed=speed, live=live))


@cli.command()
@click.argument("mission_arg", required=False, metavar="[MISSION_OR_SHOW.yaml]", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output-dir",
    "output_dir",
    type=click.Path(file_okay=False),
    default=".",
    show_default=True,
    help="Directory for plan.mcap and flight.mcap.",
)
@click.option(
    "--autopilot",
    type=click.Choice(["px4", "ardupilot"]),
    default="px4",
    show_default=True,
    help="Dialect of the loopback simulator.",
)
@click.option(
    "--mission",
    "mission_file",
    type=click.Path(dir_okay=False),
    default=None,
    help="Mission or show to fly instead of missions/demo.yaml (same as the argument).",
)
@click.option(
    "--instance-base",
    type=int,
    default=0,
    show_default=True,
    help="Instance number of the first simulated vehicle (ports, system ids).",
)
@click.option(
    "--host",
    default="127.0.0.1",
    show_default=True,
    help="Loopback address of the simulator's sockets (another 127.x.y.z keeps it apart).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the replay summary as JSON on stdout.")
@click.option(
    "--live",
    is_flag=False,
    flag_value="127.0.0.1:8765",
    default=None,
    metavar="HOST:PORT",
    help="Serve the flight live to Foxglove (WebSocket; --live alone: 127.0.0.1:8765, Foxglove's default).",
)
def demo(mission_arg, output_dir, autopilot, mission_file, instance_base, host, as_json, live) -> None:
    """Plan missions/demo.yaml (or the mission or show given), fly it in the loopback simulator
    with recording, print the replay."""
    from groundstation.demo import demo_command

    if mission_arg and mission_file and mission_arg != mission_file:
        raise click.UsageError("give the mission either as the argument or with --mission, not both")
    mission_file = mission_arg or mission_file
    sys.exit(
        demo_command(
            output_dir,
            autopilot=autopilot,
            mission_file=mission_file,
            instance_base=instance_base,
            host=host,
            as_json=as_json,
            live=live,
        )
    )


@cli.command()
@click.option(
    "--mission",
    "mission_file",
    type=click.Path(dir_okay=False),
    default=None,
    help="One vehicle per mission vehicle, landed below its start (limits and origin from it).",
)
@click.option(
    "--autopilot",
    type=click.Choice(["px4", "ardupilot"]),
    default="px4",
    show_default=True,
    help="px4: vehicle i sends UDP to 127.0.0.1:14540+i; ardupilot: serves TCP 127.0.0.1:5760+10i.",
)
@click.option(
    "--vehicles",
    "num_vehicles",
    type=click.IntRange(min=1),
    default=None,
    help="Number of vehicles (default: the mission's; extra ones stand 2 m apart along east).",
)
@click.option(
    "--loss",
    type=click.FloatRange(0.0, 1.0, max_open=True),
    default=0.0,
    show_default=True,
    help="Probability each message, in either direction, is dropped.",
)
@click.option(
    "--latency-ms",
    type=click.FloatRange(min=0.0),
    default=0.0,
    show_default=True,
    help="One-way delay added to every message.",
)
@click.option(
    "--duplicate",
    type=click.FloatRange(0.0, 1.0, max_open=True),
    default=0.0,
    show_default=True,
    help="Probability each message a vehicle sends (or UDP datagram it receives) arrives twice.",
)
@click.option(
    "--reorder",
    type=click.FloatRange(0.0, 1.0, max_open=True),
    default=0.0,
    show_default=True,
    help="Probability each message (or received UDP datagram) is held back 60 ms, overtaken by later ones.",
)
@click.option(
    "--latency-spike",
    "latency_spike_ms",
    type=click.FloatRange(min=0.0),
    default=0.0,
    show_default=True,
    metavar="MS",
    help="Each vehicle's link stalls for MS ms at random instants (--spike-rate), both directions.",
)
@click.option(
    "--spike-rate",
    "spike_rate_hz",
    type=click.FloatRange(min=0.0, min_open=True),
    default=0.5,
    show_default=True,
    help="Mean number of latency spikes per second and vehicle.",
)
@click.option(
    "--silence",
    multiple=True,
    metavar="ID@S",
    help="Vehicle ID goes silent (no output, no input) S s after it is first armed; "
    "ID@start+S counts from the start. Repeatable.",
)
@click.option(
    "--signing-key",
    "signing_key",
    type=click.Path(dir_okay=False),
    default=None,
    help="MAVLink 2 signing key file: 32 raw bytes, 64 hex digits, or a passphrase (SHA-256).",
)
@click.option(
    "--ekf-delay",
    "ekf_delay",
    type=click.FloatRange(min=0.0),
    default=None,
    help="Seconds until the position estimate is ready (default px4 0, ardupilot 3).",
)
@click.option(
    "--gcs-failsafe",
    "gcs_failsafe",
    type=click.FloatRange(min=0.0),
    default=None,
    help="ardupilot: FS_GCS_TIMEOUT in s (default 5); 0 disables the GCS failsafe.",
)
@click.option(
    "--ekf-origin",
    type=click.Choice(["mission", "home"]),
    default="mission",
    show_default=True,
    help="Every vehicle's EKF origin: the mission origin, or its own home (like separate SITLs).",
)
@click.option(
    "--param",
    "params",
    multiple=True,
    metavar="NAME=VALUE",
    help="Set a firmware parameter the sim models (e.g. COM_OF_LOSS_T=0.5). Repeatable.",
)
@click.option(
    "--instance-base",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Instance number of the first vehicle (ports and system ids shift with it).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the loss generator.")
@click.option(
    "--duration",
    type=click.FloatRange(min=0.0),
    default=None,
    help="Stop after this many seconds (default: run until Ctrl-C).",
)
@click.option(
    "--host",
    default="127.0.0.1",
    show_default=True,
    help="Loopback address for the sockets (another 127.x.y.z keeps a run apart from others).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the endpoints as one JSON line on stdout.")
def sim(
    mission_file,
    autopilot,
    num_vehicles,
    loss,
    latency_ms,
    duplicate,
    reorder,
    latency_spike_ms,
    spike_rate_hz,
    silence,
    signing_key,
    ekf_delay,
    gcs_failsafe,
    ekf_origin,
    params,
    instance_base,
    seed,
    duration,
    host,
    as_json,
) -> None:
    """Run loopback vehicles that behave like PX4 or ArduCopter SITLs, landed, until Ctrl-C."""
    from groundstation.sim.faults import LinkShape
    from groundstation.sim.fleet import sim_command

    sys.exit(
        sim_command(
            mission_file,
            autopilot=autopilot,
            vehicles=num_vehicles,
            loss=loss,
            latency_ms=latency_ms,
            shape=LinkShape(duplicate, reorder, latency_spike_ms, spike_rate_hz),
            silence=silence,
            signing_key_file=signing_key,
            ekf_delay_s=ekf_delay,
            gcs_failsafe_s=gcs_failsafe,
            ekf_origin=ekf_origin,
            params=params,
            instance_base=instance_base,
            seed=seed,
            duration_s=duration,
            as_json=as_json,
            host=host,
        )
    )
