"""Flight recordings: ``FlightRecorder`` writes one crash-safely, ``read_flight`` reads one back,
also when it was cut off (docs/recording.md, "Flight recording").

A recording holds the plan it flew (the plan file's topics at the start time), every MAVLink frame
on ``/mavlink/<id>/rx|tx`` (raw bytes, encoding ``mavlink2``), decoded vehicle states on
``/vehicles/<id>/...`` and ``/vehicles/scene``, and the ground station's events on ``/events`` and
``/events/log``. Chunks are closed and fsync'ed at least once per ``flush_interval_s``, so after a
crash or ``kill -9`` ``read_flight`` still reads everything up to the last flush.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation import clock
from groundstation.errors import InputError
from groundstation.recording.foxglove import (
    event_message,
    location_fix,
    log_message,
    pose_in_frame,
    vehicle_entity,
    vehicle_state,
)
from groundstation.recording.mcap_io import McapOut, McapScan, loads
from groundstation.recording.plan_file import plan_from_messages, write_plan_topics
from groundstation.recording.schemas import EVENT_KINDS
from groundstation.trajectory import Plan

#: Message encoding of the raw MAVLink channels (``/mavlink/<id>/rx|tx``): the frames' bytes, no schema.
MAVLINK_ENCODING = "mavlink2"


class FlightRecorder:
    """Records a flight to MCAP, crash-safely: chunks are closed and fsync'ed every
    ``flush_interval_s`` by a background thread (and whenever a chunk reaches ``chunk_size``
    bytes), so a crash or ``kill -9`` loses at most the last interval.

    All methods are thread-safe (one lock). Times ``t_ns`` are integers in nanoseconds on the
    same clock as ``start_ns`` (default: ``clock.wall_ns()`` at construction). Writes after
    ``close()`` are ignored, so a late frame during shutdown cannot fail a flight.

    Topics (docs/recording.md): ``/recording``; the plan topics; ``/mavlink/<id>/rx|tx`` raw
    frames (encoding ``mavlink2``); ``/vehicles/<id>/pose`` (foxglove.PoseInFrame),
    ``/vehicles/<id>/state`` (position, velocity, setpoint), ``/vehicles/<id>/fix``
    (foxglove.LocationFix), ``/vehicles/scene`` (foxglove.SceneUpdate); ``/events`` and
    ``/events/log`` (foxglove.Log, for Foxglove's Log panel).
    """

    def __init__(
        self,
        path,
        plan: Plan | None = None,
        chunk_size: int = 256 * 1024,
        flush_interval_s: float = 1.0,
        start_ns: int | None = None,
    ):
        self.path = Path(path)
        self.start_ns = clock.wall_ns() if start_ns is None else int(start_ns)
        self._lock = threading.Lock()
        self._closed = False
        self._dirty = False
        self._index = {v: i for i, v in enumerate(plan.ids)} if plan is not None else {}
        self._radius_m = float(plan.mission.radius_m) if plan is not None else 0.5
        try:
            self._file = open(self.path, "wb")
        except OSError as e:
            raise InputError(f"{self.path}: cannot write the flight recording: {e.strerror or e}") from None
        self._out = McapOut(self._file, chunk_size=chunk_size)
        self._out.json(
            "/recording",
            "groundstation.recording",
            {"format": "groundstation.flight.v1", "start_ns": self.start_ns},
            self.start_ns,
        )
        if plan is not None:
            write_plan_topics(self._out, plan, self.start_ns)
        self._sync()
        self._stop = threading.Event()
        self._flusher = threading.Thread(
            target=self._flush_loop, args=(float(flush_interval_s),), name="flight-recorder-flush", daemon=True
        )
        self._flusher.start()

    # -- writing ---------------------------------------------------------------------------------

    def mavlink(self, vehicle_id: str, direction: str, raw: bytes, t_ns: int) -> None:
        """One raw MAVLink frame received from (``"rx"``) or sent to (``"tx"``) a vehicle."""
        if direction not in ("rx", "tx"):
            raise ValueError(f"direction must be 'rx' or 'tx', got {direction!r}")
        with self._lock:
            if self._closed:
                return
            self._out.raw(
                f"/mavlink/{vehicle_id}/{direction}",
                MAVLINK_ENCODING,
                raw,
                t_ns,
                {"vehicle_id": str(vehicle_id), "direction": direction},
            )
            self._dirty = True

    def position(self, vehicle_id: str, t_ns: int, position_enu_m, velocity_enu_mps=None, setpoint_enu_m=None) -> None:
        """A decoded vehicle position (local ENU), optionally its velocity and current setpoint."""
        p = [float(x) for x in position_enu_m]
        v = None if velocity_enu_mps is None else [float(x) for x in velocity_enu_mps]
        sp = None if setpoint_enu_m is None else [float(x) for x in setpoint_enu_m]
        with self._lock:
            if self._closed:
                return
            i = self._index.setdefault(vehicle_id, len(self._index))  # colour of vehicle i
            ent = vehicle_entity(vehicle_id, i, t_ns, p, sp, self._radius_m)
            scene = {"deletions": [], "entities": [ent]}
            self._out.json(f"/vehicles/{vehicle_id}/pose", "foxglove.PoseInFrame", pose_in_frame(t_ns, p), t_ns)
            state = vehicle_state(vehicle_id, p, v, sp)
            self._out.json(f"/vehicles/{vehicle_id}/state", "groundstation.vehicle_state", state, t_ns)
            self._out.json("/vehicles/scene", "foxglove.SceneUpdate", scene, t_ns)
            self._dirty = True

    def fix(self, vehicle_id: str, t_ns: int, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """A geodetic (WGS-84) position of a vehicle, as ``foxglove.LocationFix``."""
        msg = location_fix(vehicle_id, t_ns, lat_deg, lon_deg, alt_m)
        with self._lock:
            if self._closed:
                return
            self._out.json(f"/vehicles/{vehicle_id}/fix", "foxglove.LocationFix", msg, t_ns)
            self._dirty = True

    def event(self, t_ns: int, kind: str, vehicle_id: str | None, message: str, **data) -> None:
        """A ground-station event; ``kind`` is one of ``EVENT_KINDS``."""
        if kind not in EVENT_KINDS:
            raise ValueError(f"event kind must be one of {', '.join(EVENT_KINDS)}; got {kind!r}")
        with self._lock:
            if self._closed:
                return
            self._out.json("/events", "groundstation.event", event_message(kind, vehicle_id, message, data), t_ns)
            self._out.json("/events/log", "foxglove.Log", log_message(t_ns, kind, vehicle_id, message), t_ns)
            self._dirty = True

    # -- flushing and closing ---------------------------------------------------------------------

    def _sync(self) -> None:
        """Close the open chunk, write it out and fsync (caller holds the lock or is __init__)."""
        self._out.writer.flush()
        os.fsync(self._file.fileno())
        self._dirty = False

    def flush(self) -> None:
        """Make everything recorded so far durable now."""
        with self._lock:
            if not self._closed and self._dirty:
                self._sync()

    def _flush_loop(self, interval_s: float) -> None:
        deadline = time.monotonic() + interval_s
        while not self._stop.wait(max(0.0, deadline - time.monotonic())):
            deadline += interval_s  # a fixed cadence: a slow fsync does not stretch the period
            self.flush()

    def close(self) -> None:
        """Write the summary and footer and close the file. Safe to call twice."""
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._out.writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class VehicleTrack:
    """One vehicle's recorded states; ``t_s`` is seconds since the flight's ``start_ns``.
    Velocities and setpoints that were not recorded are NaN."""

    vehicle_id: str
    t_ns: np.ndarray  # (n,) int64
    t_s: np.ndarray  # (n,)
    position_m: np.ndarray  # (n, 3) ENU
    velocity_mps: np.ndarray  # (n, 3)
    setpoint_m: np.ndarray  # (n, 3)
    fix_t_s: np.ndarray  # (m,)
    fix_lat_lon_alt: np.ndarray  # (m, 3) degrees, degrees, metres


@dataclass
class FlightEvent:
    t_ns: int
    kind: str
    vehicle_id: str | None
    message: str
    data: dict = field(default_factory=dict)


@dataclass
class Flight:
    """What ``read_flight`` recovered from a recording.

    ``recovered`` is True when the file did not end cleanly (no footer: the recorder was killed
    or crashed, or the file is damaged) and was read up to the damage; ``bytes_read`` of
    ``bytes_total`` bytes were intact, and ``damage`` says what stopped the reading.
    ``mavlink[vehicle_id][direction]`` lists ``(t_ns, frame_bytes)`` in recorded order;
    ``message_counts`` counts messages per topic.
    """

    path: str
    plan: Plan | None
    start_ns: int | None
    vehicles: dict[str, VehicleTrack]
    mavlink: dict[str, dict[str, list[tuple[int, bytes]]]]
    events: list[FlightEvent]
    message_counts: dict[str, int]
    recovered: bool
    bytes_read: int
    bytes_total: int
    damage: str | None = None

    @property
    def message_count(self) -> int:
        return sum(self.message_counts.values())


def _track(vehicle_id: str, states: list, fixes: list, start_ns: int) -> VehicleTrack:
    nan3 = [math.nan] * 3
    t_ns = np.array([t for t, _ in states], dtype=np.int64)
    fix_t = np.array([t for t, _ in fixes], dtype=np.int64)
    return VehicleTrack(
        vehicle_id=vehicle_id,
        t_ns=t_ns,
        t_s=(t_ns - start_ns) / 1e9,
        position_m=np.array([s["position_m"] for _, s in states], dtype=float).reshape(-1, 3),
        velocity_mps=np.array([s.get("velocity_mps") or nan3 for _, s in states], dtype=float).reshape(-1, 3),
        setpoint_m=np.array([s.get("setpoint_m") or nan3 for _, s in states], dtype=float).reshape(-1, 3),
        fix_t_s=(fix_t - start_ns) / 1e9,
        fix_lat_lon_alt=np.array([f for _, f in fixes], dtype=float).reshape(-1, 3),
    )


def read_flight(path) -> Flight:
    """Read a flight recording, tolerating a truncated or damaged end (see ``Flight``).

    Raises ``InputError`` when the file is missing or not MCAP, or the plan it holds is invalid.
    """
    scan = McapScan(Path(path))
    counts: dict[str, int] = {}
    plan_docs: dict[str, object] = {}
    start_ns: int | None = None
    first_t: int | None = None
    states: dict[str, list] = {}
    fixes: dict[str, list] = {}
    mavlink: dict[str, dict[str, list[tuple[int, bytes]]]] = {}
    events: list[FlightEvent] = []
    for topic, encoding, t_ns, data in scan:
        counts[topic] = counts.get(topic, 0) + 1
        first_t = t_ns if first_t is None else first_t
        parts = topic.strip("/").split("/")
        if encoding == MAVLINK_ENCODING and len(parts) == 3 and parts[0] == "mavlink":
            mavlink.setdefault(parts[1], {"rx": [], "tx": []}).setdefault(parts[2], []).append((t_ns, data))
        elif topic == "/recording":
            start_ns = int(loads(path, topic, data).get("start_ns", t_ns))
        elif topic in ("/mission", "/show", "/plan", "/plan/stats"):
            plan_docs[topic] = loads(path, topic, data)
        elif len(parts) == 3 and parts[0] == "vehicles" and parts[2] == "state":
            states.setdefault(parts[1], []).append((t_ns, loads(path, topic, data)))
        elif len(parts) == 3 and parts[0] == "vehicles" and parts[2] == "fix":
            m = loads(path, topic, data)
            fixes.setdefault(parts[1], []).append((t_ns, [m["latitude"], m["longitude"], m["altitude"]]))
        elif topic == "/events":
            m = loads(path, topic, data)
            events.append(
                FlightEvent(t_ns, m.get("kind", "info"), m.get("vehicle_id"), m.get("message", ""), m.get("data") or {})
            )
    if start_ns is None:
        start_ns = first_t
    plan = None
    if "/plan" in plan_docs and "/mission" in plan_docs:
        plan = plan_from_messages(
            path, plan_docs["/mission"], plan_docs["/plan"], plan_docs.get("/plan/stats", {}), plan_docs.get("/show")
        )
    vehicle_ids = list(dict.fromkeys([*(plan.ids if plan else []), *states, *fixes]))
    vehicles = {v: _track(v, states.get(v, []), fixes.get(v, []), start_ns or 0) for v in vehicle_ids}
    return Flight(
        path=str(path),
        plan=plan,
        start_ns=start_ns,
        vehicles=vehicles,
        mavlink=mavlink,
        events=events,
        message_counts=counts,
        recovered=not scan.complete or scan.damage is not None,
        bytes_read=scan.bytes_read,
        bytes_total=scan.bytes_total,
        damage=scan.damage,
    )
