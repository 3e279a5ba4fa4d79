"""The shortest safe duration (``gs plan --auto-duration``, planning/duration.py)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from groundstation.errors import InfeasibleError
from groundstation.mission import Mission, Vehicle, mission_to_dict
from groundstation.planning import plan_mission
from groundstation.planning.duration import with_duration


def test_auto_duration_is_the_shortest_verified_duration(tmp_path):
    import yaml

    m = Mission(
        "crossing",
        8.0,
        0.5,
        (
            Vehicle("a", np.array([-2.0, 0, 2]), np.array([2.0, 0, 2])),
            Vehicle("b", np.array([0.0, -2, 2]), np.array([0.0, 2, 2])),
        ),
        step_s=0.1,
    )
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(mission_to_dict(m)))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "plan",
            str(f),
            "-o",
            str(tmp_path / "p.mcap"),
            "--auto-duration",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    T = json.loads(r.stdout)["totals"]["duration_s"]
    assert T < 8.0
    assert "shortest safe duration" in r.stderr
    c = subprocess.run(
        [sys.executable, "-m", "groundstation", "check", str(tmp_path / "p.mcap")], capture_output=True, text=True
    )
    assert c.returncode == 0
    with pytest.raises(InfeasibleError):
        plan_mission(with_duration(m, round(T - 0.2, 1)))
