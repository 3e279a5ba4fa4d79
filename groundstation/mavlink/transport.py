"""What the flight's phases need from a backend, and nothing more: the transport interface.

The phases (flight.py), the command retries (commands.py), the setpoint clock (stream.py), the
watchdog and the report are written once, against this. A transport

- finds the vehicles and keeps their ``VehicleState`` current (through ``telemetry.Telemetry``);
- sends one attempt of a command (``send_command``) and puts the answer in ``VehicleState.acks``
  (``commands.run_commands`` retries and confirms);
- asks for the telemetry the flight watches (``request_telemetry``);
- sends a send group's setpoints at its deadline (``stream_tick``, on the I/O thread ``loop``);
- says what it knows about a silent vehicle (``why_silent``), reads what waits for one before the
  watchdog calls it silent (``read_pending``), and may add readiness problems of its own.

Two implement it: ``pymavlink_backend.PymavlinkTransport`` (our sockets, ``link.LinkLoop``) and
``mavsdk_backend.MavsdkTransport`` (MAVSDK's native API above the same sockets, on a raw connection).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

from groundstation.mavlink.autopilots import Command
from groundstation.mavlink.link import LinkLoop
from groundstation.mavlink.options import FlightOptions, VehicleLink
from groundstation.mavlink.recorder_process import Recorder
from groundstation.mavlink.report import StreamStats
from groundstation.mavlink.stream import SetpointStream
from groundstation.mavlink.telemetry import Telemetry, VehicleState


class Transport(ABC):
    """A backend: how the vehicles are reached (see the module docstring).

    Made with the fleet's ``vehicles`` (one ``VehicleState`` per plan vehicle, in plan order) and
    their ``links``; opening them may raise ``FlightAborted`` (naming the vehicle) or
    ``InputError``. ``loop`` is the I/O thread every periodic job of the flight runs on.
    """

    loop: LinkLoop
    #: Parameters the backend itself changes on the vehicles while flying (MAVSDK's takeoff sets
    #: MIS_TAKEOFF_ALT): read before the flight and put back after a normal landing (``backstops``).
    touches_params: tuple[str, ...] = ()

    @abstractmethod
    def __init__(
        self,
        vehicles: list[VehicleState],
        links: list[VehicleLink],
        options: FlightOptions,
        telemetry: Telemetry,
        recorder: Recorder,
        stats: StreamStats,
        signing_key: bytes | None,
    ): ...

    def start(self) -> None:  # noqa: B027 - optional: a backend may have no jobs of its own
        """The loop runs: add the transport's own periodic jobs to it."""

    @abstractmethod
    def close(self) -> None:
        """Release the connections (the loop has stopped)."""

    @abstractmethod
    def send_command(self, v: VehicleState, cmd: Command, confirmation: int = 0) -> None:
        """Send one attempt of ``cmd`` to ``v`` (any thread); its answer lands in ``v.acks[cmd.command]``."""

    def send_message(self, v: VehicleState, build: Any) -> bool:
        """Send the message ``build(mav)`` (``mav``: the link's pymavlink ``MAVLink``) to ``v``, for
        the parameter and mission protocols (``backstops.py``); False: this backend cannot."""
        return False

    @abstractmethod
    def request_telemetry(self) -> None:
        """Ask every vehicle for what the flight watches (repeated while waiting for it)."""

    @abstractmethod
    def stream_tick(self, stream: SetpointStream, group: int, deadline: float) -> None:
        """Send ``stream.targets(deadline, group)`` now and account for it (I/O thread)."""

    def read_pending(self, v: VehicleState) -> bool:
        """Read and decode what is waiting for ``v`` now; True if anything was (I/O thread)."""
        return False

    @abstractmethod
    def why_silent(self, v: VehicleState) -> str:
        """``v`` and what is known about why it sent no heartbeat (heard others, rejected frames)."""

    def readiness(self, v: VehicleState) -> list[str]:
        """What keeps ``v`` from being ready to arm, beyond what its telemetry shows (empty: nothing)."""
        return []

    def check_heartbeats(self) -> None:  # noqa: B027 - optional: most backends fly what answers
        """Every vehicle has sent a heartbeat: raise ``FlightAborted`` if one cannot be flown here."""
