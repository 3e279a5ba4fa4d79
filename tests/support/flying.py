"""Flying on the loopback simulator in tests: addresses, free port ranges, plans built by hand,
and ``gs`` as a subprocess (``gs upload`` started mid-test, and waiting until it is mid-plan).

Every flight test starts its own ``SimFleet`` on its own instance range (ports 14540+n /
5760+10n and system ids n+1 never collide between tests, ``free_base``) on the loopback address
``HOST``, not 127.0.0.1, so that a demo or a benchmark on the same machine cannot answer in its
place.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from groundstation.mission import Mission, Origin, Vehicle
from groundstation.recording import write_plan_mcap
from groundstation.sim import SimFleet
from groundstation.trajectory import Plan, Trajectory
from support.hosts import worker_host

REPO = Path(__file__).resolve().parents[2]
RADIUS_M = 0.6
LANE_M = 0.8  # neighbouring lanes: the plan's closest approach is exactly this
#: How far the loopback sim's tracking may take two vehicles inside their planned separation.
SIM_TRACKING_TOLERANCE_M = 0.1
ORIGIN = Origin(47.3977, 8.5456, 488.0)
#: The flights' loopback address: DESIGN.md's ports, apart from anything else on 127.0.0.1 (a
#: `gs demo`, a benchmark or another test run on a shared machine); `gs sim/upload/demo --host`.
HOST = worker_host(8)


def rest_to_rest(vehicle_id: str, start, goal, duration_s: float, step_s: float = 0.1) -> Trajectory:
    """Exact rest-to-rest profile: still for one step, accelerate, decelerate, still (a_0 = a_K = 0)."""
    K = int(round(duration_s / step_s))
    m = (K - 2) // 2
    d = np.asarray(goal, float) - np.asarray(start, float)
    a = np.zeros((K, 3))
    a[1 : 1 + m] = d / (m * step_s) ** 2
    a[1 + m : 1 + 2 * m] = -d / (m * step_s) ** 2
    return Trajectory.from_accelerations(vehicle_id, start, a, step_s)


def lanes_plan(duration_s: float = 3.0, z_m: float = 1.2) -> Plan:
    """uav1/uav3 fly east, uav2/uav4 west, in lanes y = -1.2, -0.4, 0.4, 1.2."""
    ys = [-1.2, -0.4, 0.4, 1.2]
    ends = [
        ((-2.0, y, z_m), (2.0, y, z_m)) if i % 2 == 0 else ((2.0, y, z_m), (-2.0, y, z_m)) for i, y in enumerate(ys)
    ]
    vehicles = tuple(Vehicle(f"uav{i + 1}", np.array(s), np.array(g)) for i, (s, g) in enumerate(ends))
    mission = Mission("lanes-4", duration_s, RADIUS_M, vehicles, step_s=0.1, origin=ORIGIN)
    return Plan(mission, [rest_to_rest(v.id, v.start_m, v.goal_m, duration_s) for v in vehicles])


FAST = dict(start_lead_s=1.5, settle_s=0.5, status="off")


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(REPO) + os.pathsep + e.get("PYTHONPATH", "")
    return e


def gs(*args) -> list[str]:
    return [sys.executable, "-m", "groundstation", *map(str, args)]


def free_base(preferred: int, autopilot: str = "px4", count: int = 4) -> int:
    """An instance range whose ports are free now: ``preferred`` unless another test run (of this
    or another suite) holds one of them, else the next free range (system ids stay <= 254)."""
    import socket

    def free(base: int) -> bool:
        for k in range(base, base + count):
            for kind, port in (
                (socket.SOCK_DGRAM, 14540 + k),
                (socket.SOCK_DGRAM, 14580 + k),
                (socket.SOCK_STREAM, 5760 + 10 * k),
            ):
                if autopilot == "px4" and kind == socket.SOCK_STREAM:
                    continue
                if autopilot == "ardupilot" and kind == socket.SOCK_DGRAM:
                    continue
                with socket.socket(socket.AF_INET, kind) as s:
                    try:
                        s.bind((HOST, port))
                    except OSError:
                        return False
        return True

    for base in [preferred, *range(preferred + count, 250 - count, count), *range(0, preferred, count)]:
        if free(base):
            return base
    raise RuntimeError("no free instance range")


def landed(sim: SimFleet, ids) -> bool:
    return all(s.landed_state == 1 for s in sim.snapshot() if s.vehicle_id in ids)


def start_upload(tmp_path, plan, base, *extra):
    """``gs upload`` of ``plan`` (PX4 ports at ``base``, recording to ``tmp_path/flight.mcap``) as a subprocess."""
    plan_file = tmp_path / "plan.mcap"
    write_plan_mcap(plan_file, plan)
    return subprocess.Popen(
        gs(
            "upload",
            plan_file,
            "--autopilot-ports",
            "px4",
            "--instance-base",
            base,
            "--host",
            HOST,
            "--record",
            tmp_path / "flight.mcap",
            "--status",
            "lines",
            "--start-lead",
            1.5,
            *extra,
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env(),
        cwd=REPO,
    )


def wait_until_mid_plan(sim: SimFleet, plan: Plan, proc, progress_m: float = 0.4, timeout_s: float = 40.0) -> None:
    """Until every simulated vehicle has flown ``progress_m`` of its planned move (ground truth,
    not the mode: in OFFBOARD the upload may still be taking off or waiting for the start)."""
    starts, goals = plan.positions_m()[:, 0], plan.positions_m()[:, -1]
    unit = (goals - starts) / np.linalg.norm(goals - starts, axis=1, keepdims=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        p = np.array([s.position_enu_m for s in sim.snapshot()])
        if np.all(np.einsum("ij,ij->i", p - starts, unit) > progress_m):
            return
        time.sleep(0.02)
    raise AssertionError("the vehicles never got under way on the plan")
