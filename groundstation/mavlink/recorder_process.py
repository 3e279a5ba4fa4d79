"""Flight recording off the flight's critical path: a writer thread and a recorder process.

``gs upload --record`` records every MAVLink frame, decoded positions and events while it streams
setpoints on deadlines. ``RecorderProcess`` runs the ``FlightRecorder`` (recording/flight_file.py) in a child
process fed in batches, and ``QueuedRecorder`` hands the flight's recording calls to a thread
that ships them between the I/O loop's deadlines, so neither the disk nor MCAP encoding ever
delays a setpoint (docs/performance.md, "Streaming"; docs/recording.md). ``Recorder`` is what the
flight code calls on any of them (``NullRecorder`` when nothing is recorded).

The live view (``--live HOST:PORT``, ``recording/live.py``) runs in the same child, fed by the
same batches: a Foxglove client never costs the flight's process anything but the shipping.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import IO, Any, Protocol

from groundstation import clock
from groundstation.errors import InputError


class Recorder(Protocol):
    """What the flight records: raw frames, decoded positions, WGS-84 fixes and events
    (``recording.FlightRecorder``'s methods; ``RecorderProcess``, ``QueuedRecorder`` and
    ``NullRecorder`` have the same)."""

    def mavlink(self, vehicle_id: str, direction: str, raw: bytes, t_ns: int) -> None: ...

    def position(
        self, vehicle_id: str, t_ns: int, position_enu_m: Any, velocity_enu_mps: Any = None, setpoint_enu_m: Any = None
    ) -> None: ...

    def fix(self, vehicle_id: str, t_ns: int, lat_deg: float, lon_deg: float, alt_m: float) -> None: ...

    def event(self, t_ns: int, kind: str, vehicle_id: str | None, message: str, **data: Any) -> None: ...


class QueuedRecorder:
    """Hands recording calls to a writer thread, so the I/O thread never waits for the file.

    (``FlightRecorder`` is thread-safe but flushes and fsyncs under its lock once a second; a
    setpoint deadline must not wait for a disk.) The writer also stays out of the I/O thread's
    way in Python's GIL: it works in short slices between the I/O loop's deadlines
    (``next_deadline()``), so a send group is never kept waiting for the interpreter while a
    chunk of MCAP is being built. ``close()`` drains everything queued.
    """

    #: Quiet time kept free before each deadline, and the most the writer does in one go.
    GUARD_S = 0.0015
    SLICE = 16

    def __init__(self, recorder: Recorder, next_deadline: Callable[[], float | None] | None = None):
        self._rec = recorder
        self._q: deque = deque()
        self._next_deadline = next_deadline or (lambda: None)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain_loop, name="recorder-queue", daemon=True)
        self._thread.start()

    def mavlink(self, vehicle_id, direction, raw, t_ns):
        self._q.append((self._rec.mavlink, (vehicle_id, direction, raw, t_ns), None))

    def position(self, vehicle_id, t_ns, position_enu_m, velocity_enu_mps=None, setpoint_enu_m=None):
        self._q.append((self._rec.position, (vehicle_id, t_ns, position_enu_m, velocity_enu_mps, setpoint_enu_m), None))

    def fix(self, vehicle_id, t_ns, lat_deg, lon_deg, alt_m):
        self._q.append((self._rec.fix, (vehicle_id, t_ns, lat_deg, lon_deg, alt_m), None))

    def event(self, t_ns, kind, vehicle_id, message, **data):
        self._q.append((self._rec.event, (t_ns, kind, vehicle_id, message), data))

    def _drain(self, polite: bool = True) -> None:
        q = self._q
        monotonic = time.monotonic
        while q:
            if polite:
                deadline = self._next_deadline()
                if deadline is not None:
                    wait = deadline - monotonic()
                    if 0.0 < wait < self.GUARD_S:
                        time.sleep(wait + 0.0005)  # let the I/O thread have the interpreter
            for _ in range(self.SLICE):
                if not q:
                    break
                fn, args, kwargs = q.popleft()
                try:
                    fn(*args, **kwargs) if kwargs else fn(*args)
                except Exception:  # noqa: BLE001 - a bad record must not stop the flight
                    pass

    def _drain_loop(self) -> None:
        while not self._stop.wait(0.02):
            self._drain()
        self._drain(polite=False)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._drain(polite=False)


class RecorderProcess:
    """A ``FlightRecorder`` running in a child process, with the same methods.

    The flight's own process only appends records to a list; a sender thread ships them every
    ``batch_s`` (20 ms) as one pickled batch down the child's stdin, and the child writes them
    with ``FlightRecorder`` (MCAP chunks, zstd, fsync once a second). Encoding MCAP costs about
    8 us per frame and 70 us per decoded position in Python; in the child it competes neither
    for the flight's interpreter lock nor for its deadlines (200 vehicles at 20 Hz: p99 send
    error 2 ms instead of 20 ms, docs/performance.md).

    The child ignores SIGINT and SIGTERM (Ctrl-C reaches the whole process group; the flight
    handles it and then closes the recording) and finishes the file when its stdin closes: after
    ``close()``, and also when the flight's process dies, even by ``kill -9``, so such a file
    then has its summary and footer too (minus the last batch in flight).
    """

    def __init__(self, path, plan, batch_s: float = 0.02, live: tuple[str, int] | None = None):
        """``path``: the flight MCAP to write (None: none, e.g. ``--live`` alone); ``live``:
        ``(host, port)`` of a live Foxglove view to serve from the child (``LiveServer``).
        ``InputError`` when either cannot be opened (the child's one-line reason)."""
        import pickle
        import subprocess

        self.path = None if path is None else str(path)
        self.live_url: str | None = None
        self._pickle = pickle
        env = dict(os.environ)
        root = str(__import__("pathlib").Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self._proc = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "from groundstation.mavlink.recorder_process import _recorder_child; _recorder_child()",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
        )
        assert self._proc.stdin is not None and self._proc.stdout is not None  # both are pipes
        self._stdin: IO[bytes] = self._proc.stdin
        self._send(("open", self.path, plan, live, clock.wall_ns()))
        answer = self._proc.stdout.readline().decode("utf-8", "replace").strip()
        if answer.split(" ")[0] != "ok":
            self._proc.wait(5)
            raise InputError(answer or f"{self.path}: the recorder process did not start")
        self.live_url = answer.partition(" ")[2] or None
        self._buf: deque = deque()
        self._stop = threading.Event()
        self._batch_s = float(batch_s)
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._ship_loop, name="recorder-ship", daemon=True)
        self._thread.start()

    def _send(self, obj) -> None:
        data = self._pickle.dumps(obj, protocol=self._pickle.HIGHEST_PROTOCOL)
        self._stdin.write(len(data).to_bytes(4, "little") + data)
        self._stdin.flush()

    def mavlink(self, vehicle_id, direction, raw, t_ns):
        if self.path is not None:  # only a file takes raw frames (the live view does not)
            self._buf.append((0, vehicle_id, direction, raw, t_ns))

    def position(self, vehicle_id, t_ns, position_enu_m, velocity_enu_mps=None, setpoint_enu_m=None):
        self._buf.append(
            (
                1,
                vehicle_id,
                t_ns,
                tuple(map(float, position_enu_m)),
                None if velocity_enu_mps is None else tuple(map(float, velocity_enu_mps)),
                None if setpoint_enu_m is None else tuple(map(float, setpoint_enu_m)),
            )
        )

    def fix(self, vehicle_id, t_ns, lat_deg, lon_deg, alt_m):
        self._buf.append((2, vehicle_id, t_ns, float(lat_deg), float(lon_deg), float(alt_m)))

    def event(self, t_ns, kind, vehicle_id, message, **data):
        self._buf.append((3, t_ns, kind, vehicle_id, message, data))

    def _ship(self) -> None:
        buf = self._buf
        items = [buf.popleft() for _ in range(len(buf))]
        if items:
            with self._lock:
                try:
                    self._send(("batch", items))
                except (BrokenPipeError, OSError, ValueError):
                    pass  # the child is gone: nothing more can be recorded

    def _ship_loop(self) -> None:
        while not self._stop.wait(self._batch_s):
            self._ship()

    def cpu_s(self) -> float:
        """User + system CPU seconds the child has used so far (Linux /proc; 0 elsewhere)."""
        try:
            fields = open(f"/proc/{self._proc.pid}/stat").read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            return 0.0

    def close(self) -> None:
        """Ship what is left, let the child finish the file, wait for it. Safe to call twice."""
        if self._stdin.closed:
            return
        self._stop.set()
        self._thread.join(5.0)
        self._ship()
        try:
            self._stdin.close()
        except OSError:
            pass
        try:
            self._proc.wait(30)
        except Exception:  # noqa: BLE001 - never hang the exit on the recorder
            self._proc.kill()

    def __enter__(self) -> RecorderProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _recorder_child() -> None:
    """The child of ``RecorderProcess``: length-prefixed pickles on stdin -> ``FlightRecorder``
    and/or ``LiveServer``."""
    import pickle

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from groundstation.errors import GroundstationError
    from groundstation.recording import FlightRecorder

    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer

    def read():
        head = stdin.read(4)
        if len(head) < 4:
            return None
        data = stdin.read(int.from_bytes(head, "little"))
        return pickle.loads(data) if data else None

    first = read()
    path, plan, live, start_ns = first[1:5]  # start_ns: the parent's clock, for the file and the live view
    sinks: list[Any] = []
    try:
        if live is not None:  # first: a live address that cannot be served leaves no file behind
            from groundstation.recording.live import LiveServer

            sinks.append(LiveServer(live[0], live[1], plan, start_ns=start_ns))
        if path is not None:
            sinks.append(FlightRecorder(path, plan, start_ns=start_ns))
    except (GroundstationError, OSError) as e:
        for sink in sinks:
            sink.close()
        stdout.write(f"{e}\n".encode())
        stdout.flush()
        return
    url = getattr(sinks[0], "url", "") if live is not None else ""
    stdout.write(f"ok {url}".strip().encode() + b"\n")
    stdout.flush()
    calls = [(s.mavlink, s.position, s.fix, s.event) for s in sinks]
    try:
        while True:
            try:
                msg = read()
            except (EOFError, pickle.UnpicklingError, ValueError):
                break
            if msg is None:
                break
            for item in msg[1]:
                for call in calls:
                    try:
                        if item[0] == 3:
                            call[3](item[1], item[2], item[3], item[4], **item[5])
                        else:
                            call[item[0]](*item[1:])
                    except Exception:  # noqa: BLE001 - one bad record must not lose the rest
                        pass
    finally:
        for sink in sinks:
            sink.close()


class NullRecorder:
    """Records nothing (a flight without ``--record``)."""

    def mavlink(self, *a: Any, **k: Any) -> None:
        pass

    def position(self, *a: Any, **k: Any) -> None:
        pass

    def fix(self, *a: Any, **k: Any) -> None:
        pass

    def event(self, *a: Any, **k: Any) -> None:
        pass
