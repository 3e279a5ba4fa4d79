"""``gs`` as a user runs it, for the tests that check the command line end to end."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def gs(*args, timeout: float = 300, cwd: Path = REPO, **kwargs) -> subprocess.CompletedProcess:
    """Run ``gs ARGS`` in a fresh interpreter (``python -m groundstation``, this checkout first on
    the path), capturing its output as text; ``timeout`` (s) only stops a hung process."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    return subprocess.run(
        [sys.executable, "-m", "groundstation", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=timeout,
        **kwargs,
    )
