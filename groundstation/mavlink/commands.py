"""Sending a command until it has taken effect: retries, acknowledgements, confirmation by telemetry.

The phases hand each vehicle its own list of ``autopilots.Command`` values and wait until all
have worked (``run_commands``). A transport only sends one attempt (``Transport.send_command``)
and puts the answer into ``VehicleState.acks``; everything else is here, written once for both
backends: a command succeeds when it is acknowledged ACCEPTED (or IN_PROGRESS) and the heartbeat
shows its effect (the mode it names, the armed flag), or when telemetry shows it happened although
the acknowledgement was lost (a re-sent takeoff is refused once the vehicle climbs).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from groundstation.errors import FlightAborted
from groundstation.mavlink.autopilots import Command
from groundstation.mavlink.telemetry import VehicleState
from groundstation.wire import mavlink2 as M

#: ``send(vehicle, command, confirmation)``: one attempt (COMMAND_LONG's confirmation counter).
Send = Callable[[VehicleState, Command, int], None]


class _Progress:
    """One vehicle's way through its commands."""

    __slots__ = ("step", "sent_at", "tries", "result")

    def __init__(self) -> None:
        self.step = 0
        self.sent_at = -math.inf
        self.tries = 0
        self.result: int | None = None


def run_commands(
    sequences: dict[VehicleState, list[Command]],
    timeout_s: float,
    what: str,
    *,
    send: Send,
    pause: Callable[[float], None],
    event: Callable[..., None],
    retry_s: float = 0.7,
) -> None:
    """Walk each vehicle through its own list of commands, concurrently, until all succeeded.

    A command succeeds when acknowledged ACCEPTED (or IN_PROGRESS) and, where it names one,
    the heartbeat shows the expected mode (arming: the armed flag). It is re-sent every
    ``retry_s`` until then; a vehicle that has not finished after ``timeout_s`` aborts the
    flight with the command, the last result and the vehicle's last STATUSTEXT. ``pause`` waits
    in the flight thread (and raises on an abort); ``event(kind, vehicle, text)`` records each
    success.
    """
    state = {v: _Progress() for v, cmds in sequences.items() if cmds}
    deadline = time.monotonic() + timeout_s
    while state:
        now = time.monotonic()
        for v in list(state):
            st = state[v]
            cmd = sequences[v][st.step]
            ack = v.acks.get(cmd.command)
            accepted = (
                ack is not None and ack[1] >= st.sent_at and ack[0] in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS)
            )
            if ack is not None and ack[1] >= st.sent_at:
                st.result = ack[0]
            # done when acknowledged and confirmed, or when telemetry shows it happened even
            # though the ack was lost (a re-sent takeoff may be refused as "already flying")
            done = (accepted and _confirmed(v, cmd)) or _observed(v, cmd)
            if done:
                st.step += 1
                st.sent_at, st.tries = -math.inf, 0
                event(_event_kind(cmd), v, f"{v.id}: {cmd.name}")
                if st.step == len(sequences[v]):
                    del state[v]
                    continue
                cmd = sequences[v][st.step]
            if now - st.sent_at >= retry_s:
                send(v, cmd, min(st.tries, 255))
                st.sent_at, st.tries = now, st.tries + 1
        if not state:
            return
        if now > deadline:
            v, st = next(iter(state.items()))
            cmd = sequences[v][st.step]
            result = _result_name(st.result)
            text = f"; it said {v.last_text!r}" if v.last_text else ""
            others = [u.id for u in state if u is not v]
            also = f"; also stuck: {', '.join(others[:5])}{' ...' if len(others) > 5 else ''}" if others else ""
            raise FlightAborted(
                f"{v.id}: {what}: '{cmd.name}' did not succeed within {timeout_s:.0f} s "
                f"(last result {result}, mode {v.mode}{', armed' if v.armed else ''}){text}{also}"
            )
        pause(0.05)


def _confirmed(v: VehicleState, cmd: Command) -> bool:
    if cmd.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        return v.armed == (cmd.params[0] == 1)
    if cmd.expect_mode is not None:
        return v.mode == cmd.expect_mode
    return True


def _observed(v: VehicleState, cmd: Command) -> bool:
    """Telemetry shows that ``cmd`` took effect (whatever became of its acknowledgement)."""
    if cmd.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        return v.armed == (cmd.params[0] == 1) and v.last_heartbeat is not None
    if cmd.expect_mode is not None:
        return v.mode == cmd.expect_mode
    if cmd.command == M.MAV_CMD_NAV_TAKEOFF:
        return v.armed and v.landed_state in (M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_IN_AIR)
    return False


def _event_kind(cmd: Command) -> str:
    if cmd.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        return "arm" if cmd.params[0] == 1 else "disarm"
    if cmd.command == M.MAV_CMD_NAV_TAKEOFF:
        return "takeoff"
    if cmd.command == M.MAV_CMD_NAV_LAND or cmd.expect_mode in ("LAND", "AUTO.LAND"):
        return "land"
    return "mode" if cmd.expect_mode else "info"


def _result_name(result: Any) -> str:
    if result is None:
        return "no answer"
    names = M.enums["MAV_RESULT"]
    return names[result].name if result in names else str(result)
