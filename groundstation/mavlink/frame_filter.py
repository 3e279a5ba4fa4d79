"""What the receive path refuses, and why: the checks between a socket and the vehicles' state.

Every received frame passes these before anything reads it as telemetry; one that fails is
counted by reason in ``RxRejects`` (the report's ``rx_rejected``, the recording's ``rejected``
events) and goes no further: it is not recorded as the vehicle's ``/mavlink/<id>/rx``, does not
count as a sign of life for the watchdog and updates no vehicle state. The reasons:

- ``garbage``: bytes that do not start a MAVLink frame (neither magic 0xFD nor 0xFE), one count
  per run of them (pymavlink's ``BAD_DATA`` "Bad prefix");
- ``truncated``: a frame cut short. MAVLink over UDP carries whole frames in each datagram, so
  what is left unparsed at the end of a datagram is dropped (``drop_partial``) rather than
  glued to the start of the next datagram, where it would corrupt a good frame;
- ``bad_crc``: the CRC-16/MCRF4XX (X.25) checksum over the header, the payload and the
  message's CRC_EXTRA does not match (MAVLink serialization, "Checksum");
- ``malformed``: a header that cannot be a frame (unknown incompatibility flags, whose frames a
  MAVLink 2 receiver must drop; a length that does not fit the message);
- ``unknown_message``: a message id outside the dialect: without its CRC_EXTRA the checksum
  cannot be verified (pymavlink hands such frames on unchecked, and unchecked by signing), so
  they are dropped;
- ``bad_signature``: with a signing key, a frame that is unsigned, signed with another key, or
  replays an old timestamp (MAVLink 2 message signing, https://mavlink.io/en/guide/message_signing.html);
- ``unknown_system``: a well-formed frame from a system id that is none of the flight's vehicles;
- ``second_sender``: a frame claiming a vehicle's system id from another address or port than
  the one that system was first heard from (``PeerTable``): a second sender, whether a spoofer,
  a forgotten SITL or a looped-back router;
- ``bad_values``: a well-formed frame whose position is not finite (NaN or infinite);
- ``out_of_order``: a vehicle's position that is not newer (its ``time_boot_ms``) than the last
  one taken: a duplicated or reordered datagram (``telemetry.Telemetry``). Its frame is still
  the vehicle's (recorded, a sign of life); only the stale estimate is not used.

Signing (``verify_signature``) follows the spec's rules in the order that keeps an attacker
without the key from changing anything: the 48-bit signature (the first 6 bytes of
SHA-256(secret key + header + payload + CRC + link id + timestamp)) is checked first, then the
timestamp: per stream ``(link id, system id, component id)`` it must be newer than the last one
accepted, and a new stream's must be no more than one minute behind our own. pymavlink's
``check_signature`` records the timestamp before it checks the signature, so one forged frame
with a future timestamp would make a vehicle's genuine frames look like replays until that time
came; ours does not.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, fields
from typing import Any

from groundstation.wire import mavlink2

#: A new signing stream may start at most this far behind our timestamp (10 us units: 1 min).
NEW_STREAM_WINDOW = 6_000_000


@dataclass
class RxRejects:
    """Frames refused by the receive path, by reason (module docstring). ``parent``, if given,
    counts everything this one counts as well (a flight's total over its links)."""

    garbage: int = 0
    truncated: int = 0
    bad_crc: int = 0
    malformed: int = 0
    unknown_message: int = 0
    bad_signature: int = 0
    unknown_system: int = 0
    second_sender: int = 0
    bad_values: int = 0
    out_of_order: int = 0
    parent: RxRejects | None = None
    #: the ids behind ``unknown_message`` (PX4 sends EVENT, 410, and others pymavlink does not define)
    unknown_ids: set[int] = field(default_factory=set)

    def count(self, reason: str, n: int = 1, msg_id: int | None = None) -> None:
        setattr(self, reason, getattr(self, reason) + n)
        if msg_id is not None and len(self.unknown_ids) < 64:
            self.unknown_ids.add(msg_id)
        if self.parent is not None:
            self.parent.count(reason, n, msg_id)

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("parent", "unknown_ids")}

    @property
    def total(self) -> int:
        return sum(self.as_dict().values())

    def describe(self) -> str:
        """``"3 bad CRC, 1 second sender, 461 unknown message (id 410, 411)"`` (reasons with a
        count only; the first 8 unknown message ids), or ``"none"``."""
        parts = [f"{n} {k.replace('_', ' ').replace('crc', 'CRC')}" for k, n in self.as_dict().items() if n]
        if self.unknown_message and self.unknown_ids:
            ids = ", ".join(map(str, sorted(self.unknown_ids)[:8])) + (", ..." if len(self.unknown_ids) > 8 else "")
            i = next(k for k, p in enumerate(parts) if p.endswith("unknown message"))
            parts[i] += f" (id {ids})"
        return ", ".join(parts) or "none"


def classify_bad_data(reason: str) -> str:
    """The ``RxRejects`` reason of a pymavlink ``BAD_DATA`` message's ``reason`` text."""
    r = reason.lower()
    if "signature" in r:
        return "bad_signature"
    if "crc" in r:
        return "bad_crc"
    if "prefix" in r:
        return "garbage"
    return "malformed"


def is_unknown_message(msg: Any) -> bool:
    """A frame pymavlink could not decode because its id is outside the dialect (no CRC check)."""
    return isinstance(msg, mavlink2.MAVLink_unknown)


def unknown_id(msg: Any) -> int:
    """The message id of an ``is_unknown_message`` frame (pymavlink keeps it only in the type name)."""
    return int(msg.get_type().removeprefix("UNKNOWN_"))


def drop_partial(mav: Any) -> int:
    """Forget a partial frame left in ``mav``'s buffer (the end of a datagram); the bytes dropped."""
    left = mav.buf_len()
    if left:
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    return int(left)


def verify_signature(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """MAVLink 2 signature check (module docstring): the signature first, then the timestamp.

    Installed as ``mav.check_signature`` of a signing ``Link``; pymavlink calls it for every
    signed frame whose CRC is good (unsigned frames are refused before, as no
    ``allow_unsigned_callback`` is set)."""
    signing = mav.signing
    if signing.secret_key is None or len(msgbuf) < mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN + 12:
        return False
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if digest != bytes(msgbuf[-6:]):
        return False
    link_id = msgbuf[-13]
    timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    stream = (link_id, src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None:
        if timestamp <= last:
            return False  # a replay, or a duplicate of a frame already taken
    elif timestamp + NEW_STREAM_WINDOW < signing.timestamp:
        return False  # a new stream more than a minute old: a recording played back
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


class PeerTable:
    """Which address each system id is heard from: pinned by its first frame (module docstring).

    ``admit(system_id, addr)`` is True for the pinned address (or the first one), False for any
    other. A TCP link has one peer, so it admits everything (``addr`` None)."""

    def __init__(self) -> None:
        self.peers: dict[int, Any] = {}

    def admit(self, system_id: int, addr: Any) -> bool:
        if addr is None:
            return True
        known = self.peers.get(system_id)
        if known is None:
            self.peers[system_id] = addr
            return True
        return bool(known == addr)

    def get(self, system_id: int | None, default: Any = None) -> Any:
        return self.peers.get(system_id, default) if system_id is not None else default

    def __contains__(self, system_id: object) -> bool:
        return system_id in self.peers
