"""MAVLink connections: sockets, framing, signing, and the one I/O thread that serves a whole fleet.

``Link`` is one MAVLink connection (UDP in, UDP out, or TCP client), non-blocking. Several
vehicles may share one link (a router or a multi-vehicle SITL on one port): they are told apart
by system id, and each one's frames go to the address its own frames came from.

``LinkLoop`` is a single thread for every link of a flight: it waits in one ``epoll`` for all
sockets and for the next deadline of its periodic jobs (GCS heartbeat, setpoint streaming,
watchdog). Deadlines are absolute, ``t_k = t_0 + k * period``, so nothing drifts; a job that
falls a whole period or more behind runs once, for the latest grid point that has passed, and
counts the ones it skipped (``missed``) rather than bursting to catch up.

Signing (MAVLink 2, https://mavlink.io/en/guide/message_signing.html): with a key, everything
sent is signed (SHA-256, 48-bit timestamp in 10 us units since 2015-01-01, per-link link id) and
everything received must carry a valid signature; unsigned or wrongly signed frames are dropped
and counted (``Link.rejected``). A key file holds 32 raw bytes, or 64 hex digits, or a
passphrase whose SHA-256 is the key (MAVProxy's ``signing setup`` convention).

What a link refuses before anything reads a frame (garbage, truncated frames, bad CRC, unknown
message ids, bad signatures, a second sender of a known system id) is ``frame_filter``'s: each
``Link`` counts it in ``Link.rejects`` by reason, and the read path hands on only what passed.
"""

from __future__ import annotations

import heapq
import os
import selectors
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from groundstation import clock
from groundstation.endpoints import Endpoint, parse_url  # noqa: E402,F401 (parse_url: re-exported)
from groundstation.errors import InputError  # noqa: E402
from groundstation.mavlink import frame_filter as ff
from groundstation.wire import mavlink2  # noqa: E402

#: Our own identity on every link: a GCS (MAV_COMP_ID_MISSIONPLANNER).
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink2.MAV_COMP_ID_MISSIONPLANNER
#: Signing timestamps count 10 us units since 2015-01-01T00:00:00Z.
SIGNING_EPOCH_S = 1420070400


def signing_timestamp(now_s: float | None = None) -> int:
    """The current MAVLink signing timestamp (10 us units since 2015-01-01)."""
    return int(((clock.wall_s() if now_s is None else now_s) - SIGNING_EPOCH_S) * 100_000)


@dataclass
class LinkStats:
    rx_frames: int = 0
    rx_bad: int = 0
    rx_rejected_signature: int = 0
    tx_frames: int = 0
    tx_no_peer: int = 0
    tx_errors: int = 0


class Link:
    """One MAVLink connection: a non-blocking socket, a parser and a packer (``self.mav``).

    ``read()`` drains the socket and returns ``(message, raw_frame_bytes)`` pairs; ``send(msg,
    system_id)`` packs (and signs) a message and sends it to that system's address, returning the
    exact bytes sent (for the recording) or ``None`` if there is nowhere to send it yet (a UDP-in
    link learns its peer from the first frame it receives). ``rejects``: a flight-wide
    ``RxRejects`` that counts what this link refuses as well (``self.rejects`` counts this link's).
    """

    def __init__(
        self,
        url: str,
        signing_key: bytes | None = None,
        link_id: int = 0,
        connect_timeout_s: float = 2.0,
        rejects: ff.RxRejects | None = None,
    ):
        self.url = url
        self.endpoint = parse_url(url)
        self.stats = LinkStats()
        self.rejects = ff.RxRejects(parent=rejects)
        self.datagrams = self.endpoint.scheme != "tcp"  # each read is whole frames (MAVLink over UDP)
        self.closed = False
        self.mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self.mav.robust_parsing = True
        self.signed = signing_key is not None
        if signing_key is not None:
            if len(signing_key) != 32:
                raise InputError("signing key must be 32 bytes")
            s = self.mav.signing
            s.secret_key = bytes(signing_key)
            s.link_id = int(link_id) & 0xFF
            s.sign_outgoing = True
            s.timestamp = signing_timestamp()
            s.allow_unsigned_callback = None  # unsigned frames are rejected
            # the signature before the timestamp (frame_filter.verify_signature)
            self.mav.check_signature = lambda buf, sysid, compid: ff.verify_signature(self.mav, buf, sysid, compid)
        self._peers = ff.PeerTable()  # system id -> the address its frames come from (pinned)
        self._default_peer: tuple | None = None
        self._outbuf = bytearray()  # TCP bytes the kernel did not take yet
        self._connect_timeout_s = connect_timeout_s
        self.sock = self._open()

    # --- sockets ----------------------------------------------------------------------------
    def _open(self) -> socket.socket:
        ep = self.endpoint
        try:
            if ep.scheme == "tcp":
                s = socket.create_connection((ep.host, ep.port), timeout=self._connect_timeout_s)
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._default_peer = (ep.host, ep.port)
            else:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                if ep.scheme == "udpin":
                    # no SO_REUSEADDR: on Linux it would let two ground stations share the port and
                    # silently split the vehicle's datagrams; "address in use" is the right answer
                    s.bind((ep.host, ep.port))
                else:
                    s.bind(("0.0.0.0", 0))
                    self._default_peer = (ep.host, ep.port)
        except OSError as e:
            raise ConnectionError(f"{self.url}: {e.strerror or e}") from None
        s.setblocking(False)
        return s

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.sock.close()
            except OSError:
                pass

    # --- receiving --------------------------------------------------------------------------
    def read(self, max_reads: int = 64) -> list[tuple[object, bytes]]:
        """Everything that has arrived, parsed: ``[(message, raw_frame), ...]``, bad frames dropped."""
        out: list[tuple[object, bytes]] = []
        if self.closed:
            return out
        tcp = self.endpoint.scheme == "tcp"
        for _ in range(max_reads):
            try:
                if tcp:
                    data = self.sock.recv(65536)
                    addr = self._default_peer
                    if not data:
                        self.close()  # the vehicle closed the connection
                        break
                else:
                    data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                if tcp:
                    self.close()
                break  # e.g. ICMP port unreachable reported on a UDP-out socket
            self._parse(data, addr, out)
        return out

    def _parse(self, data: bytes, addr, out: list) -> None:
        """Parse one read (a UDP datagram or a piece of the TCP stream) into ``out``; what
        ``frame_filter`` refuses is counted in ``self.rejects`` and left out."""
        mav = self.mav
        rejects = self.rejects
        try:
            msgs = mav.parse_buffer(data) or ()
        except Exception:  # noqa: BLE001 - robust parsing returns BAD_DATA; nothing may stop the I/O thread
            rejects.count("malformed")
            self.stats.rx_bad += 1
            ff.drop_partial(mav)
            return
        for m in msgs:
            if m.get_msgId() == mavlink2.MAVLINK_MSG_ID_BAD_DATA:
                reason = ff.classify_bad_data(str(getattr(m, "reason", "")))
                rejects.count(reason)
                if reason == "bad_signature":
                    self.stats.rx_rejected_signature += 1
                else:
                    self.stats.rx_bad += 1
                continue
            if ff.is_unknown_message(m):
                rejects.count("unknown_message", msg_id=ff.unknown_id(m))
                continue
            if not self._peers.admit(m.get_srcSystem(), addr):
                rejects.count("second_sender")
                continue
            self.stats.rx_frames += 1
            self._default_peer = self._default_peer if self.endpoint.scheme != "udpin" else addr
            out.append((m, bytes(m.get_msgbuf())))
        if self.datagrams and ff.drop_partial(mav):
            rejects.count("truncated")

    @property
    def rejected(self) -> int:
        """Frames dropped for a missing or wrong signature."""
        return self.stats.rx_rejected_signature

    # --- sending ----------------------------------------------------------------------------
    def pack(self, msg) -> bytes:
        """Pack (and sign) ``msg`` with this link's sequence numbers and key."""
        if self.signed:
            s = self.mav.signing
            now = signing_timestamp()
            if now > s.timestamp:
                s.timestamp = now
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, msg, system_id: int | None = None) -> bytes | None:
        """Pack and send ``msg`` to ``system_id``'s address; the bytes sent, or None if not sent."""
        buf = self.pack(msg)
        return buf if self.send_bytes(buf, system_id) else None

    def send_bytes(self, buf: bytes, system_id: int | None = None) -> bool:
        if self.closed:
            self.stats.tx_errors += 1
            return False
        addr = self._peers.get(system_id, self._default_peer) if system_id is not None else self._default_peer
        if addr is None:
            self.stats.tx_no_peer += 1
            return False
        try:
            if self.endpoint.scheme == "tcp":
                self._tcp_send(buf)
            else:
                self.sock.sendto(buf, addr)
        except (BlockingIOError, InterruptedError):
            self.stats.tx_errors += 1
            return False
        except OSError:
            self.stats.tx_errors += 1
            if self.endpoint.scheme == "tcp":
                self.close()
            return False
        self.stats.tx_frames += 1
        return True

    def _tcp_send(self, buf: bytes) -> None:
        if self._outbuf:
            self._outbuf += buf
            self.flush()
            return
        try:
            n = self.sock.send(buf)
        except BlockingIOError:
            n = 0
        if n < len(buf):
            self._outbuf += buf[n:]

    def flush(self) -> None:
        """Push out TCP bytes the kernel could not take earlier (non-blocking)."""
        while self._outbuf and not self.closed:
            try:
                n = self.sock.send(self._outbuf)
            except (BlockingIOError, InterruptedError):
                return
            del self._outbuf[:n]

    def knows(self, system_id: int) -> bool:
        return system_id in self._peers

    def __repr__(self) -> str:
        return f"<Link {self.endpoint}>"


# =============================================================================================
# The I/O thread
# =============================================================================================


@dataclass(order=True)
class _Job:
    deadline: float
    seq: int
    period_s: float = field(compare=False)
    fn: Callable[[float], None] = field(compare=False)
    name: str = field(compare=False, default="")
    missed: int = field(compare=False, default=0)
    runs: int = field(compare=False, default=0)
    cancelled: bool = field(compare=False, default=False)


class LinkLoop:
    """One thread serving every link: receive and dispatch, run periodic jobs at absolute deadlines.

    ``on_frames(link, [(message, raw), ...], t_ns)`` is called in the loop thread for every batch
    that arrives (``t_ns``: ``clock.wall_ns()`` at receipt). ``every(period_s, fn)`` runs
    ``fn(deadline)`` at ``t_0 + k * period_s`` (monotonic seconds); ``call_soon(fn)`` runs ``fn()``
    in the loop thread as soon as possible (the thread-safe way for other threads to send);
    ``at_exit(fn)`` runs ``fn()`` in the loop thread as it stops (before ``stop()`` returns).
    Exceptions in callbacks stop the loop and are re-raised by ``check()``.
    """

    def __init__(self, links: list[Link], on_frames: Callable[[Link, list, int], object], realtime: bool = False):
        self.links = list(links)
        self.realtime = realtime
        self.realtime_error: str | None = None
        self.on_frames = on_frames
        self._sel = selectors.DefaultSelector()  # epoll: the cost of a wake-up is what is ready
        for link in self.links:
            self._sel.register(link.sock, selectors.EVENT_READ, link)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        self._jobs: list[_Job] = []
        self._seq = 0
        self._soon: deque[Callable[[], None]] = deque()
        self._at_exit: list[Callable[[], None]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.ident: int | None = None

    # --- scheduling (any thread) ------------------------------------------------------------
    def every(self, period_s: float, fn: Callable[[float], None], start_s: float | None = None, name: str = "") -> _Job:
        """Run ``fn(deadline)`` at ``start_s + k * period_s`` (default: from now)."""
        job = _Job(time.monotonic() if start_s is None else float(start_s), 0, float(period_s), fn, name)

        def add():
            self._seq += 1
            job.seq = self._seq
            heapq.heappush(self._jobs, job)

        self.call_soon(add)
        return job

    def next_deadline(self) -> float | None:
        """The earliest job deadline (monotonic s), or None; safe to read from any thread."""
        try:
            return self._jobs[0].deadline if self._jobs else None
        except IndexError:  # emptied by the loop thread in between
            return None

    def call_soon(self, fn: Callable[[], None]) -> None:
        self._soon.append(fn)
        if threading.get_ident() != self.ident:
            try:
                self._wake_w.send(b"\0")
            except (BlockingIOError, OSError):
                pass

    def at_exit(self, fn: Callable[[], None]) -> None:
        self._at_exit.append(fn)

    def call_and_wait(self, fn: Callable[[], object], timeout_s: float = 5.0):
        """Run ``fn()`` in the loop thread and return its result."""
        if threading.get_ident() == self.ident:
            return fn()
        done = threading.Event()
        box: list = []

        def run():
            try:
                box.append((True, fn()))
            except BaseException as e:  # noqa: BLE001 - handed back to the caller
                box.append((False, e))
            done.set()

        self.call_soon(run)
        if not done.wait(timeout_s):
            self.check()
            raise TimeoutError("the link thread did not answer")
        ok, value = box[0]
        if not ok:
            raise value
        return value

    # --- running ----------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="mavlink-io", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        try:
            self._wake_w.send(b"\0")
        except OSError:
            pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self._sel.close()
        self._wake_r.close()
        self._wake_w.close()

    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and not self._stop.is_set()

    def check(self) -> None:
        """Re-raise an exception that stopped the loop thread."""
        if self.error is not None:
            raise self.error

    #: How long the loop naps after handling input, so that datagrams arriving from a big fleet
    #: are read in batches rather than one wake-up each (never past a deadline).
    COALESCE_S = 0.002

    def _run(self) -> None:
        self.ident = threading.get_ident()
        if self.realtime:
            self._go_realtime()
        sleep, monotonic = time.sleep, time.monotonic
        try:
            while not self._stop.is_set():
                self._run_due()
                while self._soon:
                    self._soon.popleft()()
                wait = self._jobs[0].deadline - monotonic() if self._jobs else 0.5
                if 0.0 < wait <= 0.0015:
                    sleep(wait)  # the last stretch: nanosleep is precise, epoll counts milliseconds
                    continue
                # epoll rounds its timeout up to whole milliseconds: wake early, finish with sleep()
                events = self._sel.select(max(0.0, min(wait - 0.0012, 0.5)))
                self._run_due()  # a deadline first: sending on time beats reading early
                handled = False
                for key, _ in events:
                    link = key.data
                    if link is None:
                        try:
                            while self._wake_r.recv(4096):
                                pass
                        except (BlockingIOError, OSError):
                            pass
                        continue
                    frames = link.read()
                    if link.closed:
                        self._unregister(link)
                    if frames:
                        handled = True
                        self.on_frames(link, frames, clock.wall_ns())
                    self._run_due()
                for link in self.links:
                    if link._outbuf:
                        link.flush()
                if handled and self._jobs and self._jobs[0].deadline - monotonic() > 2 * self.COALESCE_S:
                    sleep(self.COALESCE_S)
        except BaseException as e:  # noqa: BLE001 - surfaced by check() in the flight thread
            self.error = e
        for fn in self._at_exit:
            try:
                fn()
            except Exception as e:  # noqa: BLE001 - surfaced by check(), the others still run
                self.error = self.error or e

    def _go_realtime(self) -> None:
        """Give this thread (only) a real-time priority, SCHED_RR 10 (Linux; needs CAP_SYS_NICE).

        On a loaded machine the scheduler may leave a normal thread off the CPU for tens of
        milliseconds, longer than a 20 Hz period; a real-time thread runs as soon as its deadline
        is due. It sleeps in epoll between deadlines, so it cannot starve the machine.
        """
        try:
            os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(10))
        except (AttributeError, PermissionError, OSError) as e:
            self.realtime_error = f"{type(e).__name__}: {e}"

    def _unregister(self, link: Link) -> None:
        try:
            self._sel.unregister(link.sock)
        except (KeyError, ValueError, OSError):
            pass

    def _run_due(self) -> None:
        jobs = self._jobs
        while jobs:
            now = time.monotonic()
            job = jobs[0]
            if job.deadline > now:
                return
            heapq.heappop(jobs)
            if job.cancelled:
                continue
            late = int((now - job.deadline) // job.period_s)
            if late > 0:  # a whole period or more behind: run for the latest grid point instead
                job.missed += late
                job.deadline += late * job.period_s
            job.fn(job.deadline)
            job.runs += 1
            job.deadline += job.period_s
            heapq.heappush(jobs, job)
