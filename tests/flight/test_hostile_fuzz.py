"""A fuzz of the receive path (hypothesis): random datagrams, and valid frames mutated (bytes
flipped, cut, inserted, dropped, spliced), sent over a real UDP socket to the flight's own
transport and read the way the I/O thread reads them (``PymavlinkTransport.read_pending``:
``link.Link`` and ``frame_filter``, then ``Telemetry``).

It must never raise, and garbage must never become vehicle state: every frame handed on (and
recorded as the vehicle's rx) is byte for byte one of the valid frames that went in, and every
position the vehicle state takes is one that a valid frame carried.
"""

from __future__ import annotations

import socket
import time
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.flying import HOST

from groundstation.mavlink.options import FlightOptions, VehicleLink
from groundstation.mavlink.pymavlink_backend import PymavlinkTransport
from groundstation.mavlink.report import StreamStats
from groundstation.mavlink.setpoints import FrameTransform
from groundstation.mavlink.telemetry import Telemetry, VehicleState
from groundstation.wire import mavlink2

SYSID = 1
FUZZ = settings(
    max_examples=300,
    deadline=None,
    derandomize=True,  # the same examples every run: a failure is reproducible, a pass is not luck
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


class Frames:
    """What the transport records, kept in memory."""

    def __init__(self) -> None:
        self.rx: list[bytes] = []
        self.positions: list[np.ndarray] = []

    def mavlink(self, vehicle_id: str, direction: str, raw: bytes, t_ns: int) -> None:
        self.rx.append(bytes(raw))

    def position(self, vehicle_id: str, t_ns: int, position_enu_m: Any, *a: Any, **k: Any) -> None:
        self.positions.append(np.array(position_enu_m))

    def fix(self, *a: Any, **k: Any) -> None:
        pass

    def event(self, *a: Any, **k: Any) -> None:
        pass


class Station:
    """One vehicle's receive path on a real socket, and a sender standing in for the vehicle."""

    def __init__(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((HOST, 0))
            port = s.getsockname()[1]
        self.rec = Frames()
        self.v = VehicleState(0, "uav1", SYSID, f"udpin:{HOST}:{port}")
        self.v.transform = FrameTransform.swap()
        self.telemetry = Telemetry(self.rec, None, 0.0, self._on_position)
        self.stats = StreamStats()
        self.transport = PymavlinkTransport(
            [self.v],
            [VehicleLink("uav1", self.v.url, SYSID)],
            FlightOptions(),
            self.telemetry,
            self.rec,
            self.stats,
            None,
        )
        self.sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = (HOST, port)

    def _on_position(self, v: VehicleState, now: float, t_ns: int) -> None:
        self.rec.position(v.id, t_ns, v.position_enu)

    def send(self, datagrams: list[bytes]) -> None:
        for d in datagrams:
            if d:
                self.sender.sendto(d, self.addr)
        idle = 0
        while idle < 3:  # loopback delivers at once: read until the socket stays empty
            if self.transport.read_pending(self.v):
                idle = 0
            else:
                idle += 1
                time.sleep(0.001)

    def close(self) -> None:
        self.transport.loop.stop()
        self.transport.close()
        self.sender.close()


def valid_frames(n: int = 6) -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    out = [mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 3).pack(mav)]
    for i in range(n - 1):
        mav.seq = (mav.seq + 1) % 256
        out.append(mav.local_position_ned_encode(100 * i, 1.0 + i, 2.0 + i, -3.0 - i, 0.1, 0.2, 0.3).pack(mav))
    return out


VALID = valid_frames()
VALID_POSITIONS = [np.array([2.0 + i, 1.0 + i, 3.0 + i]) for i in range(len(VALID) - 1)]  # in ENU


@st.composite
def mutated(draw: st.DrawFn) -> list[bytes]:
    """Valid frames, some mutated, spread over datagrams."""
    stream = bytearray(b"".join(draw(st.lists(st.sampled_from(VALID), min_size=1, max_size=6))))
    for _ in range(draw(st.integers(0, 6))):
        op = draw(st.sampled_from(["flip", "cut", "insert", "delete", "magic"]))
        i = draw(st.integers(0, max(0, len(stream) - 1)))
        if op == "flip" and stream:
            stream[i] ^= draw(st.integers(1, 255))
        elif op == "cut":
            del stream[i:]
        elif op == "insert":
            stream[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete" and stream:
            del stream[i : i + draw(st.integers(1, 8))]
        elif op == "magic":
            stream[i:i] = bytes([draw(st.sampled_from([0xFD, 0xFE]))])
    cuts = sorted(draw(st.lists(st.integers(0, len(stream)), max_size=3)))
    parts, prev = [], 0
    for c in [*cuts, len(stream)]:
        parts.append(bytes(stream[prev:c]))
        prev = c
    return parts


def check_nothing_made_up(station: Station) -> None:
    for raw in station.rec.rx:
        assert raw in VALID, raw.hex()
    for p in station.rec.positions:
        assert any(np.allclose(p, q) for q in VALID_POSITIONS), p
    if station.v.position_ned is not None:
        assert any(np.allclose(station.v.position_enu, q) for q in VALID_POSITIONS)


@FUZZ
@given(st.lists(st.binary(min_size=0, max_size=300), min_size=1, max_size=4))
def test_random_datagrams_never_raise_and_never_become_vehicle_state(datagrams):
    station = Station()
    try:
        station.send(datagrams)
        assert station.rec.rx == [] and station.rec.positions == []
        assert station.v.last_rx is None and station.v.position_ned is None and station.v.mode == "?"
    finally:
        station.close()


@FUZZ
@given(mutated())
def test_mutated_valid_frames_never_raise_and_only_valid_frames_get_through(datagrams):
    station = Station()
    try:
        station.send(datagrams)
        check_nothing_made_up(station)
        assert station.stats.rx_frames == len(station.rec.rx)  # what was taken is what was recorded
    finally:
        station.close()


@FUZZ
@given(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.floats(allow_nan=True, allow_infinity=True, width=32),
)
def test_a_well_formed_position_that_is_not_finite_changes_nothing(x, vx):
    """A frame can be valid and still garbage: NaN or infinite positions are counted, not used."""
    station = Station()
    try:
        mav = mavlink2.MAVLink(None, srcSystem=SYSID, srcComponent=1)
        station.send([mav.local_position_ned_encode(0, x, 0.0, -1.0, vx, 0.0, 0.0).pack(mav)])
        finite = np.isfinite(x) and np.isfinite(vx)
        assert (station.v.position_ned is not None) == bool(finite)
        assert station.stats.rx_rejected.bad_values == (0 if finite else 1)
    finally:
        station.close()


def test_a_late_or_duplicated_position_does_not_move_the_vehicle_back():
    """Reordered and duplicated datagrams (docs/reliability.md): the estimate with the newest
    ``time_boot_ms`` stands; a reboot (time going back by more than 10 s) starts again."""
    station = Station()
    try:
        mav = mavlink2.MAVLink(None, srcSystem=SYSID, srcComponent=1)

        def pos(t_ms: int, north: float) -> bytes:
            return mav.local_position_ned_encode(t_ms, north, 0.0, -1.0, 0.0, 0.0, 0.0).pack(mav)

        station.send([pos(50_000, 2.0)])
        station.send([pos(49_900, 1.0), pos(50_000, 1.5)])  # late, then a duplicate's time
        assert station.v.position_ned[0] == 2.0
        assert station.stats.rx_rejected.out_of_order == 2
        station.send([pos(50_100, 3.0)])
        assert station.v.position_ned[0] == 3.0
        station.send([pos(200, 0.5)])  # rebooted
        assert station.v.position_ned[0] == 0.5
        assert len(station.rec.rx) == 5  # all of them the vehicle's own frames, all recorded
    finally:
        station.close()
