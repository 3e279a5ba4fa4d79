"""`gs plan` freezes what is alive once its inputs are loaded (the modules, the missions) so that
the collections after it scan only what planning makes; a program that calls the command line
through ``cli`` keeps its garbage collector as it was."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from support.cli import REPO, gs_then_print

MISSION = REPO / "missions" / "exp1_perpendicular_3.yaml"


def test_gs_plan_freezes_the_objects_alive_after_loading(tmp_path: Path) -> None:
    out = tmp_path / "plan.mcap"
    frozen = int(gs_then_print(["plan", MISSION, "-o", out], "__import__('gc').get_freeze_count()"))
    assert frozen > 10_000  # the modules' objects at least (numpy, click, yaml, the planner's)
    assert out.stat().st_size > 0


def test_the_command_line_called_from_a_program_freezes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "plan.mcap"
    code = (
        "import gc\nfrom click.testing import CliRunner\nfrom groundstation.cli import cli\n"
        f"r = CliRunner().invoke(cli, ['plan', {str(MISSION)!r}, '-o', {str(out)!r}])\n"
        "print(r.exit_code, gc.get_freeze_count())"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["0", "0"]
    assert out.stat().st_size > 0
