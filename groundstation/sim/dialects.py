"""The one place an autopilot dialect is chosen: ``gs sim --autopilot NAME`` -> its ``Firmware`` class.

The rest of the simulator never names a dialect: the fleet asks the class it gets here for its
sockets, URLs, parameters and defaults, and each vehicle asks its instance for every decision.
A new dialect is a module beside ``px4.py`` and ``ardupilot.py`` with a ``firmware.Firmware``
subclass, and one entry in ``FIRMWARES`` (docs/sim.md, "Adding a dialect"); ``gs sim
--autopilot`` lists its choices in cli.py.
"""

from __future__ import annotations

from groundstation.errors import InputError
from groundstation.sim.ardupilot import ArduCopter
from groundstation.sim.firmware import Firmware
from groundstation.sim.px4 import Px4

FIRMWARES: dict[str, type[Firmware]] = {"px4": Px4, "ardupilot": ArduCopter}


def firmware_for(autopilot: str) -> type[Firmware]:
    """The dialect called ``autopilot`` ("px4" or "ardupilot"); InputError for any other name."""
    try:
        return FIRMWARES[autopilot]
    except (KeyError, TypeError):
        raise InputError(f"autopilot: expected one of {sorted(FIRMWARES)}, got {autopilot!r}") from None
