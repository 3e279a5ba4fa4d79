"""Random point-to-point transition benchmark (Luis & Schoellig, RA-L 2019), not a test.

Instances as their random test generator makes them (``groundstation.scenarios``): N starts and
N goals uniform in a 4 m^3 cube (x, y in +-0.7937 m, z in 0.2-1.7874 m), ellipsoidal distance
> 0.35 m (vertical scale 2) between starts and between goals, |a| <= 1 m/s^2 per axis,
h = 0.2 s, duration the transition time DMPC found (3.5, 4.6, 6.5, 8.5, 9.7 s for N = 4..20).
Scaling runs at 1 agent per m^3 with T = 20 s. Success = a plan that ``gs check``'s verifier
accepts in continuous time.

    python scripts/bench_transitions.py                      # 50 trials per N = 4..20
    python scripts/bench_transitions.py --trials 5 --n 4 8   # a quick look
    python scripts/bench_transitions.py --scaling --n 50 100 200 --trials 3
    python scripts/bench_transitions.py --assign --n 4 8 12 16 20   # goals interchangeable
    python scripts/bench_transitions.py --n 20 --baseline    # and the joint SCP without a working set
    python scripts/bench_transitions.py --n 20 --baseline own-optima   # ... without the coarse start
    python scripts/bench_transitions.py --scaling --n 100 --reference 10   # effort vs centralised SCP
    python scripts/bench_transitions.py --n 20 --whole-process      # a fresh `gs plan` per instance

``--baseline`` also plans every instance with a baseline of the joint SCP (``BASELINES``: by
default without the working sets and the coarse start), in the same worker (odd seeds first,
even seeds second), and reports the median of the per-instance time ratios and the mean of the
effort ratios.

Each trial runs in a fresh process of its own (so a peak-memory figure is per instance, and a
``--time-limit`` can stop a trial that runs away); the planner may start one worker process of
its own there (the second core, ``groundstation/planning/parallel.py``); the peak memory is the
sum of the two processes' peaks. Prints one row per N, with the median, p90 and max time.

``--whole-process`` times what a user meets instead: each instance is written as a mission file
and planned by a fresh ``gs plan FILE -o PLAN.mcap`` process, timed from outside (interpreter
start-up, imports, loading, planning, verifying, writing the plan file and the summary); the
plan file is then read back and verified (not timed); the peak memory is that process tree's.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PUBLISHED = {  # N: (success cSCP, dec-iSCP, DMPC) and mean time (s), MATLAB, other hardware
    20: ("100% / 18% / 96%", "345 / 67 / 9.6 s"),
}


#: ``--baseline`` presets (SCPSettings keywords): ``rows``, the joint SCP without the working sets
#: of pair and acceleration rows and without the coarse start (as at commit 0f96b92, but with the
#: velocity box and pair search of 5785a4b); ``own-optima``, the joint SCP as it is but started
#: from the own optima, not from the coarse plan (as before commit 085083b)
BASELINES = {
    "rows": dict(working_set_factor=None, max_add_back_rounds=1, acceleration_working_set=None, coarse_fraction=None),
    "own-optima": dict(coarse_fraction=None),
}


def _total_distance_m(plan) -> float:
    """The fleet's total path length, as ``gs check``'s summary reports it."""
    from groundstation.planning.verify import plan_summary

    return float(sum(v["path_length_m"] for v in plan_summary(plan)["vehicles"]))


def _comparison(m, settings=None) -> tuple[float, float, float]:
    """Plan ``m`` with ``--method scp`` (``settings``: SCPSettings keywords, default none):
    (planning time s, effort, total distance m), NaN effort and distance if it fails."""
    from groundstation.errors import InfeasibleError
    from groundstation.planning import plan_mission
    from groundstation.planning.scp import SCPSettings

    t1 = time.perf_counter()
    try:
        plan = plan_mission(m, method="scp", settings=SCPSettings(**(settings or {})))
    except InfeasibleError:
        return time.perf_counter() - t1, float("nan"), float("nan")
    t = time.perf_counter() - t1  # the planning alone
    return t, plan.effort(), _total_distance_m(plan)


def _baseline(m, name: str) -> dict:
    """Plan ``m`` with the baseline settings ``BASELINES[name]``: its time and effort (NaN effort
    if it fails)."""
    t, effort, _ = _comparison(m, BASELINES[name])
    return dict(base_time_s=t, base_effort=effort)


#: extra seconds a trial with ``--reference`` gets for the centralised SCP (113 s at N = 200)
REFERENCE_TIME_LIMIT_S = 900.0


def _reference(m) -> dict:
    """Plan ``m`` with the centralised (joint) SCP, ``--method scp``: its time, effort and total
    distance (NaN if it fails), for the comparison the issue asks for above 64 vehicles."""
    t, effort, dist = _comparison(m)
    return dict(ref_time_s=t, ref_effort=effort, ref_distance_m=dist)


def _trial(args):
    n, seed, scaling, assign, method, baseline, reference = args
    import numpy as np

    # the QP solvers are imported lazily by the planner; import them before the clock starts, as
    # the planner's own modules are (osqp's import alone takes 0.3 s: interpreter start-up, not
    # planning; figures before 2026-12-16's working set include it)
    import osqp  # noqa: F401
    import piqp  # noqa: F401
    import scipy.sparse.linalg  # noqa: F401

    from groundstation.errors import InfeasibleError
    from groundstation.planning import plan_mission
    from groundstation.planning.verify import verify_plan
    from groundstation.scenarios import transition_mission

    m = transition_mission(n, seed, duration_s=20.0 if scaling else None, density_per_m3=1.0 if scaling else None)
    if assign:
        m = replace(m, assign_goals=True)
    base = _baseline(m, baseline) if baseline and seed % 2 else {}  # odd seeds: the baseline pays the warm-up
    t0 = time.perf_counter()
    dt = None
    try:
        plan = plan_mission(m, method=method)  # includes its own independent verification
        dt = time.perf_counter() - t0
        ok = verify_plan(plan).ok  # once more, as `gs check` would (not timed)
        dist = _total_distance_m(plan)
        effort = plan.effort()
        used = plan.stats.get("method")
        reason = ""
    except InfeasibleError as e:
        ok, dist, effort, used, reason = False, float("nan"), float("nan"), "-", str(e)[:80]
    dt = time.perf_counter() - t0 if dt is None else dt
    # this process and the planner's worker (a finished child): the sum bounds the pair's peak
    peak_mb = (
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss + resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    ) / 1024.0
    if baseline and not seed % 2:
        base = _baseline(m, baseline)
    if reference:
        base.update(_reference(m))
    del np
    return dict(
        n=n,
        seed=seed,
        ok=ok,
        time_s=dt,
        distance_m=dist,
        effort=effort,
        method=used,
        peak_mb=peak_mb,
        reason=reason,
        **base,
    )


def _whole_process_trial(args, limit_s: float) -> dict:
    """``args`` as ``_trial`` takes them, planned by a fresh ``gs plan`` process timed from outside."""
    import yaml

    from groundstation.mission import mission_to_dict
    from groundstation.planning.verify import verify_plan
    from groundstation.recording import read_plan_mcap
    from groundstation.scenarios import transition_mission

    n, seed, scaling, assign, method = args[:5]
    m = transition_mission(n, seed, duration_s=20.0 if scaling else None, density_per_m3=1.0 if scaling else None)
    if assign:
        m = replace(m, assign_goals=True)
    with tempfile.TemporaryDirectory(prefix="bench-transitions-") as tmp:
        mission_file, plan_file = Path(tmp) / "mission.yaml", Path(tmp) / "plan.mcap"
        mission_file.write_text(yaml.safe_dump(mission_to_dict(m), sort_keys=False))
        gs = str(Path(sys.executable).with_name("gs"))
        cmd = [gs, "plan", str(mission_file), "-o", str(plan_file), "--method", method]
        t0 = time.perf_counter()
        # as a user's shell runs it: byte-code caches written and read
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
        try:
            _, err = proc.communicate(timeout=limit_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            raise
        dt = time.perf_counter() - t0
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0  # the largest child so far
        row = dict(n=n, seed=seed, time_s=dt, peak_mb=peak_mb, reason="")
        if proc.returncode != 0:
            last = (err.strip().splitlines() or [f"exit {proc.returncode}"])[-1]
            return dict(row, ok=False, distance_m=float("nan"), effort=float("nan"), method="-", reason=last[:80])
        plan = read_plan_mcap(plan_file)
        return dict(
            row,
            ok=verify_plan(plan).ok,
            distance_m=_total_distance_m(plan),
            effort=plan.effort(),
            method=plan.stats.get("method", "-"),
        )


def _to_queue(args, queue) -> None:
    queue.put(_trial(args))


def _in_process(ctx, args, limit_s: float):
    """``_trial(args)`` in a fresh process of its own (not a pool's daemonic worker: the planner
    starts a worker process of its own on two cores, parallel.py), or None after ``limit_s``."""
    import queue as queue_module

    results = ctx.Queue()
    proc = ctx.Process(target=_to_queue, args=(args, results))
    proc.start()
    try:
        return results.get(timeout=limit_s)
    except queue_module.Empty:
        proc.kill()
        return None
    finally:
        proc.join()


def run(ns, trials, scaling, assign, method, time_limit_s, baseline=False, reference=0, whole=False):
    rows = []
    ctx = mp.get_context("spawn")
    for n in ns:
        results = []
        for seed in range(trials):
            limit_s = time_limit_s + REFERENCE_TIME_LIMIT_S * (seed < reference)
            args = (n, seed, scaling, assign, method, baseline, seed < reference)
            if whole:
                try:
                    result = _whole_process_trial(args, limit_s)
                except subprocess.TimeoutExpired:
                    result = None
            else:
                result = _in_process(ctx, args, limit_s)
            results.append(
                result
                if result is not None
                else dict(
                    n=n,
                    seed=seed,
                    ok=False,
                    time_s=time_limit_s,
                    distance_m=float("nan"),
                    effort=float("nan"),
                    method="timeout",
                    peak_mb=float("nan"),
                    reason=f"over {limit_s:g} s",
                )
            )
            r = results[-1]
            extra = (
                f" baseline {r['base_time_s']:.2f} s effort {r['effort']:.4f} / {r['base_effort']:.4f}"
                if "base_time_s" in r
                else ""
            )
            if "ref_time_s" in r:
                extra += (
                    f" centralised SCP {r['ref_time_s']:.2f} s effort {r['effort']:.4f} / {r['ref_effort']:.4f}"
                    f" distance {r['distance_m']:.2f} / {r['ref_distance_m']:.2f} m"
                )
            print(
                f"  N={n:4d} seed={seed:3d} {'ok  ' if r['ok'] else 'FAIL'} {r['time_s']:8.2f} s "
                f"{r['method']:>9} {r['reason']}{extra}",
                file=sys.stderr,
                flush=True,
            )
        good = [r for r in results if r["ok"]]
        times = sorted(r["time_s"] for r in results)
        p90 = times[min(len(times) - 1, int(round(0.9 * (len(times) - 1))))]
        rows.append(
            dict(
                n=n,
                trials=len(results),
                success=len(good) / len(results),
                median_s=statistics.median(times),
                p90_s=p90,
                max_s=times[-1],
                distance_m=statistics.mean(r["distance_m"] for r in good) if good else float("nan"),
                effort=statistics.mean(r["effort"] for r in good) if good else float("nan"),
                peak_mb=max(r["peak_mb"] for r in results if r["peak_mb"] == r["peak_mb"])
                if any(r["peak_mb"] == r["peak_mb"] for r in results)
                else float("nan"),
                methods=",".join(sorted({r["method"] for r in good})) or "-",
            )
        )
        both = [r for r in good if r.get("base_effort", float("nan")) == r.get("base_effort")]
        if baseline and both:
            rows[-1].update(
                base_median_s=statistics.median(r["base_time_s"] for r in results if "base_time_s" in r),
                time_ratio=statistics.median(r["time_s"] / r["base_time_s"] for r in both),
                effort_ratio=statistics.mean(r["effort"] / r["base_effort"] for r in both),
                effort_ratio_max=max(r["effort"] / r["base_effort"] for r in both),
                compared=len(both),
            )
        both = [r for r in good if r.get("ref_effort", float("nan")) == r.get("ref_effort")]
        if reference and both:
            rows[-1].update(
                ref_median_s=statistics.median(r["ref_time_s"] for r in both),
                ref_effort_ratio=statistics.mean(r["effort"] / r["ref_effort"] for r in both),
                ref_effort_ratio_max=max(r["effort"] / r["ref_effort"] for r in both),
                ref_distance_ratio=statistics.mean(r["distance_m"] / r["ref_distance_m"] for r in both),
                ref_distance_ratio_max=max(r["distance_m"] / r["ref_distance_m"] for r in both),
                ref_compared=len(both),
            )
    return rows


def formation_change(n: int, radius_m: float = 0.5, spacing_m: float = 1.5, seed: int = 0):
    """N vehicles from a square grid at 2 m to a ring of concentric circles at 5 m, goals listed
    in random order (interchangeable vehicles: ``assign_goals``). Spacing >= 2 sqrt(2) R."""
    import math

    import numpy as np

    from groundstation.mission import Limits, Mission, Vehicle

    side = int(math.ceil(math.sqrt(n)))
    starts = np.array([[(i % side - side / 2) * spacing_m, (i // side - side / 2) * spacing_m, 2.0] for i in range(n)])
    goals = []
    ring = 0
    while len(goals) < n:
        r = (ring + 1) * spacing_m
        count = max(1, int(2 * math.pi * r / spacing_m))
        for j in range(count):
            if len(goals) < n:
                th = 2 * math.pi * j / count
                goals.append([r * math.cos(th), r * math.sin(th), 5.0])
        ring += 1
    goals = np.array(goals)[np.random.default_rng(seed).permutation(n)]
    extent = np.abs(np.vstack([starts, goals])[:, :2]).max() + 3
    lim = Limits(
        position_min_m=np.array([-extent, -extent, 0.5]),
        position_max_m=np.array([extent, extent, 7.0]),
        velocity_max_mps=np.full(3, 8.0),
        acceleration_max_mps2=np.full(3, 4.0),
        jerk_max_mps3=np.full(3, 40.0),
    )
    return Mission(
        f"formation-{n}",
        20.0,
        radius_m,
        tuple(Vehicle(f"d{i}", starts[i], goals[i]) for i in range(n)),
        step_s=0.2,
        limits=lim,
        assign_goals=True,
    )


def formation_benchmark(ns) -> None:
    from groundstation.planning import plan_mission
    from groundstation.planning.verify import verify_plan

    print("| N | plan + verify s | verified | method | SCP iterations | effort | min separation m |")
    print("|---|---|---|---|---|---|---|")
    for n in ns:
        m = formation_change(n)
        t0 = time.perf_counter()
        plan = plan_mission(m)
        report = verify_plan(plan)
        dt = time.perf_counter() - t0
        print(
            f"| {n} | {dt:.2f} | {report.ok} | {plan.stats['method']} | {len(plan.stats['iterations']) - 1} | "
            f"{plan.effort():.2f} | {report.min_separation_m:.3f} |",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=None)
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--scaling", action="store_true", help="1 agent per m^3, T = 20 s")
    ap.add_argument("--assign", action="store_true", help="goals interchangeable (assign_goals)")
    ap.add_argument("--method", default="auto")
    ap.add_argument("--time-limit", type=float, default=300.0, help="seconds per trial")
    ap.add_argument(
        "--baseline",
        nargs="?",
        const="rows",
        default=None,
        choices=sorted(BASELINES),
        help="also plan every instance with a baseline of the joint SCP (BASELINES; "
        "default rows: without the working sets and the coarse start); print ratios",
    )
    ap.add_argument(
        "--reference",
        type=int,
        default=0,
        metavar="K",
        help="also plan the first K seeds with the centralised SCP (--method scp, the "
        "issue's effort and distance reference); print ratios",
    )
    ap.add_argument(
        "--whole-process",
        action="store_true",
        help="time a fresh `gs plan MISSION.yaml` process per instance from outside (what users meet)",
    )
    ap.add_argument(
        "--formation",
        type=int,
        nargs="+",
        default=None,
        help="formation change with assign_goals for these N (e.g. 100 1000)",
    )
    a = ap.parse_args()
    if a.formation:
        formation_benchmark(a.formation)
        return
    ns = a.n or ([50, 100, 200] if a.scaling else [4, 8, 12, 16, 20])
    if a.whole_process and (a.baseline or a.reference):
        ap.error("--whole-process times gs plan alone: no --baseline or --reference")
    rows = run(ns, a.trials, a.scaling, a.assign, a.method, a.time_limit, a.baseline, a.reference, a.whole_process)
    label = "1 agent/m^3, T = 20 s" if a.scaling else "4 m^3 cube, DMPC's durations"
    label += "; whole process: a fresh gs plan per instance, timed from outside" if a.whole_process else ""
    print(
        f"\nTransition benchmark ({label}; method {a.method}{', assign_goals' if a.assign else ''}; "
        f"{a.trials} seeded trials per N; time limit {a.time_limit:g} s per trial)\n"
    )
    print("| N | success | median s | p90 s | max s | mean total distance m | mean effort | peak MB | methods |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['n']} | {100 * r['success']:.0f}% | {r['median_s']:.2f} | {r['p90_s']:.2f} | {r['max_s']:.2f} | "
            f"{r['distance_m']:.2f} | {r['effort']:.3f} | {r['peak_mb']:.0f} | {r['methods']} |"
        )
    if a.baseline:
        print(
            f"\nAgainst the joint SCP baseline {a.baseline!r} ({BASELINES[a.baseline]}), same instances and run "
            "(time: median of per-instance ratios; effort: mean and max of ratios)\n"
        )
        print("| N | baseline median s | time ratio | effort ratio (mean) | effort ratio (max) | instances |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            if "time_ratio" in r:
                print(
                    f"| {r['n']} | {r['base_median_s']:.2f} | {r['time_ratio']:.2f} | "
                    f"{r['effort_ratio']:.4f} | {r['effort_ratio_max']:.4f} | {r['compared']} |"
                )
    if a.reference:
        print(
            "\nAgainst the centralised SCP (--method scp) on the first instances, same run "
            "(mean and max of the per-instance ratios)\n"
        )
        print(
            "| N | instances | centralised median s | effort ratio (mean) | effort ratio (max) "
            "| distance ratio (mean) | distance ratio (max) |"
        )
        print("|---|---|---|---|---|---|---|")
        for r in rows:
            if "ref_effort_ratio" in r:
                print(
                    f"| {r['n']} | {r['ref_compared']} | {r['ref_median_s']:.2f} | {r['ref_effort_ratio']:.4f} | "
                    f"{r['ref_effort_ratio_max']:.4f} | {r['ref_distance_ratio']:.4f} | "
                    f"{r['ref_distance_ratio_max']:.4f} |"
                )


if __name__ == "__main__":
    main()
