"""Holding and landing a group of vehicles: the end of every flight, finished or aborted.

``hold_in_place`` leaves vehicles in the autopilot's own hold; ``land_in_order`` lands them
lowest first, so that no vehicle descends onto another. Both run in the flight thread, through
the fleet's services (``fleet.Fleet``); ``flight.Flight.finish`` and ``flight.Flight.abort`` use
them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from groundstation.errors import FlightAborted
from groundstation.mavlink.autopilots import Command
from groundstation.mavlink.fleet import Fleet
from groundstation.mavlink.telemetry import VehicleState


def hold_in_place(fleet: Fleet, vehicles: Sequence[VehicleState], at_setpoint: bool = False) -> None:
    """Brake ``vehicles`` (unless ``at_setpoint``: they already hold where they should), then
    leave them in the autopilot's own hold: PX4 AUTO.LOITER; ArduCopter stays in GUIDED,
    which keeps flying to the last position target. Streaming to them then stops.

    Waits 0.5 s for the brake, then up to 10 s for the hold commands; a vehicle whose hold does
    not succeed aborts (``FlightAborted``, naming it)."""
    vehicles = [v for v in vehicles if v.autopilot is not None]

    def brake() -> None:
        if at_setpoint:
            fleet.stream.restream()
        else:
            fleet.stream.hold_here(vehicles)

    fleet.call(brake)
    fleet.pause(0.5)
    cmds: dict[VehicleState, list[Command]] = {}
    for v in vehicles:
        hold = v.dialect.hold()
        if not v.lost and v.armed and hold is not None:
            cmds[v] = [hold]
    fleet.run_commands(cmds, 10.0, "hold")
    fleet.call(lambda: fleet.stream.stop([v for v in vehicles if not v.lost]))
    for v in vehicles:
        fleet.event("info", v, f"{v.id}: holding ({v.mode})")


def landing_blockers(
    vehicles: Sequence[VehicleState], candidates: Sequence[VehicleState], radius_m: float
) -> dict[VehicleState, VehicleState]:
    """For each candidate, a vehicle below it within R horizontally (landed or not), if any."""
    known = [u for u in vehicles if u.position_enu is not None]
    if not known:
        return {}
    p = np.array([u.position_enu for u in known])
    out = {}
    for v in candidates:
        if v.position_enu is None:
            continue
        dxy = np.hypot(p[:, 0] - v.position_enu[0], p[:, 1] - v.position_enu[1])
        mask = (dxy < radius_m) & (p[:, 2] < v.position_enu[2])
        for j in np.flatnonzero(mask):
            if known[j] is not v:
                out[v] = known[j]
                break
    return out


def land_in_order(fleet: Fleet, vehicles: Sequence[VehicleState]) -> None:
    """Land ``vehicles``, lowest first where one is above another: a vehicle descends only
    when nothing is below it within R horizontally (a vehicle already on the ground there
    keeps it holding for good). Until then it holds; silent vehicles are not commanded.

    Waits until every one has landed, at most ``land_timeout_s`` (60 s; each land command at most
    15 s). Failure: ``FlightAborted`` naming who did not land (and who kept it holding); those
    not yet told to land are first left in the autopilot's hold."""
    flying = [v for v in vehicles if v.armed and not v.landed and not v.lost]
    fleet.say(f"landing {len(flying)} vehicle(s)")
    deadline = time.monotonic() + fleet.opt.land_timeout_s
    blocked: dict[VehicleState, VehicleState] = {}
    while True:
        todo = [v for v in flying if not v.land_sent and not v.lost]
        blocked = landing_blockers(fleet.vehicles, todo, fleet.radius_m)
        ready = [v for v in todo if v not in blocked]
        if ready:
            fleet.run_commands({v: [v.dialect.land()] for v in ready}, 15.0, "land")

            def landing(ready: list[VehicleState] = ready) -> None:
                for v in ready:
                    v.land_sent = True
                fleet.stream.stop(ready)

            fleet.call(landing)
        still = [v for v in flying if not v.lost and not v.landed]
        if not still:
            return
        if time.monotonic() > deadline:
            left = [v for v in still if not v.land_sent]
            text = ", ".join(v.id + (f" (held: {blocked[v].id} is below it)" if v in blocked else "") for v in still)
            if left:
                hold_in_place(fleet, left)
            raise FlightAborted(f"not landed after {fleet.opt.land_timeout_s:.0f} s: {text}")
        fleet.pause(0.1)


def restore_after_landing(fleet: Fleet) -> None:
    """After a normal landing (``--on-finish land``, every vehicle down): put back the parameter
    values and the fence each vehicle had before preflight set its backstops
    (``backstops.Backstops.restore``). After an abort, or with ``--on-finish hold``, the vehicles
    keep the backstops: they may still need them."""
    backstops = getattr(fleet, "backstops", None)
    if backstops is not None:
        backstops.restore()
