"""The live view (``--live HOST:PORT``) seen by a client speaking the published Foxglove WebSocket
protocol, written here from the spec (github.com/foxglove/ws-protocol, docs/spec.md) over a raw
TCP socket: RFC 6455 framing, the JSON control messages ``serverInfo``, ``advertise`` and
``subscribe``, and binary ``messageData`` (opcode 0x01, uint32 subscription id, uint64 timestamp,
payload). Nothing here calls into the server's code to observe it.

The subprotocol: the spec names ``foxglove.websocket.v1``; foxglove-sdk 0.30 accepts only its
successor name ``foxglove.sdk.v1`` (the same messages), so the client offers both, as the Foxglove
app does, and reads the server's choice.
"""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from support.plans import crossing_plan

from groundstation.errors import InputError
from groundstation.recording import FlightRecorder, read_flight, write_plan_mcap
from groundstation.recording.live import LiveServer, parse_live

REPO = Path(__file__).resolve().parents[2]
SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")


class FoxgloveClient:
    """A Foxglove WebSocket protocol client on a raw socket (enough of RFC 6455 for a client)."""

    def __init__(self, host: str, port: int, timeout_s: float = 10.0):
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (
                f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                f"Sec-WebSocket-Protocol: {', '.join(SUBPROTOCOLS)}\r\n\r\n"
            ).encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            assert chunk, "connection closed during the handshake"
            head += chunk
        head, self._buf = head.split(b"\r\n\r\n", 1)
        lines = head.decode().split("\r\n")
        assert lines[0].split()[1] == "101", lines[0]
        headers = {k.strip().lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:])}
        self.subprotocol = headers.get("sec-websocket-protocol")
        assert self.subprotocol in SUBPROTOCOLS
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}  # channel id -> advertised channel
        self.subscriptions: dict[int, int] = {}  # subscription id -> channel id

    def _read(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise ConnectionError("server closed the connection")
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _frame(self) -> tuple[int, bytes]:
        """One WebSocket message (continuations joined, pings answered): (opcode, payload)."""
        data, kind = b"", 0
        while True:
            b0, b1 = self._read(2)
            op, n = b0 & 0x0F, b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            mask = self._read(4) if b1 & 0x80 else None
            payload = self._read(n)
            if mask:
                payload = bytes(c ^ mask[i % 4] for i, c in enumerate(payload))
            if op == 0x9:
                self._send(0xA, payload)
                continue
            if op == 0x8:
                raise ConnectionError("server sent close")
            if op in (0x1, 0x2):
                kind = op
            data += payload
            if b0 & 0x80:
                return kind, data

    def _send(self, op: int, payload: bytes) -> None:
        mask, n = os.urandom(4), len(payload)
        if n < 126:
            head = bytes([0x80 | op, 0x80 | n])
        elif n < 1 << 16:
            head = bytes([0x80 | op, 0x80 | 126]) + struct.pack(">H", n)
        else:
            head = bytes([0x80 | op, 0x80 | 127]) + struct.pack(">Q", n)
        self.sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload)))

    def send_json(self, message: dict) -> None:
        self._send(0x1, json.dumps(message).encode())

    def next(self):
        """The next server message: ("json", dict), ("message", topic, log_time_ns, decoded JSON)
        or ("binary", opcode, bytes)."""
        kind, data = self._frame()
        if kind == 0x1:
            m = json.loads(data)
            if m.get("op") == "serverInfo":
                self.server_info = m
            elif m.get("op") == "advertise":
                self.channels.update({c["id"]: c for c in m["channels"]})
            elif m.get("op") == "unadvertise":
                for cid in m["channelIds"]:
                    self.channels.pop(cid, None)
            return ("json", m)
        if data[0] == 0x01:  # messageData
            sub_id, t_ns = struct.unpack_from("<IQ", data, 1)
            topic = self.channels[self.subscriptions[sub_id]]["topic"]
            return ("message", topic, t_ns, json.loads(data[13:]))
        return ("binary", data[0], data[1:])

    def wait_for_channels(self, topics, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not set(topics) <= {c["topic"] for c in self.channels.values()}:
            assert time.monotonic() < deadline, (
                f"not advertised: {set(topics) - {c['topic'] for c in self.channels.values()}}"
            )
            self.next()

    def subscribe(self, topics) -> None:
        subs = []
        for cid, c in self.channels.items():
            if c["topic"] in topics:
                sub_id = len(self.subscriptions) + 1
                self.subscriptions[sub_id] = cid
                subs.append({"id": sub_id, "channelId": cid})
        self.send_json({"op": "subscribe", "subscriptions": subs})

    def messages(self, duration_s: float):
        """Every data message for ``duration_s``: [(topic, log_time_ns, message)]."""
        out, deadline = [], time.monotonic() + duration_s
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                m = self.next()
            except (TimeoutError, ConnectionError):
                break  # quiet, or the server went away
            if m[0] == "message":
                out.append(m[1:])
        self.sock.settimeout(10.0)
        return out

    def close(self) -> None:
        self.sock.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fly_into(server, plan, rate_hz: float = 50.0, duration_s: float | None = None) -> None:
    """Feed the server the plan flown perfectly, at ``rate_hz``, in real time."""
    T = plan.duration_s if duration_s is None else duration_s
    t0 = time.time_ns()
    for k in range(int(T * rate_hz) + 1):
        t = k / rate_hz
        for tr in plan.trajectories:
            p, v = tr.sample(np.array([t]))[:2]
            server.position(tr.vehicle_id, t0 + int(t * 1e9), p[0], v[0], p[0])
        time.sleep(1.0 / rate_hz)


def test_a_foxglove_client_sees_the_plan_and_the_vehicles_moving():
    plan = crossing_plan()  # two vehicles crossing in 4 s
    with LiveServer("127.0.0.1", 0, plan) as server:
        client = FoxgloveClient("127.0.0.1", server.port)
        topics = ["/plan/paths", "/vehicles/scene", "/events/log"] + [f"/vehicles/{v}/pose" for v in plan.ids]
        client.wait_for_channels(topics)
        assert client.server_info is not None and client.server_info["op"] == "serverInfo"
        by_topic = {c["topic"]: c for c in client.channels.values()}
        # the recording's schemas: Foxglove decodes them by name
        assert by_topic["/vehicles/scene"]["schemaName"] == "foxglove.SceneUpdate"
        assert by_topic[f"/vehicles/{plan.ids[0]}/pose"]["schemaName"] == "foxglove.PoseInFrame"
        assert by_topic["/events/log"]["schemaName"] == "foxglove.Log"
        assert all(by_topic[t]["encoding"] == "json" for t in topics)
        assert json.loads(by_topic["/vehicles/scene"]["schema"])["title"] == "foxglove.SceneUpdate"
        client.subscribe(topics)
        time.sleep(0.3)
        server.event(time.time_ns(), "start", None, "synchronised start")
        feeder = threading.Thread(target=_fly_into, args=(server, plan))
        feeder.start()
        got = client.messages(plan.duration_s + 0.5)
        feeder.join()
        client.close()
    poses = {v: [m["pose"]["position"] for t, ts, m in got if t == f"/vehicles/{v}/pose"] for v in plan.ids}
    for vid, tr in zip(plan.ids, plan.trajectories):
        xyz = np.array([[p["x"], p["y"], p["z"]] for p in poses[vid]])
        assert len(xyz) >= 20, f"{vid}: {len(xyz)} poses in {plan.duration_s} s"
        travelled = np.linalg.norm(xyz[-1] - xyz[0])
        planned = np.linalg.norm(tr.position_m[-1] - tr.position_m[0])
        assert travelled > 0.8 * planned, (vid, travelled, planned)  # it moved, along its plan
        assert np.count_nonzero(np.linalg.norm(np.diff(xyz, axis=0), axis=1) > 1e-6) >= 10
    scenes = [m for t, ts, m in got if t == "/vehicles/scene"]
    assert scenes and {e["id"] for s in scenes for e in s["entities"]} == {f"vehicle/{v}" for v in plan.ids}
    logs = [m for t, ts, m in got if t == "/events/log"]
    assert any("[start] synchronised start" == m["message"] for m in logs)
    assert any(t == "/plan/paths" for t, ts, m in got)  # latched: sent on subscription


def test_a_late_client_gets_the_plan_and_the_current_state():
    plan = crossing_plan()
    with LiveServer("127.0.0.1", 0, plan) as server:
        server.event(time.time_ns(), "arm", "uav1", "armed")
        _fly_into(server, plan, rate_hz=20.0, duration_s=1.0)
        time.sleep(0.3)  # published long before the client comes
        client = FoxgloveClient("127.0.0.1", server.port)
        topics = ["/plan", "/plan/paths", "/mission", "/vehicles/scene", "/events/log", f"/vehicles/{plan.ids[0]}/pose"]
        client.wait_for_channels(topics)
        client.subscribe(topics)
        got = client.messages(1.0)
        client.close()
    first = {}
    for topic, _, m in got:
        first.setdefault(topic, m)
    assert set(topics) <= set(first), set(topics) - set(first)
    assert [v["id"] for v in first["/plan"]["vehicles"]] == plan.ids
    assert {e["id"] for e in first["/plan/paths"]["entities"]} >= {f"path/{v}" for v in plan.ids}
    assert {e["id"] for e in first["/vehicles/scene"]["entities"]} == {f"vehicle/{v}" for v in plan.ids}
    at_1s = plan.trajectories[0].sample(np.array([1.0]))[0][0]
    p = first[f"/vehicles/{plan.ids[0]}/pose"]["pose"]["position"]
    assert np.allclose([p["x"], p["y"], p["z"]], at_1s, atol=1e-9)  # the latest state, not the first
    assert first["/events/log"]["message"] == "[arm] armed"


def test_live_takes_host_colon_port():
    assert parse_live("127.0.0.1:8765") == ("127.0.0.1", 8765)
    assert parse_live("[::1]:9000") == ("::1", 9000)
    for bad in ("8765", "localhost", "host:port", "127.0.0.1:70000", ":8765"):
        with pytest.raises(InputError, match="--live .*expected HOST:PORT"):
            parse_live(bad)


def test_a_port_in_use_is_one_clear_message():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(InputError, match=f"--live 127.0.0.1:{port}: cannot serve the live view"):
            LiveServer("127.0.0.1", port)


@pytest.mark.parametrize("command", ["upload", "demo", "replay"])
@pytest.mark.parametrize("value", ["nonsense", "in-use"])
def test_bad_live_values_exit_2_with_one_line(tmp_path, command, value):
    plan = crossing_plan()
    rec, plan_file = tmp_path / "flight.mcap", tmp_path / "plan.mcap"
    with FlightRecorder(rec, plan):
        pass
    write_plan_mcap(plan_file, plan)
    args = {
        "upload": ["upload", str(plan_file), "--instance-base", "240", "--ready-timeout", "2"],
        "demo": ["demo", "-o", str(tmp_path / "out"), "--instance-base", "240"],
        "replay": ["replay", str(rec)],
    }[command]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        live = "nonsense" if value == "nonsense" else f"127.0.0.1:{s.getsockname()[1]}"
        env = dict(os.environ, PYTHONPATH=str(REPO))
        r = subprocess.run(
            [sys.executable, "-m", "groundstation", *args, "--live", live],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
    assert r.returncode == 2, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip() and not line.startswith("[gs")]  # progress
    assert len(lines) == 1 and "--live" in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "out" / "flight.mcap").exists()  # nothing flew


def test_upload_live_without_record_serves_from_the_recorder_process():
    """``gs upload --live`` alone: the recorder process runs the server and writes no file."""
    from groundstation.mavlink.recorder_process import RecorderProcess

    plan = crossing_plan()
    port = _free_port()
    with RecorderProcess(None, plan, live=("127.0.0.1", port)) as rec:
        assert rec.live_url == f"ws://127.0.0.1:{port}"
        client = FoxgloveClient("127.0.0.1", port)
        topic = f"/vehicles/{plan.ids[1]}/pose"
        client.wait_for_channels([topic, "/plan"])
        client.subscribe([topic, "/plan"])
        time.sleep(0.2)
        rec.mavlink(plan.ids[1], "rx", b"\xfd" * 12, time.time_ns())  # accepted, not streamed
        feeder = threading.Thread(target=_fly_into, args=(rec, plan, 20.0, 2.0))
        feeder.start()
        got = client.messages(2.5)
        feeder.join()
        client.close()
    xs = [m["pose"]["position"]["y"] for t, _, m in got if t == topic]
    assert len(xs) >= 10 and max(xs) - min(xs) > 0.5
    assert any(t == "/plan" for t, _, m in got)


def test_replay_live_plays_the_recording_into_the_same_topics_at_speed(tmp_path):
    plan = crossing_plan(steps=60)  # 6 s recorded, played in 3 s at --speed 2
    rec = tmp_path / "flight.mcap"
    t0 = time.time_ns()
    with FlightRecorder(rec, plan, start_ns=t0) as fr:
        fr.event(t0, "start", None, "synchronised start", t0_ns=t0)
        for k in range(61):
            t = k * 0.1
            for tr in plan.trajectories:
                p = tr.sample(np.array([t]))[0][0]
                fr.position(tr.vehicle_id, t0 + int(t * 1e9), p)
    assert read_flight(rec).vehicles[plan.ids[0]].t_s.size == 61
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "replay", str(rec), "--live", f"127.0.0.1:{port}", "--speed", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                client = FoxgloveClient("127.0.0.1", port)
                break
            except (ConnectionRefusedError, AssertionError):
                assert time.monotonic() < deadline and proc.poll() is None, proc.stderr and proc.stderr.read()
                time.sleep(0.1)
        topic = f"/vehicles/{plan.ids[0]}/pose"
        client.wait_for_channels([topic, "/plan/paths"])
        client.subscribe([topic, "/plan/paths"])
        got, wall = [], []
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            batch = client.messages(0.05)
            got += batch
            wall += [time.monotonic()] * len(batch)
            if proc.poll() is not None:
                break
        client.close()
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    poses = [(w, ts, m["pose"]["position"]["x"]) for w, (t, ts, m) in zip(wall, got) if t == topic]
    xs = [x for _, _, x in poses]
    assert len(xs) >= 10 and max(xs) - min(xs) > 1.0, xs  # the recorded vehicle moves
    assert any(t == "/plan/paths" for t, ts, m in got)
    # recorded timestamps kept, played twice as fast as recorded
    played_s, recorded_s = poses[-1][0] - poses[0][0], (poses[-1][1] - poses[0][1]) / 1e9
    assert recorded_s > 2.0 and 0.3 < played_s / recorded_s < 0.75, (played_s, recorded_s)


def test_gs_demo_live_shows_the_loopback_flight_as_it_happens(tmp_path):
    """The whole path of ``gs upload --live``: the flight's recorder process serves the view."""
    from support.flying import HOST, env, free_base, gs

    port = _free_port()
    proc = subprocess.Popen(
        gs(
            "demo",
            "-o",
            tmp_path / "out",
            "--instance-base",
            free_base(230, "px4", count=5),
            "--host",
            HOST,
            "--live",
            f"127.0.0.1:{port}",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env(),
        cwd=tmp_path,
    )
    try:
        deadline = time.monotonic() + 90
        while True:  # the server comes up once the plan is made
            try:
                client = FoxgloveClient("127.0.0.1", port)
                break
            except (ConnectionRefusedError, AssertionError):
                assert time.monotonic() < deadline and proc.poll() is None, proc.stderr and proc.stderr.read()
                time.sleep(0.2)
        client.wait_for_channels(["/plan/paths", "/vehicles/scene", "/events/log"])
        poses = sorted(c["topic"] for c in client.channels.values() if c["topic"].endswith("/pose"))
        assert len(poses) == 5
        client.subscribe(["/plan/paths", "/vehicles/scene", "/events/log", *poses])
        got = []
        while time.monotonic() < deadline and proc.poll() is None:
            got += client.messages(0.5)
        client.close()
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err[-2000:]
    assert f"live view on ws://127.0.0.1:{port}" in err
    assert any(t == "/plan/paths" for t, ts, m in got)
    for topic in poses:
        xyz = np.array([[m["pose"]["position"][a] for a in "xyz"] for t, ts, m in got if t == topic])
        assert len(xyz) > 20, topic
        assert np.ptp(xyz, axis=0).max() > 1.0, (topic, np.ptp(xyz, axis=0))  # it flew
    kinds = {m["message"].split("]")[0] + "]" for t, ts, m in got if t == "/events/log"}
    assert "[start]" in kinds, kinds


def test_the_shipped_layout_names_topics_a_recording_and_the_live_view_both_have(tmp_path):
    layout = json.loads((REPO / "docs" / "foxglove" / "groundstation-layout.json").read_text())
    panels = layout["configById"]
    wanted = set()
    for config in panels.values():
        wanted |= {t for t, c in config.get("topics", {}).items() if c.get("visible")}
        wanted |= {config[k] for k in ("topicToRender", "topicPath") if k in config}
    assert {"/plan/paths", "/vehicles/scene", "/events/log"} <= wanted
    # every panel the layout places exists
    placed, stack = set(), [layout["layout"]]
    while stack:
        node = stack.pop()
        if isinstance(node, str):
            placed.add(node)
        else:
            stack += [node["first"], node["second"]]
    assert placed == set(panels)
    plan = crossing_plan()
    rec = tmp_path / "flight.mcap"
    with FlightRecorder(rec, plan) as fr:
        fr.position("uav1", time.time_ns(), [0.0, 0.0, 1.0])
        fr.event(time.time_ns(), "info", None, "hello")
    assert wanted <= set(read_flight(rec).message_counts)
    with LiveServer("127.0.0.1", 0, plan) as server:
        client = FoxgloveClient("127.0.0.1", server.port)
        client.wait_for_channels(wanted)
        client.close()
