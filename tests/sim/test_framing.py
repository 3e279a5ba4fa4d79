"""The simulator frames its MAVLink 2 output byte for byte as pymavlink does (``sim/framing.py``).

``framing.pack(msg, mav)`` must return ``msg.pack(mav)`` exactly: the header (magic, length,
incompat and compat flags, sequence number, system and component id, 24-bit message id), the
payload with its trailing zeros cut, and the CRC-16/MCRF4XX checksum with the message's
crc_extra. The tests compare the two with pymavlink's own ``pack`` over random field values,
sequence numbers and ids: for every message the simulator builds, and for every message type of
the dialect; a signing link gets pymavlink's signed frame.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.sim import framing
from groundstation.wire import mavutil

ML = mavutil.mavlink
SIM_PACKAGE = Path(framing.__file__).parent

#: every message the simulator builds (telemetry, replies, acks), by pymavlink class name
SIM_MESSAGES = [
    "attitude", "attitude_quaternion", "autopilot_version", "battery_status", "command_ack",
    "ekf_status_report", "extended_sys_state", "global_position_int", "gps_global_origin",
    "gps_raw_int", "heartbeat", "home_position", "local_position_ned", "message_interval",
    "mission_ack", "mission_count", "mission_request_int", "param_value", "position_target_local_ned", "statustext",
    "sys_status", "timesync", "vfr_hud",
]  # fmt: skip
ALL_MESSAGES = sorted(ML.mavlink_map.values(), key=lambda cls: cls.msgname)

_INTEGER_BITS = {"int8_t": 8, "int16_t": 16, "int32_t": 32, "int64_t": 64}
_UNSIGNED_BITS = {"uint8_t": 8, "uint16_t": 16, "uint32_t": 32, "uint64_t": 64}


def _scalar(field_type: str) -> st.SearchStrategy:
    if field_type == "float":
        return st.floats(width=32)  # NaN and infinities included
    if field_type == "double":
        return st.floats()
    if field_type in _UNSIGNED_BITS:
        top = 2 ** _UNSIGNED_BITS[field_type] - 1
        return st.one_of(st.just(0), st.just(top), st.integers(0, top))  # zeros: payload truncation
    bits = _INTEGER_BITS[field_type]
    return st.one_of(st.just(0), st.integers(-(2 ** (bits - 1)), 2 ** (bits - 1) - 1))


def _field(field_type: str, length: int) -> st.SearchStrategy:
    if field_type == "char":  # char[n]: up to n bytes (pymavlink pads them with zeros)
        return st.binary(min_size=0 if length else 1, max_size=max(length, 1))
    if length:
        return st.lists(_scalar(field_type), min_size=length, max_size=length)
    return _scalar(field_type)


def messages(cls: type) -> st.SearchStrategy:
    """Instances of the pymavlink message class ``cls`` with random values in every field."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    fields = [_field(t, lengths[name]) for name, t in zip(cls.fieldnames, cls.fieldtypes)]
    return st.tuples(*fields).map(lambda values: cls(*values))


def links() -> st.SearchStrategy:
    """An unsigned MAVLink 2 link (pymavlink ``MAVLink``) of any system and component id, at any sequence number."""
    byte = st.integers(0, 255)

    def link(sysid: int, compid: int, seq: int) -> object:
        mav = ML.MAVLink(None, sysid, compid)
        mav.seq = seq
        return mav

    return st.builds(link, byte, byte, byte)


def message_class(name: str) -> type:
    return getattr(ML, f"MAVLink_{name}_message")


def test_the_list_holds_every_message_the_simulator_builds():
    built = set()
    for path in SIM_PACKAGE.glob("*.py"):
        built |= set(re.findall(r"\bMAVLink_([a-z0-9_]+)_message\(", path.read_text()))
    assert built == set(SIM_MESSAGES)


@pytest.mark.parametrize("name", SIM_MESSAGES)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_every_message_the_simulator_sends_is_framed_as_pymavlink_frames_it(name, data):
    msg = data.draw(messages(message_class(name)))
    mav = data.draw(links())
    seq = mav.seq
    frame = framing.pack(msg, mav)
    assert frame == msg.pack(mav)
    assert frame[0] == ML.PROTOCOL_MARKER_V2 and frame[2:4] == b"\x00\x00"  # unsigned: no flags
    assert mav.seq == seq  # pack does not advance the sequence number; the sender does
    assert "_pack" not in vars(msg)  # the message is left as it was


@settings(max_examples=1000, deadline=None)
@given(data=st.data())
def test_every_message_type_of_the_dialect_is_framed_as_pymavlink_frames_it(data):
    msg = data.draw(messages(data.draw(st.sampled_from(ALL_MESSAGES))))
    mav = data.draw(links())
    assert framing.pack(msg, mav) == msg.pack(mav)


def test_a_frame_decodes_to_the_message_it_was_packed_from():
    sender = ML.MAVLink(None, 7, 1)
    sender.seq = 41
    msg = ML.MAVLink_statustext_message(ML.MAV_SEVERITY_CRITICAL, b"Arm: Need Position Estimate", 0, 0)
    (decoded,) = ML.MAVLink(None, 255, 190).parse_buffer(framing.pack(msg, sender))
    assert decoded.get_type() == "STATUSTEXT" and decoded.text == "Arm: Need Position Estimate"
    header = decoded.get_header()
    assert (header.msgId, header.seq, header.srcSystem, header.srcComponent) == (253, 41, 7, 1)


@settings(max_examples=500, deadline=None)
@given(data=st.binary(max_size=300))
def test_x25crc_is_pymavlinks_checksum(data):
    assert framing.x25crc(data) == ML.x25crc(data).crc


@pytest.mark.parametrize("name", SIM_MESSAGES)
@settings(max_examples=20, deadline=None)
@given(data=st.data())
def test_a_signing_link_gets_pymavlinks_signed_frame(name, data):
    def signing_link() -> object:
        mav = ML.MAVLink(None, 9, 1)
        mav.signing.secret_key = bytes(range(32))
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = 123_456_789
        return mav

    ours, theirs = signing_link(), signing_link()  # the same signing state (a timestamp per frame)
    msg = data.draw(messages(message_class(name)))
    frame = framing.pack(msg, ours)
    assert frame == msg.pack(theirs)
    assert frame[2] & ML.MAVLINK_IFLAG_SIGNED
