"""A ground station for the simulator tests: a pymavlink link to one simulated vehicle, and the
mission, vehicle indices and loopback address each test stands its fleet on.

Every test talks to the simulator over real sockets with real MAVLink 2 bytes: a pymavlink
connection as a ground station (``udpin:`` for PX4, ``tcp:`` for ArduPilot), and in one test an
independent implementation, MAVSDK. Each test uses its own vehicle indices (``indices``), so
ports and system ids never collide, also between the files of tests/sim/ (one counter for the
session).
"""

from __future__ import annotations

import functools
import itertools
import math
import socket
import time
from pathlib import Path

import numpy as np

from groundstation.mission import Limits, Mission, Origin, Vehicle
from groundstation.sim.fleet import SimFleet
from groundstation.wire import mavutil
from support.hosts import worker_host

ML = mavutil.mavlink
REPO = Path(__file__).resolve().parents[2]
NAN = math.nan

# type_masks (bit set = field ignored)
IGNORE_POS = 0b000000111
IGNORE_VEL = 0b000111000
IGNORE_ACC = 0b111000000
IGNORE_YAW = ML.POSITION_TARGET_TYPEMASK_YAW_IGNORE | ML.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
POSITION_ONLY = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW
VELOCITY_ONLY = IGNORE_POS | IGNORE_ACC | IGNORE_YAW
PVA = IGNORE_YAW

#: the tests' loopback address: DESIGN.md's ports, apart from other runs on 127.0.0.1 (the
#: machine may be shared; `gs sim --host` does the same)
HOST = worker_host(7)
Sim = functools.partial(SimFleet, host=HOST)
_next_index = itertools.count(20)


def bindable(kind: int, host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind((host, port))
            return True
        except OSError:
            return False


def _free(k: int, host: str = HOST) -> bool:
    """Vehicle index k's ports are not in use (other runs may share this machine)."""
    return bindable(socket.SOCK_DGRAM, host, 14540 + k) and bindable(socket.SOCK_STREAM, host, 5760 + 10 * k)


def indices(n: int = 1) -> int:
    """First of ``n`` consecutive vehicle indices no other test uses and whose ports are free
    (ports 14540+k, 5760+10k; system id k+1)."""
    while True:
        first = next(_next_index)
        assert first + n <= 255, "out of vehicle indices"
        if all(_free(j) for j in range(first, first + n)):
            for _ in range(n - 1):
                next(_next_index)
            return first


def mission(*starts, origin=Origin(47.3977, 8.5456, 488.0), v_max=3.0, a_max=5.0) -> Mission:
    vehicles = tuple(
        Vehicle(f"uav{i + 1}", np.array(s, dtype=float), np.array(s, dtype=float)) for i, s in enumerate(starts)
    )
    return Mission(
        name="test",
        duration_s=10.0,
        radius_m=0.5,
        vehicles=vehicles,
        origin=origin,
        limits=Limits(velocity_max_mps=np.full(3, v_max), acceleration_max_mps2=np.full(3, a_max)),
    )


class Gcs:
    """A minimal ground station on a real pymavlink connection to one simulated vehicle."""

    def __init__(
        self, fleet: SimFleet, i: int = 0, key: bytes | None = None, sysid: int = 255, wait_heartbeat: bool = True
    ):
        ep = fleet.endpoints()[i]
        self.target = ep.sysid
        self.conn = mavutil.mavlink_connection(ep.url, source_system=sysid, source_component=190)
        self.seen: dict[str, int] = {}  # every message type received from the vehicle, with counts
        self.texts: list[str] = []  # every STATUSTEXT
        self.last: dict = {}  # the latest message of each type
        self.conn.mav.set_callback(self._count)
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        if wait_heartbeat:
            self.wait(None)  # udpin: the first packet tells pymavlink where the vehicle is
            self.heartbeat = self.fresh_heartbeat()

    def _count(self, m) -> None:
        if m.get_srcSystem() == self.target:
            self.seen[m.get_type()] = self.seen.get(m.get_type(), 0) + 1
            self.last[m.get_type()] = m
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)

    def close(self) -> None:
        self.conn.close()

    def recv(self, types=None, timeout: float = 3.0):
        return self.conn.recv_match(type=types, blocking=True, timeout=timeout)

    def wait(self, types, cond=lambda m: True, timeout: float = 3.0, during=None):
        """The first message of ``types`` satisfying ``cond``; ``during()`` is called every 50 ms."""
        deadline = time.monotonic() + timeout
        next_call = 0.0
        while time.monotonic() < deadline:
            if during is not None and time.monotonic() >= next_call:
                during()
                next_call = time.monotonic() + 0.05
            m = self.conn.recv_match(type=types, blocking=True, timeout=0.02 if during else 0.2)
            if m is not None and m.get_srcSystem() == self.target and cond(m):
                if m.get_type() == "HEARTBEAT":
                    self.heartbeat = m
                return m
        raise AssertionError(f"no {types} satisfying the condition within {timeout} s")

    def command(self, command: int, *params: float, timeout: float = 2.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target, 1, command, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout)

    def fresh_heartbeat(self):
        """A HEARTBEAT sent on request now (MAV_CMD_REQUEST_MESSAGE), not the next 1 Hz one."""
        assert self.command(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_HEARTBEAT).result == 0
        return self.wait("HEARTBEAT", timeout=1.0)

    def send_heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def setpoint(
        self, ned=(NAN, NAN, NAN), vel=(NAN, NAN, NAN), acc=(NAN, NAN, NAN), mask=PVA, frame=ML.MAV_FRAME_LOCAL_NED
    ) -> None:
        self.conn.mav.set_position_target_local_ned_send(0, self.target, 1, frame, mask, *ned, *vel, *acc, 0.0, 0.0)

    def armed(self) -> bool:
        return bool(self.fresh_heartbeat().base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED)


def px4_mode(m) -> tuple[int, int]:
    return (m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF


def near(m, ned, tol: float) -> bool:
    return math.dist((m.x, m.y, m.z), ned) < tol
