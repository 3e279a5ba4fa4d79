#!/usr/bin/env python
"""Streaming benchmark: one ground-station process flying N loopback vehicles at R Hz.

For each (N, rate): ``gs sim`` runs the N vehicles (PX4 dialect) in a *separate* process, so the
CPU measured here is the uploader's alone; this process flies a plan through ``flight.fly`` exactly
as ``gs upload --record`` does (real UDP sockets, real MAVLink 2 bytes, every frame recorded to an
MCAP file by the recorder process). Measured over the plan phase only (from the synchronised start to the end of the
plan, when every vehicle is streamed to):

- achieved rate: setpoints sent per vehicle per second;
- send-time error: for each send group (``Fleet.SEND_GROUP`` = 20 vehicles, groups spread over
  the period, each on its own deadline and sampled at it), the time of its last send minus its
  deadline: p50 / p99 / max (ms);
- dropped: setpoints never sent in the plan phase: every send group's deadlines in the window
  times its size, minus the setpoints sent (the scheduler skips a group's tick only if it falls
  a whole period behind; a failed send counts too);
- CPU: process time (user + system, all threads) per wall second, of the flight's process plus
  its recorder process (``RecorderProcess``, as ``gs upload --record`` runs it);
- telemetry: MAVLink frames received (and recorded) per second;
- machine load: the 1-minute load average (os.getloadavg) around the row: the benchmark shares
  the machine with whatever else runs, and the sim alone keeps one core partly busy.

``--live``: every row is flown twice in the same run, without and then with ``gs upload --live``
(the live Foxglove view served from the recorder process, ``recording/live.py``), with a Foxglove
WebSocket client in a separate process subscribed to every channel the server advertises (so the
server encodes everything; the client's own CPU is not counted). The table then also gives the
messages per second the client received.

Usage: ``python scripts/bench_stream.py [--vehicles 10,50,100,200] [--rates 20,50] [--duration 15] [--live]``
Prints a Markdown table. Takes about 40 s per row.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from groundstation.mavlink.flight import Flight as Fleet  # noqa: E402
from groundstation.mavlink.flight import FlightOptions, fly, resolve_links  # noqa: E402
from groundstation.mavlink.recorder_process import RecorderProcess  # noqa: E402
from groundstation.mission import Mission, Vehicle, mission_to_dict  # noqa: E402
from groundstation.trajectory import Plan, Trajectory  # noqa: E402


def grid_plan(n: int, duration_s: float) -> Plan:
    """n vehicles on a 2 m grid, 20 per row, each flying 1 m east and back in ``duration_s``."""
    h = 0.1
    K = int(round(duration_s / h))
    vehicles, trajectories = [], []
    q = K // 4
    for i in range(n):
        start = np.array([2.0 * (i % 20) - 19.0, 2.0 * (i // 20) - 9.0, 1.5])
        a = np.zeros((K, 3))
        # there and back: +a, -a, -a, +a quarters (rest at both ends, a_0 = 0)
        acc = 1.0 / (q * h) ** 2
        a[1 : q + 1, 0], a[q + 1 : 2 * q + 1, 0] = acc, -acc
        a[2 * q + 1 : 3 * q + 1, 0], a[3 * q + 1 : 4 * q + 1, 0] = -acc, acc
        tr = Trajectory.from_accelerations(f"v{i + 1}", start, a, h)
        vehicles.append(Vehicle(tr.vehicle_id, start, tr.position_m[-1]))
        trajectories.append(tr)
    mission = Mission(f"bench-{n}", duration_s, 0.6, tuple(vehicles), step_s=h)
    return Plan(mission, trajectories)


class _Measured(Fleet):
    """The same fleet, with counters read at the start and the end of the plan phase."""

    def _rec_cpu(self) -> float:
        """CPU seconds of the recorder process (0 without one)."""
        return self.rec.cpu_s() if isinstance(self.rec, RecorderProcess) else 0.0

    def follow_plan(self) -> None:
        self.pause(max(0.0, self.t0 - time.monotonic()))
        self.bench = {
            "cpu0": time.process_time(),
            "rcpu0": self._rec_cpu(),
            "wall0": time.monotonic(),
            "rx0": self.stats.rx_frames,
        }
        super().follow_plan()
        b = self.bench
        b["cpu1"], b["rcpu1"], b["wall1"] = time.process_time(), self._rec_cpu(), time.monotonic()
        b["rx1"] = self.stats.rx_frames


def subscribe_all(host: str, port: int, out_file: str) -> None:
    """A Foxglove WebSocket client (raw socket, RFC 6455; the protocol's serverInfo / advertise /
    subscribe / messageData): subscribes to every channel and counts the data messages until the
    server goes away, then writes ``count first_s last_s`` to ``out_file``."""
    import base64
    import json
    import socket
    import struct

    deadline = time.monotonic() + 120
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=5)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            "Sec-WebSocket-Protocol: foxglove.websocket.v1, foxglove.sdk.v1\r\n\r\n"
        ).encode()
    )
    buf = b""
    while b"\r\n\r\n" not in buf:
        buf += sock.recv(4096)
    buf = buf.split(b"\r\n\r\n", 1)[1]
    sock.settimeout(None)
    count, first, last, subs = 0, 0.0, 0.0, 0

    def read(n: int) -> bytes:
        nonlocal buf
        while len(buf) < n:
            chunk = sock.recv(1 << 20)
            if not chunk:
                raise ConnectionError
            buf += chunk
        out, buf = buf[:n], buf[n:]
        return out

    try:
        while True:
            b0, b1 = read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", read(8))[0]
            payload = read(n)
            if b0 & 0x0F == 0x8:
                break
            if b0 & 0x0F == 0x1:
                m = json.loads(payload)
                if m.get("op") == "advertise":
                    batch = [{"id": subs + k + 1, "channelId": c["id"]} for k, c in enumerate(m["channels"])]
                    subs += len(batch)
                    text = json.dumps({"op": "subscribe", "subscriptions": batch}).encode()
                    mask = os.urandom(4)
                    head = bytes([0x81, 0xFF]) + struct.pack(">Q", len(text))
                    sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(text)))
            elif payload[:1] == b"\x01":
                count += 1
                last = time.monotonic()
                first = first or last
    except (ConnectionError, OSError):
        pass
    Path(out_file).write_text(f"{count} {first} {last}")


def run(
    n: int,
    rate_hz: float,
    duration_s: float,
    base: int,
    tmp: Path,
    record: bool = True,
    realtime: bool = False,
    live_port: int | None = None,
) -> dict:
    import yaml

    load0 = os.getloadavg()[0]
    plan = grid_plan(n, duration_s)
    mission_file = tmp / f"bench-{n}.yaml"
    mission_file.write_text(yaml.safe_dump(mission_to_dict(plan.mission)))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation",
            "sim",
            "--mission",
            mission_file,
            "--autopilot",
            "px4",
            "--instance-base",
            str(base),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    try:
        time.sleep(2.0 + n / 100)
        fleet_box = {}

        class Fleet_(_Measured):
            def __init__(self, *a, **k):
                super().__init__(*a, **k)
                fleet_box["fleet"] = self

        links = resolve_links(plan, autopilot_ports="px4", instance_base=base)
        options = FlightOptions(
            rate_hz=rate_hz,
            status="off",
            start_lead_s=2.0,
            takeoff_timeout_s=120,
            ready_timeout_s=60,
            realtime=realtime,
        )
        client = None
        if live_port is not None:  # gs upload --record --live: the server in the recorder process
            path = tmp / f"flight-{n}-{rate_hz:g}-live.mcap" if record else None
            (tmp / "client.txt").unlink(missing_ok=True)
            try:
                with RecorderProcess(path, plan, live=("127.0.0.1", live_port)) as rec:
                    client = subprocess.Popen(
                        [sys.executable, __file__, "--subscribe", f"127.0.0.1:{live_port}", str(tmp / "client.txt")],
                        env=env,
                    )
                    report = fly(plan, links, options, recorder=rec, fleet_class=Fleet_)
            finally:
                if client is not None:
                    client.wait(30)  # the server stopped with the recorder: the client is done
        elif record:  # as gs upload --record does: the recorder in its own process
            with RecorderProcess(tmp / f"flight-{n}-{rate_hz:g}.mcap", plan) as rec:
                report = fly(plan, links, options, recorder=rec, fleet_class=Fleet_)
        else:
            report = fly(plan, links, options, fleet_class=Fleet_)
        fleet = fleet_box["fleet"]
    finally:
        sim.terminate()
        sim.wait(10)
    live_msgs = None
    if live_port is not None:
        count, first, last = (tmp / "client.txt").read_text().split()
        live_msgs = int(count) / max(float(last) - float(first), 1e-9)
    b = fleet.bench
    wall = b["wall1"] - b["wall0"]
    s = report.stream
    deadlines = np.asarray(s.deadlines_s)
    inside = (deadlines >= b["wall0"]) & (deadlines <= b["wall1"])
    last = np.asarray(s.last_error_s)[inside] * 1e3
    first = np.asarray(s.first_error_s)[inside] * 1e3
    sent = int(np.asarray(s.sent_per_tick)[inside].sum())
    # every send group's grid points within the plan phase, times its size
    expected = sum(
        size * (math.floor((b["wall1"] - t0) / period) - math.ceil((b["wall0"] - t0) / period) + 1)
        for t0, period, size in fleet.group_grid
    )
    return {
        "vehicles": n,
        "rate_hz": rate_hz,
        "wall_s": wall,
        "achieved_hz": sent / n / wall,
        "sent": sent,
        "expected": expected,
        "p50_ms": float(np.percentile(last, 50)),
        "p99_ms": float(np.percentile(last, 99)),
        "first_p99_ms": float(np.percentile(first, 99)),
        "max_ms": float(last.max()),
        "missed_deadlines_whole_flight": s.missed,
        "send_failures": s.send_failures,
        "dropped": expected - sent,
        "cpu_per_s": (b["cpu1"] - b["cpu0"]) / wall,
        "recorder_cpu_per_s": (b["rcpu1"] - b["rcpu0"]) / wall,
        "rx_per_s": (b["rx1"] - b["rx0"]) / wall,
        "aborted": report.aborted,
        "load": max(load0, os.getloadavg()[0]),
        "live": live_port is not None,
        "live_msgs_per_s": live_msgs,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", default="10,50,100,200")
    ap.add_argument("--rates", default="20,50")
    ap.add_argument("--duration", type=float, default=15.0, help="plan duration (s)")
    ap.add_argument("--instance-base", type=int, default=50)
    ap.add_argument("--no-record", action="store_true", help="fly without a flight recording")
    ap.add_argument("--realtime", action="store_true", help="gs upload --realtime (I/O thread SCHED_RR)")
    ap.add_argument("--live", action="store_true", help="each row without and with --live (a client subscribed)")
    ap.add_argument("--live-port", type=int, default=8765)
    ap.add_argument("--subscribe", nargs=2, metavar=("HOST:PORT", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.subscribe:  # the benchmark's own Foxglove client process (--live)
        host, _, port = args.subscribe[0].rpartition(":")
        subscribe_all(host, int(port), args.subscribe[1])
        return
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for rate in [float(r) for r in args.rates.split(",")]:
            for n in [int(v) for v in args.vehicles.split(",")]:
                for live_port in [None, args.live_port] if args.live else [None]:
                    try:
                        r = run(
                            n,
                            rate,
                            args.duration,
                            args.instance_base,
                            Path(d),
                            record=not args.no_record,
                            realtime=args.realtime,
                            live_port=live_port,
                        )
                    except Exception as e:  # noqa: BLE001 - one failed row must not hide the others
                        print(f"# {n} vehicles at {rate:g} Hz FAILED: {e}", file=sys.stderr, flush=True)
                        continue
                    rows.append(r)
                    print(f"# {n} vehicles at {rate:g} Hz: {r}", file=sys.stderr, flush=True)
    cpu = _cpu_model()
    print(
        f"Machine: {os.cpu_count()} cores, {cpu}, Python {platform.python_version()}; "
        f"plan phase of {args.duration:g} s per row, sim in a separate process, "
        f"recording {'off' if args.no_record else 'on'}"
        f"{', I/O thread at real-time priority (--realtime)' if args.realtime else ''}.\n"
    )
    live_col = "| --live | " if args.live else "| "
    print(
        f"{live_col}vehicles | rate Hz | achieved Hz/vehicle | send error p50 ms | p99 ms | max ms | "
        "dropped setpoints | CPU s/s flight + recorder | telemetry rx+recorded msg/s | machine load |"
        + (" live msgs/s received |" if args.live else "")
    )
    print("|---:" * (10 + 2 * args.live) + "|")
    for r in rows:
        cpu = r["cpu_per_s"] + r["recorder_cpu_per_s"]
        live = ""
        if args.live:
            live = ("| on " if r["live"] else "| off ") + "| "
        print(
            f"{live or '| '}{r['vehicles']} | {r['rate_hz']:g} | {r['achieved_hz']:.2f} | {r['p50_ms']:.2f} | "
            f"{r['p99_ms']:.2f} | {r['max_ms']:.2f} | {r['dropped']} | {cpu:.2f} = "
            f"{r['cpu_per_s']:.2f} + {r['recorder_cpu_per_s']:.2f} | "
            f"{r['rx_per_s']:.0f} | {r['load']:.1f} |"
            + (f" {r['live_msgs_per_s']:.0f} |" if r["live"] else (" - |" if args.live else ""))
            + (f" aborted: {r['aborted']}" if r["aborted"] else "")
        )


def _cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


if __name__ == "__main__":
    main()
