"""MCAP in and out: the one place the ``mcap`` library is used.

``McapOut`` writes (chunked, zstd), registering every JSON channel's ``jsonschema`` schema
(``schemas.SCHEMAS``) on first use; ``McapScan`` reads record by record up to the first damaged
one, so a file cut off by a crash or ``kill -9`` still yields everything before the damage.
``dumps`` is the JSON encoding of every message (float ``repr``: numbers read back bit for bit);
``JsonTemplate`` writes the many messages that differ only in a few numbers fast.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.exceptions import RecordLengthLimitExceeded
from mcap.records import Channel, Chunk, Footer, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from groundstation.errors import InputError
from groundstation.recording.schemas import SCHEMAS

MCAP_MAGIC = b"\x89MCAP0\r\n"


def json_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def dumps(obj) -> bytes:
    # float repr is the shortest string that round-trips, so numbers come back bit for bit.
    return json.dumps(obj, separators=(",", ":"), default=json_default).encode()


def library() -> str:
    try:
        from importlib.metadata import version

        return f"groundstation {version('groundstation')}"
    except Exception:  # not installed (running from a checkout)
        return "groundstation"


class McapOut:
    """An ``mcap.writer.Writer`` whose schemas and channels are registered on first use."""

    def __init__(self, stream, chunk_size: int):
        self.writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library=library())
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[int, int] = {}

    def _channel(self, topic: str, encoding: str, schema_name: str | None, metadata: dict) -> int:
        if topic not in self._channel_ids:
            schema_id = 0
            if schema_name is not None:
                if schema_name not in self._schema_ids:
                    self._schema_ids[schema_name] = self.writer.register_schema(
                        schema_name, "jsonschema", dumps(SCHEMAS[schema_name])
                    )
                schema_id = self._schema_ids[schema_name]
            self._channel_ids[topic] = self.writer.register_channel(topic, encoding, schema_id, metadata)
        return self._channel_ids[topic]

    def _add(self, channel_id: int, t_ns: int, data: bytes) -> None:
        seq = self._sequence.get(channel_id, 0)
        self._sequence[channel_id] = seq + 1
        self.writer.add_message(channel_id, log_time=t_ns, publish_time=t_ns, data=data, sequence=seq)

    def json(self, topic: str, schema_name: str, message: dict, t_ns: int) -> None:
        self._add(self._channel(topic, "json", schema_name, {}), int(t_ns), dumps(message))

    def raw_json(self, topic: str, schema_name: str, text: str, t_ns: int) -> None:
        """A message already encoded as JSON text (``JsonTemplate``)."""
        self._add(self._channel(topic, "json", schema_name, {}), int(t_ns), text.encode())

    def raw(self, topic: str, encoding: str, data: bytes, t_ns: int, metadata: dict) -> None:
        self._add(self._channel(topic, encoding, None, metadata), int(t_ns), bytes(data))


class JsonTemplate:
    """A JSON message written once, with the numbers that change from message to message left
    as slots, then filled with ``%`` formatting: the timeline repeats the same entities every
    tenth of a second, and for big fleets encoding them dict by dict was most of ``gs plan``'s time
    (200 vehicles, 880 frames: 15 s of a 44 s run). The message is built by the same helpers as
    every other (``entity``, ``sphere``, ...) with sentinel values where the slots go:
    ``NUM`` becomes a coordinate written to 0.1 mm (``%.4f``: these messages only draw),
    ``TIME`` (as ``t_ns``) a timestamp's ``sec`` and ``nsec`` (``%d``), ``LIST`` raw JSON text
    (``[LIST]``: the items of a list, comma-separated)."""

    NUM = 9.87654321e299
    TIME = 987654321_987654321
    LIST = "\x00list\x00"

    def __init__(self, message: dict):
        text = dumps(message).decode().replace("%", "%%")
        sec, nsec = (f'"{key}":{value}' for key, value in _stamp_of(self.TIME).items())
        self.text = (
            text.replace(repr(self.NUM), "%.4f")
            .replace(sec, '"sec":%d')
            .replace(nsec, '"nsec":%d')
            .replace(json.dumps(self.LIST), "%s")
        )

    def __mod__(self, values: object) -> str:  # a tuple of slot values, or one value
        return self.text % values


def _stamp_of(t_ns: int) -> dict:
    return {"sec": int(t_ns) // 1_000_000_000, "nsec": int(t_ns) % 1_000_000_000}


@dataclass
class McapScan:
    """Reads an MCAP file record by record, up to its end or to the first damaged record.

    Iterating yields ``(topic, message_encoding, log_time_ns, data)``. A chunk's messages are
    yielded only once the whole chunk has been read and its CRC checked. Afterwards
    ``complete`` tells whether the footer was reached, ``bytes_read`` where the intact part
    ends, and ``damage`` what stopped the scan.
    """

    path: Path
    bytes_total: int = 0
    bytes_read: int = 0
    complete: bool = False
    damage: str | None = None

    def __iter__(self):
        try:
            f = open(self.path, "rb")
        except FileNotFoundError:
            raise InputError(f"{self.path}: no such file") from None
        except IsADirectoryError:
            raise InputError(f"{self.path}: is a directory, not an MCAP file") from None
        except OSError as e:
            raise InputError(f"{self.path}: cannot read: {e.strerror or e}") from None
        with f:
            self.bytes_total = os.fstat(f.fileno()).st_size
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise InputError(f"{self.path}: not an MCAP file (it does not start with the MCAP magic bytes)")
            f.seek(0)
            channels: dict[int, Channel] = {}
            reader = StreamReader(f, emit_chunks=True, validate_crcs=True, record_size_limit=max(self.bytes_total, 1))
            records = reader.records
            while True:
                try:
                    record = next(records)
                    inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
                except StopIteration:
                    break
                except Exception as e:  # truncated or corrupt: anything can fail; stop at the damage
                    if f.tell() >= self.bytes_total or isinstance(e, RecordLengthLimitExceeded):
                        self.damage = (
                            f"cut off after byte {self.bytes_read} of {self.bytes_total} "
                            f"(it ends early, without a footer)"
                        )
                    else:
                        self.damage = (
                            f"damaged after byte {self.bytes_read} of {self.bytes_total} ({type(e).__name__}: {e})"
                        )
                    break
                self.bytes_read = f.tell()
                for r in inner:
                    if isinstance(r, Channel):
                        channels[r.id] = r
                    elif isinstance(r, Message) and r.channel_id in channels:
                        ch = channels[r.channel_id]
                        yield ch.topic, ch.message_encoding, r.log_time, r.data
                    elif isinstance(r, Footer):
                        self.complete = True
            if self.complete and self.damage is None:
                self.bytes_read = self.bytes_total

    def where(self) -> str:
        return "" if self.damage is None else f"; the file is {self.damage}"


def loads(path, topic: str, data: bytes):
    try:
        return json.loads(data)
    except ValueError as e:
        raise InputError(f"{path}: {topic}: message is not valid JSON ({e})") from None
