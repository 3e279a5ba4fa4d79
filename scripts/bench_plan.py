#!/usr/bin/env python3
"""Planner benchmark: the product planner against the dense seed baseline, in the same run.

Missions (T = 10 s, h = 0.2 s, R = 0.5 m, |v|, |a| <= 5, jerk <= 50 per axis):

- ``swap N``: the exact antipodal swap on a horizontal circle of radius
  ``max(4, N R 1.3 / (2 pi))`` at z = 2 m (every straight line meets at the centre at T/2);
- ``swap~ N``: the same with every goal rotated by 0.1 rad about the centre (the seed method is
  infeasible on the exact swap: its linearisation has no direction where two vehicles coincide);
- ``box N``: seeded random starts and goals in an 8 x 8 x 2 m box (``random.Random(seed)``,
  pairwise >= 1.5 R apart).

Every case runs in its own child process, so "peak MB" is that process's peak resident set
(``ru_maxrss``: Python, numpy and OSQP included). The product planner is ``plan_mission`` (the
chosen method, then verification with ``verify.py``; a plan that fails verification is never
returned). The dense baseline (``scripts/dense_baseline.py``) is run only up to
``--dense-max-n`` vehicles and under ``--dense-cap-s``; where it fails or times out the table says
so. Its plans are separated at the samples only (that is the seed method); "min sep" is the
exact continuous-time minimum for both.

    python3 scripts/bench_plan.py            # full table (minutes: the dense baseline is slow)
    python3 scripts/bench_plan.py --quick    # a small subset
    python3 scripts/bench_plan.py --only swap:64,swap~:16 --whole-process   # and as users run it

``--whole-process`` adds, per case, what a user meets: the mission written to a file and planned
by a fresh ``gs plan FILE -o PLAN.mcap`` process, timed from outside (start-up, imports,
loading, planning, verifying, writing the plan file, the summary), best of ``--repeat`` runs;
the effort is read back from the plan file.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

T_S, H_S, R_M, Z_M, VMAX, AMAX, JERK = 10.0, 0.2, 0.5, 2.0, 5.0, 5.0, 50.0


def circle_radius(n: int) -> float:
    return max(4.0, n * R_M * 1.3 / (2 * math.pi))


def mission_dict(kind: str, n: int, seed: int = 0, step_s: float = H_S) -> dict:
    if kind in ("swap", "swap~"):
        r = circle_radius(n)
        rot = 0.1 if kind == "swap~" else 0.0
        veh = []
        for i in range(n):
            a = 2 * math.pi * i / n
            s = [r * math.cos(a), r * math.sin(a), Z_M]
            g = [r * math.cos(a + math.pi + rot), r * math.sin(a + math.pi + rot), Z_M]
            if rot == 0.0:
                g = [-s[0], -s[1], Z_M]
            veh.append(dict(id=f"v{i:03d}", start_m=s, goal_m=g))
        lo, hi = [-r - 2, -r - 2, 0.3], [r + 2, r + 2, 4.0]
    elif kind == "box":
        rng = random.Random(seed)
        lo_b, hi_b = (-4.0, -4.0, 1.0), (4.0, 4.0, 3.0)

        def points():
            pts = []
            while len(pts) < n:
                p = tuple(round(rng.uniform(a, b), 3) for a, b in zip(lo_b, hi_b))
                if all(math.dist(p, q) >= 1.5 * R_M for q in pts):
                    pts.append(p)
            return pts

        starts, goals = points(), points()
        veh = [dict(id=f"v{i:03d}", start_m=list(s), goal_m=list(g)) for i, (s, g) in enumerate(zip(starts, goals))]
        lo, hi = [-5.0, -5.0, 0.3], [5.0, 5.0, 4.0]
    else:
        raise ValueError(kind)
    return dict(
        name=f"{kind}-{n}",
        duration_s=T_S,
        step_s=step_s,
        avoidance=dict(radius_m=R_M),
        limits=dict(
            position_min_m=lo, position_max_m=hi, velocity_max_mps=VMAX, acceleration_max_mps2=AMAX, jerk_max_mps3=JERK
        ),
        vehicles=veh,
    )


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_product(case: dict) -> dict:
    import numpy as np

    from groundstation.mission import mission_from_dict
    from groundstation.planning import collisions as col
    from groundstation.planning.planner import plan_mission

    m = mission_from_dict(mission_dict(case["kind"], case["n"], case.get("seed", 0)))
    t0 = time.perf_counter()
    plan = plan_mission(m, method=case.get("method", "auto"))
    dt = time.perf_counter() - t0
    a = plan.accelerations_mps2()
    p, v = plan.positions_m(), plan.velocities_mps()
    d, *_ = col.closest_approach(
        p, v, a, m.step_s, m.radius_m, col.metric_scale(m.vertical_scale), search_radius_m=2 * m.radius_m
    )
    its = plan.stats["iterations"]
    return dict(
        ok=True,
        seconds=dt,
        method=plan.stats["method"],
        iterations=len(its) - 1,
        effort=float(np.sum(a * a) * m.step_s),
        min_sep=float(d),
        K=m.num_steps,
        qp_iters=int(sum(e.get("qp_iterations", 0) or 0 for e in its)),
        fallbacks=len(plan.stats["fallbacks"]),
        peak_mb=_peak_mb(),
    )


def run_dense(case: dict) -> dict:
    import importlib.util

    import numpy as np

    from groundstation.planning import collisions as col

    spec = importlib.util.spec_from_file_location("dense_baseline", ROOT / "scripts" / "dense_baseline.py")
    db = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(db)
    md = mission_dict(case["kind"], case["n"], case.get("seed", 0))
    starts = np.array([v["start_m"] for v in md["vehicles"]])
    goals = np.array([v["goal_m"] for v in md["vehicles"]])
    lim = md["limits"]
    t0 = time.perf_counter()
    out = db.solve_dense_seed(
        starts, goals, T_S, H_S, R_M, lim["position_min_m"], lim["position_max_m"], VMAX, AMAX, JERK
    )
    dt = time.perf_counter() - t0
    acc = out["accelerations_mps2"]
    if acc is None or not out["converged"]:
        return dict(ok=False, seconds=dt, reason=str(out["reason"])[:80], peak_mb=_peak_mb())
    p, v = db.positions(starts, acc, H_S, return_velocities=True)
    d, *_ = col.closest_approach(p, v, acc, H_S, R_M, np.ones(3), search_radius_m=2 * R_M)
    sample_sep = db.min_separation_at_samples(p)
    return dict(
        ok=True,
        seconds=dt,
        iterations=out["iterations"],
        effort=db.effort(acc, H_S),
        min_sep=float(d),
        sample_sep=float(sample_sep),
        peak_mb=_peak_mb(),
    )


def run_whole(case: dict, timeout_s: float, repeat: int) -> dict:
    """``gs plan`` of the case's mission in a fresh process, timed from outside: the best of
    ``repeat`` runs, and the plan file's effort."""
    import tempfile

    import yaml

    from groundstation.recording import read_plan_mcap

    times = []
    with tempfile.TemporaryDirectory(prefix="bench-plan-") as tmp:
        mission_file, plan_file = Path(tmp) / "mission.yaml", Path(tmp) / "plan.mcap"
        mission_file.write_text(yaml.safe_dump(mission_dict(case["kind"], case["n"], case.get("seed", 0))))
        gs = str(Path(sys.executable).with_name("gs"))
        for _ in range(repeat):
            t0 = time.perf_counter()
            try:
                proc = subprocess.run(
                    [gs, "plan", str(mission_file), "-o", str(plan_file), "--method", case.get("method", "auto")],
                    capture_output=True,
                    text=True,
                    timeout=timeout_s,
                    env={k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"},  # as users run it
                )
            except subprocess.TimeoutExpired:
                return dict(ok=False, reason=f"timed out after {timeout_s:g} s")
            times.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                return dict(ok=False, reason=(proc.stderr.strip().splitlines() or ["?"])[-1][:80])
        plan = read_plan_mcap(plan_file)
    return dict(ok=True, seconds=min(times), effort=plan.effort())


def child(case_json: str) -> None:
    case = json.loads(case_json)
    try:
        out = run_dense(case) if case["who"] == "dense" else run_product(case)
    except Exception as e:  # report, don't crash the table
        out = dict(ok=False, reason=f"{type(e).__name__}: {str(e)[:100]}", peak_mb=_peak_mb())
    print("RESULT " + json.dumps(out), flush=True)


def spawn(case: dict, timeout_s: float) -> dict:
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            [sys.executable, __file__, "--child", json.dumps(case)], capture_output=True, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        return dict(ok=False, reason=f"timed out after {timeout_s:g} s", seconds=time.perf_counter() - t0)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    return dict(ok=False, reason=(proc.stderr.strip().splitlines() or ["no output"])[-1][:100])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a small subset (a minute or two)")
    ap.add_argument("--method", default="auto", help="planner method (auto, scp, split, decoupled)")
    ap.add_argument("--dense-max-n", type=int, default=16)
    ap.add_argument("--dense-cap-s", type=float, default=900.0)
    ap.add_argument("--timeout-s", type=float, default=900.0, help="cap per product case")
    ap.add_argument("--only", default=None, help="comma list of kind:N, e.g. swap:16,box:16")
    ap.add_argument("--whole-process", action="store_true", help="also time a fresh `gs plan` per case")
    ap.add_argument("--repeat", type=int, default=3, help="whole-process runs per case (the best is shown)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        child(args.child)
        return 0
    if args.only:
        cases = [(k, int(n)) for k, n in (c.split(":") for c in args.only.split(","))]
    elif args.quick:
        cases = [("swap", 8), ("swap", 16), ("swap~", 8), ("box", 16), ("swap", 32)]
    else:
        cases = (
            [("swap", n) for n in (4, 8, 16, 32, 64, 128)]
            + [("swap~", n) for n in (4, 8, 16)]
            + [("box", n) for n in (8, 16, 32, 64)]
        )
    print(
        f"# {time.strftime('%Y-%m-%d')}  T {T_S:g} s, h {H_S:g} s, R {R_M:g} m; "
        f"method {args.method}; dense baseline up to N = {args.dense_max_n}, cap {args.dense_cap_s:g} s"
    )
    head = (
        f"| {'mission':9} | {'N':>3} | {'K':>3} | {'method':7} | {'iters':>5} | {'seconds':>8} | "
        f"{'effort':>9} | {'min sep m':>9} | {'peak MB':>7} | {'dense s':>8} | {'dense effort':>12} | "
        f"{'dense min sep':>13} | {'speed-up':>8} | {'effort diff':>11} |"
        + (f" {'whole-process s':>15} | {'whole effort':>12} |" if args.whole_process else "")
    )
    print(head)
    print("|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|")
    for kind, n in cases:
        seed = n if kind == "box" else 0
        prod = spawn(dict(who="product", kind=kind, n=n, seed=seed, method=args.method), args.timeout_s)
        dense = None
        if n <= args.dense_max_n:
            dense = spawn(dict(who="dense", kind=kind, n=n, seed=seed), args.dense_cap_s)
        if prod.get("ok"):
            pcols = (
                f"{prod['method']:7} | {prod['iterations']:>5} | {prod['seconds']:>8.3f} | "
                f"{prod['effort']:>9.3f} | {prod['min_sep']:>9.4f} | {prod['peak_mb']:>7.0f}"
            )
        else:
            pcols = f"{'failed':7} | {'':>5} | {'':>8} | {prod.get('reason', '')[:40]:>31} | {'':>7}"
        if dense is None:
            dcols = f"{'-':>8} | {'-':>12} | {'-':>13} | {'-':>8} | {'-':>11}"
        elif not dense.get("ok"):
            dcols = f"{'failed':>8} | {dense.get('reason', '')[:28]:>28} | {'':>8} | {'':>11}"
        else:
            ratio = dense["seconds"] / prod["seconds"] if prod.get("ok") else float("nan")
            diff = 100 * (prod["effort"] - dense["effort"]) / dense["effort"] if prod.get("ok") else float("nan")
            dcols = (
                f"{dense['seconds']:>8.2f} | {dense['effort']:>12.3f} | {dense['min_sep']:>13.4f} | "
                f"{ratio:>7.0f}x | {diff:>+10.2f}% "
            )
        K = prod.get("K", int(round(T_S / H_S)))
        wcols = ""
        if args.whole_process:
            whole = run_whole(dict(kind=kind, n=n, seed=seed, method=args.method), args.timeout_s, args.repeat)
            wcols = (
                f" {whole['seconds']:>15.2f} | {whole['effort']:>12.3f} |"
                if whole["ok"]
                else f" {'failed':>15} | {whole['reason'][:12]:>12} |"
            )
        print(f"| {kind:9} | {n:>3} | {K:>3} | {pcols} | {dcols}|{wcols}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
