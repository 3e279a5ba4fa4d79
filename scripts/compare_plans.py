#!/usr/bin/env python3
"""Do code changes leave the plans alone? Plan a fixed set of missions and shows and compare
their ``gs export`` JSON, byte for byte, with a set saved before the change.

    python3 scripts/compare_plans.py --save /tmp/plans-before     # on the old code
    python3 scripts/compare_plans.py --compare /tmp/plans-before  # on the new code: exit 1 if any differs

The set: every mission and show in missions/, the bench_plan.py missions (swaps, rotated
swaps and random boxes of 8-32 vehicles), three 20-vehicle transition instances (the coarse
start), one 100-vehicle transition at 1 agent per m^3 (blocks) and a 40-vehicle one planned
with ``refine``; ``--quick`` leaves out the slow ones (swap_64, the 100-vehicle instance). Each
is planned in this process (``plan_one``, one leg at a time), so the comparison is independent of
executors; the export is ``Plan.to_json()`` written as ``gs export`` writes it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))


def cases(quick: bool):
    """``(name, item, options)`` for every input of the set."""
    from bench_plan import mission_dict

    from groundstation.mission import mission_from_dict
    from groundstation.planning.batch import PlanOptions
    from groundstation.scenarios import transition_mission
    from groundstation.show import load_mission_or_show

    auto = PlanOptions()
    for path in sorted((ROOT / "missions").glob("*.yaml")):
        if quick and path.stem == "swap_64":
            continue
        yield path.stem, load_mission_or_show(path), auto
    for kind, n, seed in (
        ("swap", 8, 0),
        ("swap", 16, 0),
        ("swap~", 16, 0),
        ("box", 12, 1),
        ("box", 24, 2),
        ("swap", 32, 0),
        ("box", 32, 3),
    ):
        if quick and n > 24:
            continue
        yield f"bench-{kind}-{n}-{seed}", mission_from_dict(mission_dict(kind, n, seed)), auto
    for seed in (0, 13, 24):
        yield f"transition-20-{seed}", transition_mission(20, seed), auto
    yield "transition-40-1-refine", transition_mission(40, 1, density_per_m3=1.0), PlanOptions(method="refine")
    if not quick:
        yield "transition-100-0", transition_mission(100, 0, density_per_m3=1.0), auto


def export(name, item, options) -> bytes:
    from groundstation.executors import InProcess
    from groundstation.planning.batch import plan_one

    return (json.dumps(plan_one(item, options, InProcess()).to_json()) + "\n").encode()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", metavar="DIR", help="write every export into DIR")
    group.add_argument("--compare", metavar="DIR", help="compare every export with those in DIR")
    parser.add_argument("--quick", action="store_true", help="leave out the slowest cases")
    args = parser.parse_args()
    directory = Path(args.save or args.compare)
    if args.save:
        directory.mkdir(parents=True, exist_ok=True)
    differ = []
    for name, item, options in cases(args.quick):
        t0 = time.perf_counter()
        text = export(name, item, options)
        digest = hashlib.sha256(text).hexdigest()[:16]
        target = directory / f"{name}.json"
        if args.save:
            target.write_bytes(text)
            verdict = "saved"
        elif not target.exists():
            verdict = "NOT IN THE SAVED SET"
            differ.append(name)
        elif target.read_bytes() == text:
            verdict = "identical"
        else:
            verdict = "DIFFERS"
            differ.append(name)
        print(f"{name:<32} {digest}  {time.perf_counter() - t0:6.2f} s  {verdict}", flush=True)
    if args.compare:
        print(f"\n{len(differ)} differ" + (f": {', '.join(differ)}" if differ else ": every plan is byte-identical"))
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
