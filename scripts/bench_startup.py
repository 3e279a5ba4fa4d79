#!/usr/bin/env python3
"""Start-up as users meet it: whole `gs` processes, timed from outside (a benchmark, not a test).

Each case is run ``--runs`` times, alternating between this checkout and, with ``--baseline
DIR``, another checkout of groundstation (e.g. ``git worktree add /tmp/base <commit>``), both
through this interpreter (``python -m groundstation`` with the checkout first on ``PYTHONPATH``),
so the two are measured in the same run on the same machine, byte-code caches written on an
untimed first run as on a user's machine. Prints the median and p90 of each, and their ratio.

Cases: ``gs --help``; ``gs plan`` of a 1-vehicle, 2 s mission (the issue 17 start-up row: nothing
to plan, so the figure is start-up, loading, verifying and writing); ``gs check`` of that plan.

    python3 scripts/bench_startup.py --runs 15
    python3 scripts/bench_startup.py --runs 15 --baseline /tmp/base
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

ONE_VEHICLE = """\
name: one
duration_s: 2.0
step_s: 0.1
avoidance:
  radius_m: 0.5
vehicles:
  - id: a
    start_m: [0, 0, 1]
    goal_m: [1, 0, 1]
"""


def user_env(**extra: str) -> dict[str, str]:
    """The environment of a user's shell: byte-code caches written and read (a machine that sets
    PYTHONDONTWRITEBYTECODE, as this sandbox does, would compile the whole package on every run)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return env | extra


def timed(tree: Path, args: list[str], cwd: Path) -> float:
    env = user_env(PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "groundstation", *args], cwd=cwd, env=env, capture_output=True)
    dt = time.perf_counter() - t0
    if run.returncode != 0:
        raise SystemExit(f"{tree}: gs {' '.join(args)} failed: {run.stderr.decode()[-400:]}")
    return dt


def p90(xs: list[float]) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(0.9 * (len(s) - 1))))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--baseline", type=Path, default=None, help="another checkout, measured in the same run")
    a = ap.parse_args()
    trees = {"this checkout": ROOT} | ({"baseline": a.baseline.resolve()} if a.baseline else {})
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        work = Path(tmp)
        (work / "one.yaml").write_text(ONE_VEHICLE)
        cases = {
            "gs --help": ["--help"],
            "gs plan (1 vehicle, 2 s)": ["plan", "one.yaml", "-o", "one.mcap"],
            "gs check (that plan)": ["check", "one.mcap"],
        }
        times: dict[tuple[str, str], list[float]] = {}
        for name in trees:  # warm the file cache and the byte-code once, untimed
            for args in cases.values():
                timed(trees[name], args, work)
        for _ in range(a.runs):
            for case, args in cases.items():
                for name, tree in trees.items():
                    times.setdefault((case, name), []).append(timed(tree, args, work))
    print(f"\nStart-up, whole processes, {a.runs} runs each, alternating ({time.strftime('%Y-%m-%d')})\n")
    head = "| case | " + " | ".join(f"{n} median s | {n} p90 s" for n in trees)
    head += " | ratio (baseline / this) |" if a.baseline else " |"
    print(head)
    print("|" + "---|" * (1 + 2 * len(trees) + (1 if a.baseline else 0)))
    for case in cases:
        cols = []
        for name in trees:
            xs = times[(case, name)]
            cols += [f"{statistics.median(xs):.3f}", f"{p90(xs):.3f}"]
        ratio = ""
        if a.baseline:
            base, this = (statistics.median(times[(case, n)]) for n in ("baseline", "this checkout"))
            ratio = f" {base / this:.2f}x |"
        print(f"| {case} | " + " | ".join(cols) + " |" + ratio)
    return 0


if __name__ == "__main__":
    sys.exit(main())
