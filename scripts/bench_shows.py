#!/usr/bin/env python3
"""Show planning benchmark: whole ``gs plan`` processes timed from outside, not a test.

Every figure is one ``gs plan SHOW.yaml`` process as a user runs it (interpreter start-up, loading,
the legs, stitching and verifying, writing the MCAP plan, the summary), timed by wall clock from
this script, with the peak resident memory of the process tree's largest process
(``os.wait4``'s ``ru_maxrss``: ``gs`` and its forked workers; Ray's workers are the cluster's,
not counted). The shows are generated (``groundstation.scenarios``) and written as YAML
(``scripts/make_missions.show_yaml``) into a temporary folder first.

Rows (sizes of the full run; ``--quick``: small ones, a smoke run of a minute or two):

a. ``formation_show(200)``: 200 vehicles from the ground grid to rings, sphere, helix and heart,
   free assignment, 20 s transitions, ``--workers 2``; target under 60 s.
b. ``formation_show(1000)``, the same four formations, ``--workers 2``; target under 300 s.
c. parallel efficiency: ``ring_swap_show(24, 12)``, twelve legs that cost the same (each the
   24-vehicle antipodal swap, turned: real SCP work, ~2-3 s a leg), ``--workers 1`` and
   ``--workers 2``, ``--repeat`` times each, alternating, the best of each counts (the machine's
   other load only adds time); target speed-up >= 1.6.
d. Ray: the same show with ``--ray ADDRESS`` on a local 2-CPU cluster this script starts
   (``ray start --head --num-cpus 2 --block`` in a process group of its own, ended by its group
   id at the end: ``ray stop`` would stop every Ray process on the machine), after one warm-up
   run of a 4-vehicle show on it (the cluster finishes starting), against ``--workers 2`` run
   alternately with it while the cluster is up (best of ``--repeat`` each); target within
   1.25x. And the plans of ``--workers 1``, ``--workers 2`` and ``--ray`` are identical
   (``gs export PLAN --format json``, byte for byte). Skipped, with how to install it, when the
   venv has no Ray.
e. effort per leg equal to planning that leg alone as a mission (``mission_to_dict`` of
   ``show_legs``' leg written as a file, ``gs plan`` with the same ``--method``): row c's show,
   and in the full run missions/show_100.yaml as make_missions.py writes it.

    python3 scripts/bench_shows.py                 # the full run (about 12 minutes on 2 cores)
    python3 scripts/bench_shows.py --quick         # small sizes
    python3 scripts/bench_shows.py --rows c d      # some rows only
    python3 scripts/bench_shows.py --keep /tmp/b   # keep the shows, plans and logs there

The machine's other load shows in the timings: treat them as indicative.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
try:
    import numpy  # noqa: F401
except ImportError:  # run with a python3 without the project's dependencies: use the venv's
    venv_python = REPO / ".venv" / "bin" / "python"
    if venv_python.exists() and Path(sys.executable).resolve() != venv_python.resolve():
        os.execv(str(venv_python), [str(venv_python), *sys.argv])
    raise

sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "scripts"))

from make_missions import show_100, show_yaml  # noqa: E402

from groundstation.mission import mission_to_dict  # noqa: E402
from groundstation.planning.show import show_legs  # noqa: E402
from groundstation.scenarios import DEFAULT_SHOW_SHAPES, formation_show, ring_swap_show  # noqa: E402

FULL = dict(a=200, b=1000, swap=(24, 12))
QUICK = dict(a=40, b=100, swap=(16, 4))
TARGET_A_S, TARGET_B_S, TARGET_SPEEDUP, TARGET_RAY_RATIO = 60.0, 300.0, 1.6, 1.25
#: relative tolerance on a leg's effort planned in the show and alone (they are the same plan)
EFFORT_RTOL = 1e-9


def _bin(name: str) -> str:
    """``name`` from the venv this script's interpreter belongs to, else the repository's venv."""
    for folder in (Path(sys.executable).parent, REPO / ".venv" / "bin"):
        if (folder / name).exists():
            return str(folder / name)
    found = shutil.which(name)
    if found is None:
        raise SystemExit(f"bench_shows: no {name} executable (is the venv at {REPO / '.venv'}?)")
    return found


@dataclass
class Run:
    args: list[str]
    wall_s: float
    peak_mb: float
    returncode: int
    stdout: str
    stderr: str
    doc: dict = field(default_factory=dict)  # --json output

    def check(self) -> Run:
        if self.returncode != 0:
            tail = "\n".join(self.stderr.strip().splitlines()[-5:])
            raise RuntimeError(f"{' '.join(self.args)} exited {self.returncode}:\n{tail}")
        return self


def run(args: list[str], logs: Path, label: str, timeout_s: float) -> Run:
    """One process, timed from outside: wall clock and ``wait4``'s peak resident set; stdout and
    stderr into ``logs/label.out`` and ``.err``."""
    out_path, err_path = logs / f"{label}.out", logs / f"{label}.err"
    with open(out_path, "wb") as out, open(err_path, "wb") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(args, stdout=out, stderr=err)
        timer = threading.Timer(timeout_s, proc.kill)
        timer.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            timer.cancel()
        wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    r = Run(
        args,
        wall,
        usage.ru_maxrss / 1024.0,
        proc.returncode,
        out_path.read_text(errors="replace"),
        err_path.read_text(errors="replace"),
    )
    if "--json" in args and r.returncode == 0:
        r.doc = json.loads(r.stdout)
    print(f"  {label}: {wall:.2f} s, peak {r.peak_mb:.0f} MB, exit {r.returncode}", file=sys.stderr, flush=True)
    return r


class Bench:
    def __init__(self, folder: Path, method: str, timeout_s: float):
        self.folder = folder
        self.logs = folder / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.method = method
        self.timeout_s = timeout_s
        self.gs = _bin("gs")
        self.rows: list[dict] = []

    def write_show(self, show, comment: str) -> Path:
        path = self.folder / f"{show.name}.yaml"
        path.write_text(show_yaml(show, comment), encoding="utf-8")
        return path

    def plan(self, path: Path, label: str, *executor: str) -> Run:
        out = self.folder / f"{label}.mcap"
        return run(
            [self.gs, "plan", str(path), "-o", str(out), "--method", self.method, "--json", *executor],
            self.logs,
            label,
            self.timeout_s,
        ).check()

    def export_digest(self, label: str) -> str:
        r = subprocess.run(
            [self.gs, "export", str(self.folder / f"{label}.mcap"), "--format", "json"], capture_output=True, check=True
        )
        return hashlib.sha256(r.stdout).hexdigest()

    def row(
        self,
        key: str,
        what: str,
        measured: str,
        target: str,
        met: bool | None,
        ratio: str = "-",
        peak_mb: float | None = None,
        notes: str = "",
    ) -> None:
        self.rows.append(
            dict(
                key=key,
                what=what,
                measured=measured,
                target=target,
                met="-" if met is None else ("yes" if met else "NO"),
                ratio=ratio,
                peak=f"{peak_mb:.0f}" if peak_mb is not None else "-",
                notes=notes,
            )
        )
        print(f"{key} {what}: {measured} (target {target}) {self.rows[-1]['met']}", file=sys.stderr, flush=True)


def _legs_s(r: Run) -> list[float]:
    return [f["solve_time_s"] for f in r.doc.get("formations", [])]


def _legs_note(r: Run) -> str:
    legs = _legs_s(r)
    return (
        f"{len(legs)} legs, {sum(legs):.1f} s planning in all (each {min(legs):.1f}-{max(legs):.1f} s), "
        f"min separation {r.doc['totals']['min_separation_m']:.3f} m (R {r.doc['totals']['radius_m']:g})"
    )


def big_show(b: Bench, key: str, n: int, target_s: float, baseline: Run | None = None) -> Run:
    show = formation_show(n, DEFAULT_SHOW_SHAPES, name=f"show-{n}")
    path = b.write_show(show, f"bench_shows.py row {key}: formation_show({n}), {', '.join(DEFAULT_SHOW_SHAPES)}")
    print(f"{key}: {n} vehicles, {len(show.formations)} formations", file=sys.stderr, flush=True)
    r = b.plan(path, f"{key}-show-{n}-w2", "--workers", "2")
    legs_wall = sum(_legs_s(r)) / 2
    ratio = f"{r.wall_s / legs_wall:.2f}x the legs' planning (sum / 2 workers, {legs_wall:.1f} s)"
    if baseline is not None:
        ratio += f"; {r.wall_s / baseline.wall_s:.2f}x row a for {n / len(baseline.doc['vehicles']):g}x vehicles"
    b.row(
        key,
        f"{n} vehicles, 4 formations (free, 20 s), --workers 2: whole process",
        f"{r.wall_s:.1f} s",
        f"< {target_s:g} s",
        r.wall_s < target_s,
        ratio,
        r.peak_mb,
        _legs_note(r),
    )
    return r


def _best(runs: list[Run]) -> Run:
    """The fastest of repeated runs (the machine's other load only ever adds time)."""
    return min(runs, key=lambda r: r.wall_s)


def _walls(runs: list[Run]) -> str:
    return "/".join(f"{r.wall_s:.1f}" for r in runs) + " s"


def swap_rows(b: Bench, n: int, swaps: int, want_ray: bool, repeat: int) -> tuple[Path, Run, dict]:
    show = ring_swap_show(n, swaps)
    path = b.write_show(show, f"bench_shows.py rows c-e: ring_swap_show({n}, {swaps})")
    print(f"c: {n} vehicles, {swaps} equal legs, {repeat} runs each, alternating", file=sys.stderr, flush=True)
    w1s, w2s = [], []
    for k in range(repeat):
        w1s.append(b.plan(path, f"c-swap-w1-{k + 1}", "--workers", "1"))
        w2s.append(b.plan(path, f"c-swap-w2-{k + 1}", "--workers", "2"))
    w1, w2 = _best(w1s), _best(w2s)
    speedup = w1.wall_s / w2.wall_s
    b.row(
        "c",
        f"parallel efficiency, {n} vehicles x {swaps} equal legs: --workers 1 / --workers 2 (best of {repeat} each)",
        f"{speedup:.2f}x",
        f">= {TARGET_SPEEDUP:g}x",
        speedup >= TARGET_SPEEDUP,
        f"--workers 1 {_walls(w1s)} (baseline), --workers 2 {_walls(w2s)}",
        max(r.peak_mb for r in w1s + w2s),
        _legs_note(w1),
    )
    digests = {f"--workers 1 run {k + 1}": b.export_digest(f"c-swap-w1-{k + 1}") for k in range(repeat)}
    digests.update({f"--workers 2 run {k + 1}": b.export_digest(f"c-swap-w2-{k + 1}") for k in range(repeat)})
    if want_ray:
        try:
            ray_row(b, path, digests, repeat)
        except Exception as e:  # noqa: BLE001 - reported as a row; the other rows still run
            print(f"d: failed: {e}", file=sys.stderr, flush=True)
            b.row("d", "FAILED", str(e).splitlines()[0][:200], "-", False)
    same = len(set(digests.values())) == 1
    kinds = sorted({k.split(" run")[0] for k in digests})
    b.row(
        "d2",
        f"plans identical (gs export --format json, sha256) across {', '.join(kinds)} ({len(digests)} plans)",
        "identical" if same else "DIFFER",
        "identical",
        same,
        "-",
        None,
        f"sha256 {next(iter(digests.values()))[:16]}... for all"
        if same
        else ", ".join(f"{k} {v[:12]}" for k, v in digests.items()),
    )
    return path, w1, digests


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_installed() -> bool:
    return subprocess.run([_bin("python"), "-c", "import ray"], capture_output=True).returncode == 0


def ray_row(b: Bench, path: Path, digests: dict, repeat: int) -> None:
    port = _free_port()
    temp = Path(tempfile.mkdtemp(prefix="rb", dir="/tmp"))  # short: Ray's socket paths must fit
    print(f"d: starting a local Ray cluster (2 CPUs, port {port})", file=sys.stderr, flush=True)
    # Ray 2.5x and later clusters use token authentication: the head and our gs clients (which
    # inherit this environment) read the same token file
    token = temp / "auth_token"
    token.write_text(secrets.token_hex(32))
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    head = subprocess.Popen(
        [
            _bin("ray"),
            "start",
            "--head",
            "--num-cpus",
            "2",
            "--port",
            str(port),
            "--include-dashboard=false",
            "--block",
            "--temp-dir",
            str(temp),
        ],
        stdout=open(b.logs / "ray-head.out", "wb"),
        stderr=open(b.logs / "ray-head.err", "wb"),
        start_new_session=True,
    )
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                if head.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the Ray head did not start (see {b.logs / 'ray-head.err'})") from None
                time.sleep(0.5)
        # a warm-up first (a 4-vehicle, 2-leg show, not in the ratio): the cluster finishes
        # starting (its raylet, agents and prestarted workers take seconds of CPU after the GCS
        # answers), as a cluster a user plans on would have; it shows Ray's fixed cost per run
        tiny = b.write_show(ring_swap_show(4, 2, name="ray-warm-up"), "bench_shows.py row d: warm-up")
        warm = b.plan(tiny, "d-warm-up-ray", "--ray", address)
        warm_w2 = b.plan(tiny, "d-warm-up-w2", "--workers", "2")
        # --workers 2 again beside each Ray run, the idle cluster's load on both
        w2s, rays = [], []
        for k in range(repeat):
            w2s.append(b.plan(path, f"d-swap-w2-{k + 1}", "--workers", "2"))
            rays.append(b.plan(path, f"d-swap-ray-{k + 1}", "--ray", address))
            digests[f"--ray run {k + 1}"] = b.export_digest(f"d-swap-ray-{k + 1}")
        w2, r = _best(w2s), _best(rays)
        ratio = r.wall_s / w2.wall_s
        b.row(
            "d",
            f"Ray (local 2-CPU cluster) / --workers 2, the same show (best of {repeat} each, "
            "alternating, the cluster up for both)",
            f"{ratio:.2f}x",
            f"<= {TARGET_RAY_RATIO:g}x",
            ratio <= TARGET_RAY_RATIO,
            f"--ray {_walls(rays)}, --workers 2 {_walls(w2s)} (baseline)",
            r.peak_mb,
            _legs_note(r) + f"; peak: the driver only; a 4-vehicle 2-leg show (the warm-up run "
            f"first, not in the ratio): --ray {warm.wall_s:.1f} s, --workers 2 {warm_w2.wall_s:.1f} s",
        )
    finally:
        _stop_cluster(head)
        shutil.rmtree(temp, ignore_errors=True)


def _stop_cluster(head: subprocess.Popen) -> None:
    """End the cluster this script started: its process group (``start_new_session``), by id."""
    for sig, wait_s in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
        try:
            os.killpg(head.pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            try:
                os.killpg(head.pid, 0)
            except ProcessLookupError:
                head.poll()
                return
            head.poll()  # reap the head itself
            time.sleep(0.2)


def effort_rows(b: Bench, key: str, label: str, show, path: Path, show_run: Run | None) -> None:
    """Each leg of ``show`` planned alone as a mission, its effort against the show's."""
    slug = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)  # for file names
    if show_run is None:
        show_run = b.plan(path, f"{key}-{slug}-show", "--workers", "2")
    ratios = []
    alone_s = []
    for leg in show_legs(show):
        leg_path = b.folder / f"{slug}-leg{leg.index + 1}.yaml"
        leg_path.write_text(json.dumps(mission_to_dict(leg.mission)), encoding="utf-8")  # YAML is JSON's superset
        r = b.plan(leg_path, f"{key}-{slug}-leg{leg.index + 1}-alone")
        alone_s.append(r.wall_s)
        ratios.append(show_run.doc["formations"][leg.index]["effort"] / r.doc["totals"]["effort"])
    worst = max(abs(x - 1.0) for x in ratios)
    b.row(
        key,
        f"effort per leg, {label}: in the show / alone as a mission ({len(ratios)} legs)",
        f"max deviation of the ratio from 1: {worst:.1e}",
        f"<= {EFFORT_RTOL:g}",
        worst <= EFFORT_RTOL,
        (f"every ratio {ratios[0]:.9f}" if len(set(ratios)) == 1 else "ratios " + " ".join(f"{x:.9f}" for x in ratios)),
        None,
        f"legs alone {sum(alone_s):.1f} s whole-process in all, the show {show_run.wall_s:.1f} s",
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes: a smoke run of a minute or two")
    ap.add_argument("--rows", nargs="+", default=list("abcde"), choices=list("abcde"))
    ap.add_argument("--method", default="auto", help="gs plan --method for every run (default auto)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per gs process")
    ap.add_argument(
        "--repeat",
        type=int,
        default=None,
        help="runs of each configuration in rows c and d, alternating; the best counts (default 2, 1 with --quick)",
    )
    ap.add_argument("--keep", default=None, metavar="DIR", help="write shows, plans and logs here and keep them")
    a = ap.parse_args()
    sizes = QUICK if a.quick else FULL
    a.repeat = max(1, a.repeat or (1 if a.quick else 2))
    folder = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="bench_shows_"))
    folder.mkdir(parents=True, exist_ok=True)
    b = Bench(folder, a.method, a.timeout)
    t0 = time.perf_counter()
    notes = []

    def guarded(key: str, fn, *args):
        """``fn(*args)``; a failure becomes a row of its own (the other rows still run)."""
        try:
            return fn(*args)
        except Exception as e:  # noqa: BLE001 - a benchmark reports, it does not stop
            print(f"{key}: failed: {e}", file=sys.stderr, flush=True)
            b.row(key, "FAILED", str(e).splitlines()[0][:200], "-", False)
            return None

    try:
        base = guarded("a", big_show, b, "a", sizes["a"], TARGET_A_S) if "a" in a.rows else None
        if "b" in a.rows:
            guarded("b", big_show, b, "b", sizes["b"], TARGET_B_S, base)
        swap_path = w1 = None
        n, swaps = sizes["swap"]
        if set(a.rows) & set("cde"):
            want_ray = "d" in a.rows and _ray_installed()
            if "d" in a.rows and not want_ray:
                notes.append(
                    f"Ray row skipped: the venv has no Ray; install it with {_bin('pip')} install 'ray[default]'"
                )
                print(notes[-1], file=sys.stderr)
            swap_path, w1, _ = guarded("c", swap_rows, b, n, swaps, want_ray, a.repeat) or (None, None, None)
        if "e" in a.rows and swap_path is not None:
            guarded("e", effort_rows, b, "e", f"ring_swap_show({n}, {swaps})", ring_swap_show(n, swaps), swap_path, w1)
        if "e" in a.rows and not a.quick:
            show = show_100()
            path = b.write_show(show, "missions/show_100.yaml, as scripts/make_missions.py writes it")
            guarded("e2", effort_rows, b, "e2", "missions/show_100.yaml", show, path, None)
    finally:
        if not a.keep:
            shutil.rmtree(folder, ignore_errors=True)
    print(
        f"\nShow benchmark ({'quick' if a.quick else 'full'} run, method {a.method}; whole gs plan processes, "
        f"wall clock from outside, peak = largest process of gs and its forked workers; "
        f"{os.cpu_count()} cores; {time.perf_counter() - t0:.0f} s in all)\n"
    )
    print("| row | what | measured | target | met | against the baseline (same run) | peak MB | notes |")
    print("|---|---|---|---|---|---|---|---|")
    for r in b.rows:
        print(
            f"| {r['key']} | {r['what']} | {r['measured']} | {r['target']} | {r['met']} | {r['ratio']} | "
            f"{r['peak']} | {r['notes']} |"
        )
    for note in notes:
        print(f"\n{note}")
    if a.quick:
        print("\n(--quick: small sizes; the targets are those of the full run)")
    return 0 if all(r["met"] != "NO" for r in b.rows) else 1


if __name__ == "__main__":
    sys.exit(main())
