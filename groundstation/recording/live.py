"""The live view: a Foxglove WebSocket server streaming a flight on the recording's own topics.

Owns ``LiveServer`` (``gs upload --live``, ``gs demo --live``, ``gs replay --live``, built on
foxglove-sdk) and ``parse_live`` (the ``HOST:PORT`` option). The topics, schemas and messages are
those of a flight recording (docs/recording.md), built by the same functions
(``recording/foxglove.py``, ``plan_file.write_plan_topics``), so one Foxglove layout
(docs/foxglove/) serves a live flight and a recorded one alike: ``/mission``, ``/show``,
``/plan``, ``/plan/stats``, ``/plan/paths``, ``/vehicles/<id>/pose``, ``/state`` and ``/fix``,
``/vehicles/scene``, ``/events`` and ``/events/log``. Raw MAVLink frames are not streamed.

What a client gets when it subscribes, not only what comes after: the plan's topics (latched),
each vehicle's latest pose, state and fix, one ``/vehicles/scene`` with every vehicle, and, when
it is the only subscriber of ``/events`` or ``/events/log``, the last ``EVENT_HISTORY`` events.
(foxglove-sdk sends a message to every subscriber of a channel, so the repeat reaches the others
too: harmless for the plan and the latest state, which replace what they show; the event history
is repeated only to a lone subscriber, so nobody's Log panel shows an event twice.)

Never in the way of a flight: the recording calls (``position``, ``fix``, ``event``) only store
the latest values under a lock; a publisher thread encodes and sends them ``rate_hz`` times a
second (default 10), coalescing each vehicle to its latest state, and encodes nothing for a
channel nobody subscribes to. ``gs upload`` runs it inside the recorder process
(``mavlink/recorder_process.py``), so it never competes for the flight's interpreter either.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any, cast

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
from groundstation.recording.mcap_io import dumps
from groundstation.recording.plan_file import write_plan_topics
from groundstation.recording.schemas import SCHEMAS
from groundstation.trajectory import Plan

#: Foxglove's default WebSocket address.
DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
#: Events kept for a client that subscribes late (its Log panel).
EVENT_HISTORY = 200
#: A subscription is answered with the current state this long after it arrives (the server
#: registers it after telling us), at the next publisher tick.
SUBSCRIBE_SETTLE_S = 0.05


def parse_live(text: str, option: str = "--live") -> tuple[str, int]:
    """``"HOST:PORT"`` -> ``(host, port)``; ``InputError`` (exit 2) naming the option otherwise.
    Port 0 picks a free port (``LiveServer.port`` tells which)."""
    host, sep, port = str(text).strip().rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or int(port) > 65535:
        raise InputError(f"{option} {text!r}: expected HOST:PORT, e.g. {option} {DEFAULT_HOST}:{DEFAULT_PORT}")
    return host, int(port)


class _PlanTopics:
    """Collects ``write_plan_topics``' messages (the ``McapOut`` calls it makes), encoded."""

    def __init__(self) -> None:
        self.items: list[tuple[str, str, bytes]] = []

    def json(self, topic: str, schema_name: str, message: dict, t_ns: int) -> None:
        self.items.append((topic, schema_name, dumps(message)))

    def raw_json(self, topic: str, schema_name: str, text: str, t_ns: int) -> None:
        self.items.append((topic, schema_name, text.encode()))


class _Listener:
    """foxglove-sdk's ``ServerListener``: subscriptions, handed to the publisher thread."""

    def __init__(self, server: LiveServer):
        self._server = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._server._subscribed(int(client.id), int(channel.id), True)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self._server._subscribed(int(client.id), int(channel.id), False)


class LiveServer:
    """A Foxglove WebSocket server on ``host:port`` showing a flight as it happens.

    ``plan(plan, t_ns)`` publishes (and latches) the plan's topics; ``position``, ``fix``,
    ``event`` take the same arguments as ``FlightRecorder``'s (``mavlink`` is accepted and
    ignored), so the server can stand wherever a recorder does. Thread-safe; ``close()`` stops
    the server. Raises ``InputError`` naming ``option`` when the address cannot be served
    (in use, not an address of this machine).
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        plan: Plan | None = None,
        rate_hz: float = 10.0,
        option: str = "--live",
        start_ns: int | None = None,
    ):
        import foxglove

        self._fg = foxglove
        self._ctx = foxglove.Context()
        try:
            listener = cast(Any, _Listener(self))
            self._server = foxglove.start_server(
                name="groundstation", host=host, port=port, context=self._ctx, server_listener=listener
            )
        except Exception as e:  # noqa: BLE001 - the SDK raises RuntimeError("FoxgloveError: ...")
            why = str(e).removeprefix("FoxgloveError: ")
            raise InputError(f"{option} {host}:{port}: cannot serve the live view: {why}") from None
        self.host, self.port = host, int(self._server.port)
        self.url = f"ws://{host}:{self.port}"
        self.period_s = 1.0 / float(rate_hz)
        self._lock = threading.Lock()
        self._channels: dict[str, Any] = {}
        self._topic_of: dict[int, str] = {}
        self._latched: dict[str, tuple[int, bytes]] = {}
        self._index: dict[str, int] = {}
        self._radius_m = 0.5
        self._states: dict[str, tuple] = {}  # latest (t_ns, p, v, sp) per vehicle
        self._pending_states: dict[str, tuple] = {}
        self._fixes: dict[str, tuple] = {}  # latest (t_ns, lat, lon, alt) per vehicle
        self._pending_fixes: dict[str, tuple] = {}
        self._history: deque[tuple] = deque(maxlen=EVENT_HISTORY)
        self._pending_events: deque[tuple] = deque(maxlen=10 * EVENT_HISTORY)
        self._subscribers: dict[int, set[int]] = {}
        self._requests: deque[tuple[float, int, int, bool]] = deque()
        self._closed = False
        self._stop = threading.Event()
        if plan is not None:
            self.plan(plan, clock.wall_ns() if start_ns is None else int(start_ns))
        self._thread = threading.Thread(target=self._publish_loop, name="live-view", daemon=True)
        self._thread.start()

    # -- what the flight (or a replay) hands over ---------------------------------------------

    def plan(self, plan: Plan, t_ns: int) -> None:
        """Publish the plan's topics now and latch them for every client that comes later."""
        topics = _PlanTopics()
        write_plan_topics(topics, plan, int(t_ns))
        with self._lock:
            self._index = {v: i for i, v in enumerate(plan.ids)}
            self._radius_m = float(plan.mission.radius_m)
            for vid in plan.ids:  # advertised from the start, so a layout finds them at once
                self._channel(f"/vehicles/{vid}/pose", "foxglove.PoseInFrame")
                self._channel(f"/vehicles/{vid}/state", "groundstation.vehicle_state")
                self._channel(f"/vehicles/{vid}/fix", "foxglove.LocationFix")
            self._channel("/vehicles/scene", "foxglove.SceneUpdate")
            self._channel("/events", "groundstation.event")
            self._channel("/events/log", "foxglove.Log")
            for topic, schema_name, data in topics.items:
                self._latched[topic] = (int(t_ns), data)
                self._channel(topic, schema_name).log(data, log_time=int(t_ns))

    def mavlink(self, vehicle_id: str, direction: str, raw: bytes, t_ns: int) -> None:
        """Raw frames are recorded, not streamed live."""

    def position(self, vehicle_id: str, t_ns: int, position_enu_m, velocity_enu_mps=None, setpoint_enu_m=None) -> None:
        p = [float(x) for x in position_enu_m]
        v = None if velocity_enu_mps is None else [float(x) for x in velocity_enu_mps]
        sp = None if setpoint_enu_m is None else [float(x) for x in setpoint_enu_m]
        state = (int(t_ns), p, v, sp)
        with self._lock:
            self._states[vehicle_id] = state
            self._pending_states[vehicle_id] = state

    def fix(self, vehicle_id: str, t_ns: int, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        fix = (int(t_ns), float(lat_deg), float(lon_deg), float(alt_m))
        with self._lock:
            self._fixes[vehicle_id] = fix
            self._pending_fixes[vehicle_id] = fix

    def event(self, t_ns: int, kind: str, vehicle_id: str | None, message: str, **data: Any) -> None:
        ev = (int(t_ns), str(kind), vehicle_id, str(message), data)
        with self._lock:
            self._history.append(ev)
            self._pending_events.append(ev)

    # -- publishing -----------------------------------------------------------------------------

    def _channel(self, topic: str, schema_name: str) -> Any:
        """The channel of ``topic`` (created, and so advertised, on first use; caller holds the lock)."""
        ch = self._channels.get(topic)
        if ch is None:
            schema = self._fg.Schema(name=schema_name, encoding="jsonschema", data=dumps(SCHEMAS[schema_name]))
            ch = self._fg.Channel(topic, schema=schema, message_encoding="json", context=self._ctx)
            self._channels[topic] = ch
            self._topic_of[int(ch.id())] = topic
        return ch

    def _subscribed(self, client_id: int, channel_id: int, on: bool) -> None:
        """From the server's thread: only queued (no lock: the server may hold its own while
        it calls us, and the publisher holds ours while it calls the server)."""
        self._requests.append((time.monotonic(), client_id, channel_id, on))

    def _log_states(self, states: dict[str, tuple]) -> None:
        """Poses, states and one ``/vehicles/scene`` for ``states`` (caller holds the lock)."""
        entities = []
        for vid, (t, p, v, sp) in states.items():
            pose_ch = self._channel(f"/vehicles/{vid}/pose", "foxglove.PoseInFrame")
            if pose_ch.has_sinks():
                pose_ch.log(dumps(pose_in_frame(t, p)), log_time=t)
            state_ch = self._channel(f"/vehicles/{vid}/state", "groundstation.vehicle_state")
            if state_ch.has_sinks():
                state_ch.log(dumps(vehicle_state(vid, p, v, sp)), log_time=t)
            entities.append((t, vid, p, sp))
        scene = self._channel("/vehicles/scene", "foxglove.SceneUpdate")
        if entities and scene.has_sinks():
            index = self._index
            msg = {
                "deletions": [],
                "entities": [
                    vehicle_entity(vid, index.setdefault(vid, len(index)), t, p, sp, self._radius_m)
                    for t, vid, p, sp in entities
                ],
            }
            scene.log(dumps(msg), log_time=max(e[0] for e in entities))

    def _log_fixes(self, fixes: dict[str, tuple]) -> None:
        for vid, (t, lat, lon, alt) in fixes.items():
            ch = self._channel(f"/vehicles/{vid}/fix", "foxglove.LocationFix")
            if ch.has_sinks():
                ch.log(dumps(location_fix(vid, t, lat, lon, alt)), log_time=t)

    def _log_events(self, events: list[tuple], topics: tuple[str, ...] = ("/events", "/events/log")) -> None:
        ev_ch = self._channel("/events", "groundstation.event") if "/events" in topics else None
        log_ch = self._channel("/events/log", "foxglove.Log") if "/events/log" in topics else None
        for t, kind, vid, message, data in events:
            if ev_ch is not None and ev_ch.has_sinks():
                ev_ch.log(dumps(event_message(kind, vid, message, data)), log_time=t)
            if log_ch is not None and log_ch.has_sinks():
                log_ch.log(dumps(log_message(t, kind, vid, message)), log_time=t)

    def _send_current(self, channel_id: int) -> None:
        """What a new subscriber of ``channel_id`` gets at once (caller holds the lock)."""
        topic = self._topic_of.get(channel_id)
        if topic is None:
            return
        ch = self._channels[topic]
        parts = topic.strip("/").split("/")
        if topic in self._latched:
            t, data = self._latched[topic]
            ch.log(data, log_time=t)
        elif topic == "/vehicles/scene":
            if self._states:
                self._log_states(dict(self._states))
        elif len(parts) == 3 and parts[0] == "vehicles" and parts[2] in ("pose", "state"):
            state = self._states.get(parts[1])
            if state is not None:
                t, p, v, sp = state
                msg = pose_in_frame(t, p) if parts[2] == "pose" else vehicle_state(parts[1], p, v, sp)
                ch.log(dumps(msg), log_time=t)
        elif len(parts) == 3 and parts[0] == "vehicles" and parts[2] == "fix":
            if parts[1] in self._fixes:
                self._log_fixes({parts[1]: self._fixes[parts[1]]})
        elif topic in ("/events", "/events/log") and len(self._subscribers.get(channel_id, ())) <= 1:
            self._log_events(list(self._history), (topic,))

    def _tick(self) -> None:
        with self._lock:
            states, self._pending_states = self._pending_states, {}
            fixes, self._pending_fixes = self._pending_fixes, {}
            events = list(self._pending_events)
            self._pending_events.clear()
            if states:
                self._log_states(states)
            if fixes:
                self._log_fixes(fixes)
            if events:
                self._log_events(events)
            now = time.monotonic()
            while self._requests and now - self._requests[0][0] >= SUBSCRIBE_SETTLE_S:
                _, client_id, channel_id, on = self._requests.popleft()
                clients = self._subscribers.setdefault(channel_id, set())
                if on:
                    clients.add(client_id)
                    self._send_current(channel_id)
                else:
                    clients.discard(client_id)

    def _publish_loop(self) -> None:
        deadline = time.monotonic()
        while True:
            deadline += self.period_s
            if self._stop.wait(max(0.0, deadline - time.monotonic())):
                break
            try:
                self._tick()
            except Exception:  # noqa: BLE001 - the live view must never take a flight down
                pass
        self._tick()

    def close(self) -> None:
        """Publish what is pending, stop the server. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(5.0)
        try:
            self._server.stop()
        except Exception:  # noqa: BLE001 - stopping is best effort
            pass

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
