"""One thread runs a 200-vehicle fleet in real time."""

from __future__ import annotations

import socket
import time

import pytest
from support.sim_station import bindable, mission

from groundstation.sim.fleet import SimFleet


def test_two_hundred_vehicles_run_in_real_time_on_one_thread():
    # on 127.0.0.2, so that 200 vehicles' datagrams land in nobody's ground station on 127.0.0.1
    host = "127.0.0.2"
    base = next(
        (b for b in range(0, 56) if all(bindable(socket.SOCK_DGRAM, host, 14540 + j) for j in range(b, b + 200))), None
    )
    if base is None:
        pytest.skip("no 200 free consecutive vehicle ports on 127.0.0.2")
    starts = [[2.0 * (i % 20), 2.0 * (i // 20), 1.0] for i in range(200)]
    with SimFleet(mission(*starts), autopilot="px4", instance_base=base, host=host) as fleet:
        time.sleep(1.2)
    s = fleet.stats
    # real time: (nearly) every 10 ms physics tick ran, none had to be skipped; how much of its
    # core the loop takes (0.8-0.92 here, by the day) is a figure for scripts/bench_stream.py
    assert s.ticks >= 0.9 * 100 * s.wall_s and s.resyncs == 0, s
    assert s.packets_out > 200 * 80 * 0.9 * s.wall_s, s  # every vehicle streams ~90 messages/s
