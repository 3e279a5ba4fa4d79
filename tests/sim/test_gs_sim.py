"""``gs sim`` on the command line: it runs a mission, prints the endpoints, and refuses bad input with exit 2."""

from __future__ import annotations

import json
import subprocess
import sys

from support.sim_station import HOST, REPO, indices

from groundstation.mission import load_mission
from groundstation.wire import mavutil


def test_gs_sim_command_line_runs_a_mission_and_prints_its_endpoints():
    k = indices(5)
    port = 14540 + k
    gcs = mavutil.mavlink_connection(f"udpin:{HOST}:{port}", source_system=255)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "sim",
            "--mission",
            str(REPO / "missions" / "demo.yaml"),
            "--instance-base",
            str(k),
            "--duration",
            "1.0",
            "--json",
            "--host",
            HOST,
        ],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.splitlines()[0])
    ids = [v.id for v in load_mission(REPO / "missions" / "demo.yaml").vehicles]
    assert [v["id"] for v in out["vehicles"]] == ids
    assert out["vehicles"][0]["url"] == f"udpin:{HOST}:{port}" and out["vehicles"][0]["sysid"] == k + 1
    hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
    assert hb is not None and hb.get_srcSystem() == k + 1
    gcs.close()

    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "sim",
            "--vehicles",
            "1",
            "--silence",
            "nobody@1",
            "--instance-base",
            str(k),
            "--host",
            HOST,
        ],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=REPO,
    )
    assert bad.returncode == 2 and "nobody" in bad.stderr and "Traceback" not in bad.stderr
