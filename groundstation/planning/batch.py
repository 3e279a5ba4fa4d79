"""Many plans at once: the missions and shows of one ``gs plan`` run as independent jobs.

A mission is one job; a show is one job per leg (``planning/show.py``). ``plan_all`` hands every
job of every input to an executor (``groundstation.executors``: this process, local worker
processes, or Ray tasks), collects the results as they come, stitches each show from its legs
and verifies it as a whole. A job is a pure function of its inputs (``run_job``): whichever
executor runs it, and however many processes it may use itself (``Job.workers``, for
``parallel.Pair``), it gives the same plan bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeAlias

from groundstation.errors import GroundstationError, InfeasibleError, InputError, LimitsInfeasibleError
from groundstation.mission import Mission
from groundstation.planning.duration import OnProbe, shortest_duration
from groundstation.planning.planner import plan_mission
from groundstation.planning.problem import OnIteration
from groundstation.planning.show import Leg, show_legs, stitch_show
from groundstation.show import AUTO_RESOLUTION_S, Show
from groundstation.trajectory import Plan


@dataclass(frozen=True)
class PlanOptions:
    """What ``gs plan`` was asked: the method and QP solver for every mission and leg, and
    whether each is planned at its shortest safe duration (``--auto-duration``; a show's
    ``transition_s: auto`` legs always are)."""

    method: str = "auto"
    solver: str = "osqp"
    auto_duration: bool = False


@dataclass(frozen=True)
class Job:
    """One planning problem: input ``key[0]``, leg ``key[1]`` (-1 for a mission)."""

    key: tuple[int, int]
    mission: Mission
    options: PlanOptions
    auto_duration: bool
    keep_step: bool  # a show's legs keep the show's step
    workers: int | None = None  # processes the planner may use itself (None: its default)


@dataclass
class JobResult:
    key: tuple[int, int]
    plan: Plan | None
    error: str | None = None
    exit_code: int = 0  # of the error: 3 no safe plan, 2 bad input
    limits: bool = False  # the limits alone rule the move out (LimitsInfeasibleError)
    seconds: float = 0.0


@dataclass(frozen=True)
class Progress:
    """Callbacks for a job planned in this process: ``iteration(entry)`` after every SCP
    iteration, ``probe(duration_s, ok, message)`` after every duration tried (auto duration)."""

    iteration: OnIteration | None = None
    probe: OnProbe | None = None


def run_job(job: Job, progress: Progress | None = None) -> JobResult:
    """Plan one job; errors a user can meet come back in the result (they cross processes as
    text: our exceptions carry fields that pickling would lose)."""
    t0 = time.perf_counter()
    opt = job.options
    progress = progress or Progress()

    def plan_fn(mission: Mission) -> Plan:
        return plan_mission(
            mission,
            solver=opt.solver,
            method=opt.method,
            workers=job.workers,
            progress=None if job.auto_duration else progress.iteration,
        )

    try:
        if job.auto_duration:
            _, plan = shortest_duration(
                job.mission, plan_fn, resolution_s=AUTO_RESOLUTION_S, keep_step=job.keep_step, progress=progress.probe
            )
        else:
            plan = plan_fn(job.mission)
    except GroundstationError as e:
        return JobResult(
            job.key, None, str(e), e.exit_code, isinstance(e, LimitsInfeasibleError), time.perf_counter() - t0
        )
    return JobResult(job.key, plan, seconds=time.perf_counter() - t0)


@dataclass
class Outcome:
    """What became of one input: its plan, or the error that stopped it."""

    source: str
    item: Mission | Show
    plan: Plan | None = None
    error: GroundstationError | None = None
    seconds: float = 0.0  # planning time of its jobs, summed
    legs: list[JobResult] = field(default_factory=list)


def _planned(result: JobResult) -> Plan:
    """The plan of a job that succeeded (``run_job`` leaves ``plan`` None only with an ``error``)."""
    assert result.plan is not None, f"job {result.key} has neither a plan nor an error"
    return result.plan


class Executor(Protocol):
    """Where the jobs run (``groundstation.executors``: this process, local worker processes or
    Ray tasks): ``run`` yields ``fn(job, progress)`` of every job, in any order, as each ends."""

    def run(
        self, fn: Callable[[Job, Progress | None], JobResult], jobs: list[Job], progress: Progress | None = None
    ) -> Iterable[JobResult]: ...


#: Called as each job ends: ``(outcome_index, job_result)``.
OnResult: TypeAlias = Callable[[int, JobResult], None]


def jobs_for(index: int, item: Mission | Show, options: PlanOptions) -> tuple[list[Job], list[Leg]]:
    """The jobs of one input: the mission itself, or each leg of the show."""
    if isinstance(item, Show):
        legs = show_legs(item)
        return [
            Job((index, leg.index), leg.mission, options, leg.auto_duration or options.auto_duration, True)
            for leg in legs
        ], legs
    return [Job((index, -1), item, options, options.auto_duration, False)], []


def plan_all(
    sources: list[str],
    items: list[Mission | Show],
    options: PlanOptions,
    executor: Executor,
    on_result: OnResult | None = None,
    progress: Progress | None = None,
) -> list[Outcome]:
    """Plan every input on ``executor`` (``executors.py``); ``on_result(outcome_index, job_result)``
    is called as each job ends. Shows are stitched and verified once all their legs are in.
    ``progress`` is used only where a job runs in this process."""
    from groundstation.planning.verify import verify_plan

    jobs: list[Job] = []
    legs: dict[int, list[Leg]] = {}
    for index, item in enumerate(items):
        item_jobs, item_legs = jobs_for(index, item, options)
        jobs += item_jobs
        legs[index] = item_legs
    results: dict[tuple[int, int], JobResult] = {}
    for result in executor.run(run_job, jobs, progress):
        results[result.key] = result
        if on_result is not None:
            on_result(result.key[0], result)
    outcomes: list[Outcome] = []
    for index, (source, item) in enumerate(zip(sources, items)):
        mine = [results[j.key] for j in jobs if j.key[0] == index]
        outcome = Outcome(source, item, seconds=sum(r.seconds for r in mine), legs=mine)
        failed = [r for r in mine if r.error is not None]
        if failed:
            outcome.error = _error(item, failed[0], legs[index])
        elif isinstance(item, Show):
            plan = stitch_show(item, legs[index], [_planned(r) for r in mine], _show_stats(options, legs[index], mine))
            t_verify = time.perf_counter()
            report = verify_plan(plan)
            plan.stats["verify_time_s"] = time.perf_counter() - t_verify  # the whole show, as gs check does
            if report.ok:
                plan.stats["min_separation_m"] = report.min_separation_m
                outcome.plan = plan
            else:
                outcome.error = InfeasibleError(
                    "the stitched show failed verification: " + "; ".join(report.violations[:3])
                )
        else:
            outcome.plan = mine[0].plan
        outcomes.append(outcome)
    return outcomes


def _error(item: Mission | Show, result: JobResult, legs: list[Leg]) -> GroundstationError:
    """The error of a failed job, as the exception its exit code means; for a show's leg it
    names the formation, the leg and where it comes from."""
    message = result.error
    if isinstance(item, Show):
        leg = legs[result.key[1]]
        before = "the starts" if leg.index == 0 else f"formation {item.formations[leg.index - 1].name!r}"
        message = f"formation {leg.formation!r} (leg {leg.index + 1} of {len(legs)}, from {before}): {message}"
    if result.exit_code == 3:
        return (LimitsInfeasibleError if result.limits else InfeasibleError)(message)
    if result.exit_code == 2:
        return InputError(message)
    error = GroundstationError(message)
    error.exit_code = result.exit_code
    return error


def _show_stats(options: PlanOptions, legs: list[Leg], results: list[JobResult]) -> dict[str, Any]:
    """A show plan's ``stats``: per leg the method, duration, time, iterations and effort."""
    per_leg = []
    for leg, r in zip(legs, results):
        plan = _planned(r)
        s = plan.stats
        per_leg.append(
            {
                "formation": leg.formation,
                "method": s.get("method"),
                "solver": s.get("solver"),
                "duration_s": plan.duration_s,
                "auto_duration": leg.auto_duration or options.auto_duration,
                "solve_time_s": r.seconds,
                "iterations": s.get("iterations", []),
                "converged": s.get("converged"),
                "effort": plan.effort(),
                "min_separation_m": s.get("min_separation_m"),
                "fallbacks": s.get("fallbacks", []),
            }
        )
    return {
        "solver": options.solver,
        "method": "show",
        "legs": per_leg,
        "iterations": [],
        "solve_time_s": sum(r.seconds for r in results),
    }


def plan_one(item: Mission | Show, options: PlanOptions, executor: Executor) -> Plan:
    """The verified plan of one mission or show (a show's legs on ``executor``); raises the
    error that stopped it (exit 2 or 3)."""
    outcome = plan_all([item.name], [item], options, executor)[0]
    if outcome.error is not None:
        raise outcome.error
    assert outcome.plan is not None  # an outcome without an error has its plan
    return outcome.plan
