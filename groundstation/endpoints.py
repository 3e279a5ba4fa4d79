"""MAVLink connection URLs: the one grammar ``gs upload``, ``gs sim`` and mission files accept.

``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send to), ``tcp:HOST:PORT`` (connect to);
MAVSDK's spellings (``udpin://0.0.0.0:14540``, ``udp://:14540``, ``tcpout://host:port``) and
pymavlink's ``udp:`` (= ``udpin:``) and ``udpbcast:`` are accepted too. Pure parsing, no
sockets: the mission loader checks a vehicle's ``connection`` with it, the MAVLink edge opens it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from groundstation.errors import InputError

#: A host name, an IPv4 address or an IPv6 address (written in brackets in the URL).
_HOST = re.compile(r"[A-Za-z0-9][A-Za-z0-9.-]*|[0-9A-Fa-f:.]*:[0-9A-Fa-f:.]*")


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection URL: ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``.

    MAVSDK spellings (``udpin://0.0.0.0:14540``, ``udp://:14540``, ``tcp://host:port``) and
    pymavlink's ``udp:`` (= ``udpin:``) are accepted too.
    """

    scheme: str  # "udpin" | "udpout" | "tcp"
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"

    def mavsdk_url(self) -> str:
        """The same endpoint as a MAVSDK connection URL."""
        host = self.host or "0.0.0.0"
        if self.scheme == "udpin":
            return f"udpin://{host}:{self.port}"
        if self.scheme == "udpout":
            return f"udpout://{host}:{self.port}"
        return f"tcpout://{host}:{self.port}"


def parse_url(url: str) -> Endpoint:
    """Parse a connection URL (see ``Endpoint``); raises ``InputError`` naming the URL."""
    text = url.strip()
    given, sep, rest = text.partition(":")
    if not sep:
        raise InputError(f"connection {url!r}: expected SCHEME:HOST:PORT, e.g. udpin:127.0.0.1:14540")
    rest = rest[2:] if rest.startswith("//") else rest
    scheme = {
        "udp": "udpin",
        "udpin": "udpin",
        "udpout": "udpout",
        "udpbcast": "udpout",
        "tcp": "tcp",
        "tcpout": "tcp",
    }.get(given.lower())
    host, sep, port = rest.rpartition(":")
    if scheme is None or not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"connection {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
    host = host.strip("[]") or ("0.0.0.0" if scheme == "udpin" else "127.0.0.1")
    if not _HOST.fullmatch(host):
        raise InputError(f"connection {url!r}: {host!r} is not a host name or IP address")
    return Endpoint(scheme, host, int(port))
