"""Hostile bytes at the MAVLink edge: random bytes, truncated frames, bad CRC, unknown message
ids, frames from an unknown system id, a second sender claiming a vehicle's system id, and
unsigned or forged frames when signing is on. Each is counted by reason (``frame_filter``),
none reaches a vehicle's state or its recorded rx frames, and a flight with a hostile sender on
every vehicle's port completes as if it were not there.

Real UDP sockets on ``HOST``, real MAVLink 2 bytes packed by pymavlink.
"""

from __future__ import annotations

import hashlib
import random
import socket
import struct
import threading
import time

import pytest
from support.flying import FAST, HOST, RADIUS_M, SIM_TRACKING_TOLERANCE_M, free_base, lanes_plan

from groundstation.mavlink.flight import FlightOptions, fly, resolve_links
from groundstation.mavlink.link import SIGNING_EPOCH_S, Link
from groundstation.recording import FlightRecorder, read_flight
from groundstation.sim.fleet import SimFleet
from groundstation.wire import mavlink2

KEY = bytes(range(32))
FAR_M = 50.0  # where the spoofed positions say a vehicle is: taken as telemetry, it would abort


def packer(sysid: int, key: bytes | None = None, timestamp: int | None = None) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = timestamp or int((time.time() - SIGNING_EPOCH_S) * 100_000)
    return mav


def heartbeat(mav: mavlink2.MAVLink) -> bytes:
    return mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 3).pack(mav)


def position(mav: mavlink2.MAVLink, x: float = FAR_M) -> bytes:
    return mav.local_position_ned_encode(1000, x, x, -x, 0, 0, 0).pack(mav)


def random_bytes(rng: random.Random, n: int = 64) -> bytes:
    """Bytes that never start a frame (no 0xFD / 0xFE): one run of garbage."""
    return bytes(rng.choice([b for b in range(256) if b not in (0xFD, 0xFE)]) for _ in range(n))


def bad_crc(frame: bytes) -> bytes:
    return frame[:-1] + bytes([frame[-1] ^ 0x5A])


def unknown_message(sysid: int, msgid: int = 0xABCDE) -> bytes:
    """A well-formed MAVLink 2 header and payload with a message id outside the dialect."""
    payload = b"\x01\x02\x03\x04"
    header = struct.pack("<BBBBBBB", 0xFD, len(payload), 0, 0, 7, sysid, 1) + msgid.to_bytes(3, "little")
    return header + payload + b"\x00\x00"


def forged(frame_unsigned: bytes, timestamp: int) -> bytes:
    """``frame_unsigned`` (MAVLink 2) re-signed with a wrong key and ``timestamp``."""
    body = bytearray(frame_unsigned)
    body[2] |= mavlink2.MAVLINK_IFLAG_SIGNED
    # the CRC does not cover the incompat flags' signed bit... it does: recompute it
    msgid = int.from_bytes(body[7:10], "little")
    crc = mavlink2.x25crc(bytes(body[1:-2]))
    crc.accumulate(bytes([mavlink2.mavlink_map[msgid].crc_extra]))
    body[-2:] = struct.pack("<H", crc.crc)
    tail = bytes([0]) + timestamp.to_bytes(6, "little")
    sig = hashlib.sha256(bytes(32 * [9]) + bytes(body) + tail).digest()[:6]
    return bytes(body) + tail + sig


def udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def read_all(link: Link, settle_s: float = 0.3) -> list:
    out: list = []
    deadline = time.monotonic() + settle_s
    while time.monotonic() < deadline:
        out += link.read()
        time.sleep(0.01)
    return out


def test_each_kind_of_bad_frame_is_counted_and_none_is_handed_on():
    port = udp_port()
    link = Link(f"udpin:{HOST}:{port}")
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    hostile = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = packer(1)
        vehicle.sendto(heartbeat(mav), (HOST, port))  # the vehicle is heard first: its address is pinned
        assert [m.get_type() for m, _ in read_all(link)] == ["HEARTBEAT"]
        rng = random.Random(1)
        good = position(packer(1), 1.0)
        attacks = {
            "garbage": [random_bytes(rng), random_bytes(rng)],
            "truncated": [good[:-5], good[:12]],
            "bad_crc": [bad_crc(good), bad_crc(heartbeat(packer(1)))],
            "unknown_message": [unknown_message(1)],
            "second_sender": [position(packer(1)), heartbeat(packer(1))],
        }
        for frames in attacks.values():
            for frame in frames:
                hostile.sendto(frame, (HOST, port))
        vehicle.sendto(position(mav, 1.0), (HOST, port))  # the vehicle still gets through
        got = read_all(link)
        assert [(m.get_type(), m.x) for m, _ in got] == [("LOCAL_POSITION_NED", 1.0)]
        counts = link.rejects.as_dict()
        for reason, frames in attacks.items():
            assert counts[reason] == len(frames), (reason, counts)
        assert link.rejects.total == sum(len(f) for f in attacks.values())
        assert "1 unknown message (id 703710)" in link.rejects.describe()  # the id says which dialect lacks it
    finally:
        link.close()
        vehicle.close()
        hostile.close()


def test_truncated_frame_does_not_swallow_the_next_datagrams_frame():
    """MAVLink over UDP: a datagram holds whole frames. A cut-off frame must not be completed
    with the start of the next datagram (which would cost that good frame as well)."""
    port = udp_port()
    link = Link(f"udpin:{HOST}:{port}")
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = packer(1)
        sender.sendto(heartbeat(mav)[:-3], (HOST, port))
        sender.sendto(position(mav, 2.0), (HOST, port))
        got = read_all(link)
        assert [m.get_type() for m, _ in got] == ["LOCAL_POSITION_NED"]
        assert link.rejects.truncated == 1
    finally:
        link.close()
        sender.close()


def test_with_signing_unsigned_and_forged_frames_are_rejected_and_cannot_lock_a_vehicle_out():
    """A forged frame (wrong key) with a timestamp an hour ahead must not move the stream's
    timestamp: the vehicle's genuine frames that follow are still accepted (MAVLink 2 signing:
    the signature is checked before the timestamp is believed)."""
    port = udp_port()
    link = Link(f"udpin:{HOST}:{port}", signing_key=KEY)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = packer(1, KEY)
        vehicle.sendto(heartbeat(mav), (HOST, port))
        assert len(read_all(link)) == 1
        future = int((time.time() + 3600 - SIGNING_EPOCH_S) * 100_000)
        vehicle.sendto(position(packer(1)), (HOST, port))  # unsigned, from the vehicle's own address
        vehicle.sendto(forged(position(packer(1)), future), (HOST, port))
        vehicle.sendto(position(mav, 3.0), (HOST, port))
        got = read_all(link)
        assert [(m.get_type(), m.x) for m, _ in got] == [("LOCAL_POSITION_NED", 3.0)]
        assert link.rejects.bad_signature == 2 and link.rejected == 2
    finally:
        link.close()
        vehicle.close()


class Hostile(threading.Thread):
    """Sends every kind of bad frame to each vehicle's ground-station port, every 20 ms, once the
    fleet is armed (the vehicles were found long before: their addresses are pinned)."""

    def __init__(self, sim: SimFleet, ports: list[int], sysids: list[int], signed: bool):
        super().__init__(daemon=True)
        self.sim, self.ports, self.sysids, self.signed = sim, ports, sysids, signed
        self.stop = threading.Event()
        self.sent = 0

    def frames(self, rng: random.Random, sysid: int) -> list[bytes]:
        out = [
            random_bytes(rng, rng.randint(1, 200)),
            position(packer(sysid))[: rng.randint(1, 30)],
            bad_crc(position(packer(sysid))),
            unknown_message(sysid),
            heartbeat(packer(200 if sysid < 150 else 100)),  # a system that is no vehicle of the flight
            position(packer(sysid)),  # a second sender claiming the vehicle's id
        ]
        if self.signed:
            future = int((time.time() + 3600 - SIGNING_EPOCH_S) * 100_000)
            out.append(forged(position(packer(sysid)), future))
        return out

    def run(self) -> None:
        rng = random.Random(7)
        while not self.stop.is_set() and not all(s.armed for s in self.sim.snapshot()):
            time.sleep(0.02)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not self.stop.is_set():
                for port, sysid in zip(self.ports, self.sysids):
                    for frame in self.frames(rng, sysid):
                        try:
                            s.sendto(frame, (HOST, port))
                            self.sent += 1
                        except OSError:
                            pass
                time.sleep(0.02)


@pytest.mark.parametrize("signed, base", [(False, 184), (True, 188)], ids=["unsigned-link", "signed-link"])
def test_a_flight_with_a_hostile_sender_on_every_port_completes_untouched(tmp_path, signed, base):
    plan = lanes_plan()
    base = free_base(base)
    key = KEY if signed else None
    with SimFleet(plan.mission, autopilot="px4", instance_base=base, host=HOST, signing_key=key) as sim:
        links = resolve_links(plan, autopilot_ports="px4", instance_base=base, host=HOST)
        hostile = Hostile(sim, [14540 + base + i for i in range(4)], [base + i + 1 for i in range(4)], signed)
        hostile.start()
        try:
            with FlightRecorder(tmp_path / "flight.mcap", plan) as rec:
                report = fly(plan, links, FlightOptions(**FAST), recorder=rec, signing_key=key)
        finally:
            hostile.stop.set()
            hostile.join(2)
    assert hostile.sent > 500
    assert report.aborted is None
    for v in report.vehicles:
        assert v.goal_error_m < 0.2 and v.max_tracking_error_m < 0.5, v
        assert v.closest_approach_m >= RADIUS_M - SIM_TRACKING_TOLERANCE_M, v
    counts = report.stream.rx_rejected.as_dict()
    expected = ["garbage", "truncated", "bad_crc", "unknown_message"]
    # with signing, an unsigned frame is refused before its system id or sender is looked at
    expected += ["bad_signature"] if signed else ["unknown_system", "second_sender"]
    assert all(counts[r] > 20 for r in expected), counts
    assert report.to_json()["stream"]["rx_rejected"] == counts
    assert "rejected" in report.format()
    flight = read_flight(tmp_path / "flight.mcap")
    assert not flight.recovered
    rejected = [e for e in flight.events if e.kind == "rejected"]
    assert {e.vehicle_id for e in rejected} == set(plan.ids)
    last = {e.vehicle_id: e.data for e in rejected}  # the last event of each link: its totals,
    for r, n in counts.items():  # recorded as the I/O thread stopped, after the report was made
        assert sum(d[r] for d in last.values()) >= n, r
    print(
        f"\nFIGURES hostile {'signed' if signed else 'unsigned'}: {hostile.sent} hostile datagrams; "
        f"rejected {counts}; max tracking {max(v.max_tracking_error_m for v in report.vehicles):.3f} m; "
        f"goal error max {max(v.goal_error_m for v in report.vehicles):.3f} m; "
        f"closest {min(v.closest_approach_m for v in report.vehicles):.3f} m; recording recovered={flight.recovered}"
    )
    recorded = sum(len(flight.mavlink[v]["rx"]) for v in plan.ids)  # data lost: none
    assert recorded == report.stream.rx_frames - report.stream.rx_rejected.unknown_system
    parser = mavlink2.MAVLink(None)
    for vid in plan.ids:  # nothing hostile was recorded as the vehicle's
        for _, frame in flight.mavlink[vid]["rx"]:
            for m in parser.parse_buffer(frame) or ():
                assert m.get_type() != "BAD_DATA"
                if m.get_type() == "LOCAL_POSITION_NED":
                    assert abs(m.x) < 10, m
