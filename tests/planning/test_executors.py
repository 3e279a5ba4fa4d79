"""The same plan whichever executor runs the jobs: this process, forked workers (with workers of
their own), or the tasks of a real Ray cluster."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from support.cli import gs
from support.shows import DEMO_SHOW, small_show

from groundstation.executors import InProcess, LocalPool
from groundstation.planning.batch import PlanOptions, plan_one
from groundstation.scenarios import random_separated_points


def test_forked_workers_give_the_plan_of_one_process(demo_show, demo_plan):
    two = plan_one(demo_show, PlanOptions(), LocalPool(2))
    assert two.to_json() == demo_plan.to_json()


def test_workers_inside_workers_give_the_same_plan_as_one_process():
    """Four workers for two legs: each leg may use two processes itself (parallel.Pair in the
    decoupled pass); the plans equal those of a single process."""
    rng = np.random.default_rng(11)
    R = 0.5
    starts, a, b = (random_separated_points(rng, 12, [-2, -2, 1], [2, 2, 3], R) for _ in range(3))
    show = small_show([a, b], starts, radius_m=R, transition_s=6.0)
    options = PlanOptions(method="decoupled")
    assert plan_one(show, options, LocalPool(4)).to_json() == plan_one(show, options, InProcess(1)).to_json()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """A real local Ray cluster of 2 CPUs (``ray start --head``), stopped afterwards."""
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    ray_bin = shutil.which("ray", path=os.path.dirname(sys.executable)) or shutil.which("ray")
    port = _free_port()
    temp = tmp_path_factory.mktemp("ray")
    # Ray 2.5x and later start clusters with token authentication: the head and every client
    # (our gs processes, which inherit os.environ) read the same token file
    token = temp / "auth_token"
    token.write_text(secrets.token_hex(32))
    saved = {k: os.environ.get(k) for k in ("RAY_AUTH_TOKEN_PATH", "RAY_USAGE_STATS_ENABLED")}
    os.environ.update(RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0")
    env = dict(os.environ)
    subprocess.run(
        [
            ray_bin,
            "start",
            "--head",
            "--num-cpus",
            "2",
            "--port",
            str(port),
            "--node-ip-address",
            "127.0.0.1",
            "--include-dashboard",
            "false",
            "--temp-dir",
            str(temp),
            "--object-store-memory",
            str(200 * 1024 * 1024),
        ],
        check=True,
        capture_output=True,
        text=True,
        env=env,
        timeout=180,
    )
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, env=env, timeout=120)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def test_ray_tasks_give_the_plan_of_local_workers(ray_cluster, tmp_path):
    local = gs("plan", DEMO_SHOW, "-o", tmp_path / "local.mcap", "--workers", "2")
    assert local.returncode == 0, local.stderr
    on_ray = gs("plan", DEMO_SHOW, "-o", tmp_path / "ray.mcap", "--ray", ray_cluster)
    assert on_ray.returncode == 0, on_ray.stderr
    exports = [gs("export", tmp_path / f"{name}.mcap").stdout for name in ("local", "ray")]
    assert exports[0] == exports[1] and json.loads(exports[0])["formations"]


def test_a_ray_address_where_no_cluster_answers_exits_2():
    port = _free_port()  # closed again: nothing listens there
    t0 = time.monotonic()
    r = gs("plan", DEMO_SHOW, "-o", os.devnull, "--ray", f"127.0.0.1:{port}", timeout=60)
    if "Ray is not installed" in r.stderr:
        assert r.returncode == 2
        return
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(f"error: --ray 127.0.0.1:{port}: no Ray cluster answers")
    assert "Traceback" not in r.stderr and time.monotonic() - t0 < 30
