"""The show tests' shared pieces: the demo show's file, a small show built in code, and ``gs`` in a
fresh interpreter (the fixtures ``demo_show`` and ``demo_plan`` are in conftest.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.mission import Limits
from groundstation.show import Formation, Show, ShowVehicle

REPO = Path(__file__).resolve().parents[2]
DEMO_SHOW = REPO / "missions" / "show_demo.yaml"


def small_show(
    points: list, starts, radius_m=0.5, transition_s=6.0, hold_s=1.0, assign="free", limits: Limits | None = None
) -> Show:
    formations = tuple(
        Formation(f"f{k}", np.asarray(p, float), transition_s, hold_s, assign) for k, p in enumerate(points)
    )
    return Show(
        "small",
        radius_m,
        tuple(ShowVehicle(f"uav{i + 1}", np.asarray(s, float)) for i, s in enumerate(starts)),
        formations,
        step_s=0.1,
        limits=limits or Limits(),
    )
