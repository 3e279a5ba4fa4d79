"""The simulator's sockets, shaped like the real SITLs' (DESIGN.md, loopback simulator ports).

- ``UdpLink`` (PX4 SITL): it sends every datagram to 127.0.0.1:(14540+i) whether or not
  anybody listens there, so a ground station reaches it with ``udpin:127.0.0.1:14540+i`` and
  answers to the port the datagrams come from (PX4 uses 14580+i; the sim an ephemeral port,
  since 14580+i is vehicle i+40's ground-station port). Messages leaving in one physics tick
  share a datagram (as PX4's UDP batching does), up to ``MAX_DATAGRAM`` bytes.
- ``TcpServerLink`` (ArduPilot SITL): listens on 127.0.0.1:(5760+10 i); every accepted client
  gets every message. ``on_first_client`` fires at the first connection (ArduPilot SITL's
  SERIAL0 holds its boot until then). A client that does not read fills its buffer and then
  loses messages (ArduPilot drops what does not fit in the port's tx space) rather than
  stalling the fleet.

Sockets are non-blocking and registered with the fleet's selector; ``on_readable`` returns the
received chunks with the MAVLink parser of the connection they belong to. Which link a vehicle
gets (and on which port) is its dialect's choice (``px4.Px4.open_link``,
``ardupilot.ArduCopter.open_link``).
"""

from __future__ import annotations

import selectors
import socket
from collections.abc import Callable
from typing import Any, Protocol

MAX_DATAGRAM = 1400
TCP_TX_LIMIT = 256 * 1024

#: a new MAVLink parser (pymavlink ``MAVLink``) for each connection
ParserFactory = Callable[[], Any]


class Link(Protocol):
    """What the fleet does with a vehicle's sockets."""

    owner: Any  # the vehicle it belongs to (set by the fleet)
    dirty: bool  # bytes queued since the last flush

    def attach(self, sel: selectors.BaseSelector) -> None: ...
    def has_peer(self) -> bool: ...
    def queue(self, buf: bytes) -> None: ...
    def flush(self) -> None: ...
    def on_readable(self, sock: socket.socket, sel: selectors.BaseSelector) -> list[tuple[Any, bytes]]: ...
    def close(self, sel: selectors.BaseSelector | None = None) -> None: ...


class UdpLink:
    #: each read is one datagram: the faults may duplicate or reorder it (``faults.LinkFaults``)
    DATAGRAMS = True

    def __init__(self, host: str, local_port: int, remote_port: int, parser_factory: ParserFactory):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        try:
            self.sock.bind((host, local_port))
        except OSError:  # the port is taken: any port will do for a udpin peer
            self.sock.bind((host, 0))
        self.remote = (host, remote_port)
        self.parser = parser_factory()
        self._out = bytearray()
        self.dirty = False
        self.owner: Any = None

    def attach(self, sel: selectors.BaseSelector) -> None:
        sel.register(self.sock, selectors.EVENT_READ, (self, self.sock))

    def has_peer(self) -> bool:
        return True

    def queue(self, buf: bytes) -> None:
        if len(self._out) + len(buf) > MAX_DATAGRAM:
            self.flush()
        self._out += buf
        self.dirty = True

    def flush(self) -> None:
        if self._out:
            try:
                self.sock.sendto(self._out, self.remote)
            except OSError:
                pass  # nobody listening (ICMP refused) or buffer full: UDP loses it, like the real link
            self._out = bytearray()
        self.dirty = False

    def on_readable(self, sock: socket.socket, sel: selectors.BaseSelector) -> list[tuple[Any, bytes]]:
        chunks: list[tuple[Any, bytes]] = []
        for _ in range(256):
            try:
                data, _addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            chunks.append((self.parser, data))
        return chunks

    def close(self, sel: selectors.BaseSelector | None = None) -> None:
        if sel is not None:
            try:
                sel.unregister(self.sock)
            except (KeyError, ValueError):
                pass
        self.sock.close()


class _TcpClient:
    __slots__ = ("sock", "parser", "out")

    def __init__(self, sock: socket.socket, parser: Any):
        self.sock = sock
        self.parser = parser
        self.out = bytearray()


class TcpServerLink:
    #: a byte stream: TCP neither duplicates nor reorders what it carries
    DATAGRAMS = False

    def __init__(self, host: str, port: int, parser_factory: ParserFactory):
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((host, port))
        self.listener.listen(8)
        self.listener.setblocking(False)
        self.port = port
        self._parser_factory = parser_factory
        self._sel: selectors.BaseSelector | None = None
        self.clients: dict[socket.socket, _TcpClient] = {}
        self.dirty = False
        self.owner: Any = None
        self.on_first_client: Callable[[], None] | None = None  # called once, at the first accept

    def attach(self, sel: selectors.BaseSelector) -> None:
        self._sel = sel
        sel.register(self.listener, selectors.EVENT_READ, (self, self.listener))

    def has_peer(self) -> bool:
        return bool(self.clients)

    def queue(self, buf: bytes) -> None:
        for c in self.clients.values():
            if len(c.out) + len(buf) <= TCP_TX_LIMIT:
                c.out += buf
        self.dirty = True

    def flush(self) -> None:
        for c in list(self.clients.values()):
            if c.out:
                try:
                    n = c.sock.send(c.out)
                except (BlockingIOError, InterruptedError):
                    n = 0
                except OSError:
                    self._drop(c)
                    continue
                del c.out[:n]
        self.dirty = False

    def on_readable(self, sock: socket.socket, sel: selectors.BaseSelector) -> list[tuple[Any, bytes]]:
        if sock is self.listener:
            while True:
                try:
                    conn, _addr = self.listener.accept()
                except OSError:  # BlockingIOError when the backlog is empty
                    break
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self.clients[conn] = _TcpClient(conn, self._parser_factory())
                sel.register(conn, selectors.EVENT_READ, (self, conn))
                if self.on_first_client is not None:
                    first, self.on_first_client = self.on_first_client, None
                    first()
            return []
        c = self.clients.get(sock)
        if c is None:
            return []
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data = b""
        if not data:
            self._drop(c)
            return []
        return [(c.parser, data)]

    def _drop(self, c: _TcpClient) -> None:
        self.clients.pop(c.sock, None)
        if self._sel is not None:
            try:
                self._sel.unregister(c.sock)
            except (KeyError, ValueError):
                pass
        c.sock.close()

    def close(self, sel: selectors.BaseSelector | None = None) -> None:
        for c in list(self.clients.values()):
            self._drop(c)
        if self._sel is not None:
            try:
                self._sel.unregister(self.listener)
            except (KeyError, ValueError):
                pass
        self.listener.close()
