"""Everything that touches a MAVLink link: dialects, links, the fleet runner, the loopback simulator.

MAVLink 2 everywhere: ``MAVLINK20`` is set here, before any submodule imports pymavlink.
"""

import os

os.environ["MAVLINK20"] = "1"
