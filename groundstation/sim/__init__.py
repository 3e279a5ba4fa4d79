"""The loopback simulator (``gs sim``): vehicles that speak MAVLink like PX4 or ArduPilot SITL.

It talks to the rest of the product only through MAVLink bytes on its sockets and the mission
(or show) it stands its fleet on, as a real SITL would; it imports nothing of the flight code
(``groundstation.mavlink``), nor the flight code anything of it (docs/architecture.md). The
modules and what each owns are listed in docs/sim.md.
"""

from groundstation.sim.faults import Silence
from groundstation.sim.fleet import SimFleet, sim_command

__all__ = ["Silence", "SimFleet", "sim_command"]
