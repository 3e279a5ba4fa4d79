"""``gs demo``: plan the demo mission, fly it in the loopback simulator with recording, replay it.

One command shows the whole product: ``plan_one`` on missions/demo.yaml (five vehicles crossing a
pentagon), or on the mission or show given (``gs demo missions/show_demo.yaml``: eight vehicles,
three formations, one take-off and one landing), ``write_plan_mcap`` to ``DIR/plan.mcap``, the
loopback simulator started in-process (``SimFleet``, PX4 dialect unless ``--autopilot ardupilot``),
``fly`` recording to ``DIR/flight.mcap`` exactly as ``gs upload --record`` does, then the ``gs
replay`` summary of that recording. Takes about 25 s. ``--live HOST:PORT`` also serves the flight
to Foxglove as it happens (``recording/live.py``, from the recorder process).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from groundstation.errors import FlightAborted, InputError

DEMO_MISSION = Path(__file__).resolve().parent.parent / "missions" / "demo.yaml"


def demo_command(
    output_dir: str = ".",
    autopilot: str = "px4",
    mission_file: str | None = None,
    instance_base: int = 0,
    host: str = "127.0.0.1",
    as_json: bool = False,
    out=None,
    live: str | None = None,
) -> int:
    """Plan, simulate, fly, record, replay. Exit 0 when the flight completed (else raises, exit 4).
    ``live``: ``HOST:PORT`` of a live Foxglove view of the flight (as ``gs upload --live``)."""
    from groundstation.executors import open_executor
    from groundstation.mavlink.flight import FlightOptions, fly, resolve_links
    from groundstation.mavlink.recorder_process import RecorderProcess
    from groundstation.planning.batch import PlanOptions, plan_one
    from groundstation.recording import write_plan_mcap
    from groundstation.recording.live import parse_live
    from groundstation.replay import replay_file
    from groundstation.show import Show, load_mission_or_show
    from groundstation.sim.fleet import SimFleet

    err = out if out is not None else sys.stderr

    def say(text: str) -> None:
        print(f"[gs demo] {text}", file=err, flush=True)

    live_at = parse_live(live) if live is not None else None  # a bad value fails before planning
    mission_path = Path(mission_file) if mission_file else DEMO_MISSION
    if not mission_path.is_file():
        raise InputError(f"{mission_path}: no such mission file (pass --mission FILE)")
    directory = Path(output_dir)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{directory}: cannot create the output directory: {e.strerror or e}") from None
    plan_path, flight_path = directory / "plan.mcap", directory / "flight.mcap"

    t_start = time.monotonic()
    mission = load_mission_or_show(mission_path)
    if isinstance(mission, Show):
        say(
            f"planning show {mission.name}: {len(mission.vehicles)} vehicles, "
            f"{len(mission.formations)} formations ({', '.join(f.name for f in mission.formations)})"
        )
    else:
        say(f"planning {mission.name}: {len(mission.vehicles)} vehicles, T = {mission.duration_s:g} s")
    executor = open_executor()
    try:
        plan = plan_one(mission, PlanOptions(), executor)
    finally:
        executor.close()
    write_plan_mcap(plan_path, plan)
    say(f"planned in {time.monotonic() - t_start:.1f} s -> {plan_path}")

    recorder = RecorderProcess(flight_path, plan, live=live_at)  # as gs upload --record [--live] does
    if recorder.live_url:
        say(f"live view on {recorder.live_url} (Foxglove: open connection, Foxglove WebSocket)")
    say(f"starting the loopback simulator ({autopilot}, {len(plan.ids)} vehicles)")
    sim = SimFleet(mission, autopilot=autopilot, instance_base=instance_base, host=host)
    sim.start()
    try:
        links = resolve_links(plan, autopilot_ports=autopilot, instance_base=instance_base, host=host)
        report = fly(
            plan, links, FlightOptions(status="lines" if not _tty(err) else "auto"), recorder=recorder, out=err
        )
    finally:
        recorder.close()
        sim.stop()
    say(f"flown in {report.duration_s:.1f} s -> {flight_path}")
    say(report.format())

    _, summary = replay_file(flight_path)
    print(json.dumps(summary.to_json(), indent=2) if as_json else summary.format(), flush=True)
    if summary.aborts:
        raise FlightAborted(summary.aborts[0].reason)
    say(
        f"done in {time.monotonic() - t_start:.1f} s: open {flight_path} in Foxglove, or run "
        f"`gs replay {flight_path} --plot flight.png`"
    )
    return 0


def _tty(stream) -> bool:
    return hasattr(stream, "isatty") and stream.isatty()
