"""The exceptions a user can meet, each tied to one exit code of the CLI (DESIGN.md, exit codes).

Library code raises these; only ``groundstation.cli`` turns them into a message and an exit code.
"""

from __future__ import annotations


class GroundstationError(Exception):
    """Base class: ``exit_code`` is what ``gs`` exits with, ``str(err)`` the one-line message."""

    exit_code = 1


class MissionError(GroundstationError):
    """Bad input (exit 2): names the offending field and, when YAML gives it, the line.

    ``MissionError("vehicles[1].goal_m", "expected 3 numbers, got 2", line=14)`` reads
    ``vehicles[1].goal_m: expected 3 numbers, got 2 (line 14)``.
    """

    exit_code = 2

    def __init__(self, field: str, message: str, line: int | None = None):
        self.field = field
        self.message = message
        self.line = line
        where = f" (line {line})" if line is not None else ""
        super().__init__(f"{field}: {message}{where}" if field else f"{message}{where}")


class InputError(GroundstationError):
    """Bad input that is not a mission field (exit 2): an unreadable file, a bad option value."""

    exit_code = 2


class InfeasibleError(GroundstationError):
    """No safe plan exists or none was found (exit 3); the message says which constraint and who.

    Raised by the SCP loop (``planning/scp.py``), it carries ``worst``: the worst violation of its
    last iterate as ``(kind, i, j, t_s, distance_m)``, for callers that repair (``decoupled.py``);
    others do not set it (read it with ``getattr(error, "worst", ())``).
    """

    exit_code = 3
    worst: tuple[str, int, int, float, float] | tuple[()]


class LimitsInfeasibleError(InfeasibleError):
    """The limits alone (position box, velocity, acceleration, jerk) admit no rest-to-rest
    trajectory for some vehicle: no planning method can do better (exit 3)."""


class FlightAborted(GroundstationError):
    """A flight was aborted (exit 4); the message gives the reason (which vehicle, what happened)."""

    exit_code = 4
