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


def gs_then_print(args: list[str], expression: str, timeout: float = 120) -> str:
    """Run ``gs ARGS`` through ``cli.main`` in a fresh interpreter (the command must exit 0), then
    evaluate ``expression`` there (``sys`` is imported: e.g. which modules the command loaded);
    returns what it printed, as text."""
    code = (
        "import sys\nfrom groundstation.cli import main\n"
        f"sys.argv = ['gs', *{[str(a) for a in args]!r}]\n"
        "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        f"print({expression})\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=timeout)
    assert run.returncode == 0, run.stderr
    return run.stdout.strip().splitlines()[-1]
