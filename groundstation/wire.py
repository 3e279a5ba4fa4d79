"""MAVLink 2 on the wire: the one place groundstation imports pymavlink's dialect from.

pymavlink chooses its wire protocol when ``mavutil`` is first imported, from the ``MAVLINK20``
environment variable. This module sets it, once for the whole process, before that import, and
hands out what the rest uses: ``mavlink2``, the ardupilotmega dialect in MAVLink 2 (common messages
plus ArduPilot's; PX4 speaks the common ones), and ``mavutil``, whose ``mavutil.mavlink`` is then
pymavlink's default MAVLink 2 dialect ("all", a superset of ardupilotmega). The flight code
(``mavlink/``), the simulator (``sim/``) and the replay import pymavlink only through here, so no
import order can leave one of them on MAVLink 1.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

assert mavutil.mavlink.WIRE_PROTOCOL_VERSION == "2.0", "pymavlink was imported before groundstation.wire"

__all__ = ["mavlink2", "mavutil"]
