"""Two pieces of planning work at once, on the machine's second core.

The decoupled pass and the block refinement plan their units (vehicles, blocks) against the
others' current plans. Taken in twos, both units of a pair are planned against the plans from
before the pair (a Jacobi step inside the Gauss-Seidel pass), which makes the two independent:
one runs in a forked worker process while this process runs the other. The caller then checks
the two new plans against each other and redoes the second where they collide, so the result is
as safe as one unit at a time.

The semantics do not depend on the machine: without a second core (or without ``fork``, or in a
daemonic process, which may not start processes) the two run one after the other in this
process, on the same inputs, with the same result. Threads would
not help: PIQP and OSQP hold the GIL while they solve (docs/planner.md, "Choices").
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    from concurrent.futures import Executor

#: What the two calls of ``Pair.run`` return.
R = TypeVar("R")


def default_workers() -> int:
    """Two where this process may run on two cores or more, else one."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return min(2, cores)


class Pair:
    """``Pair(workers)``: ``run(fn, a, b)`` returns ``(fn(*a), fn(*b))``, the first in a worker
    process when ``workers >= 2``; use as a context manager (the worker exits at the end)."""

    def __init__(self, workers: int | None = None) -> None:
        workers = default_workers() if workers is None else workers
        self._pool: Executor | None = None
        # a daemonic process (a multiprocessing.Pool's worker) may not start processes of its own
        if workers >= 2 and "fork" in mp.get_all_start_methods() and not mp.current_process().daemon:
            # forked: the worker starts with the modules (numpy, the solvers) already imported;
            # concurrent.futures only here: a plan that never pairs (the joint SCP) needs none of it
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("fork"))

    def run(self, fn: Callable[..., R], first_args: tuple[object, ...], second_args: tuple[object, ...]) -> tuple[R, R]:
        """Both calls' results; an exception in either is raised here, after both have ended."""
        if self._pool is None:
            return fn(*first_args), fn(*second_args)
        future = self._pool.submit(fn, *first_args)
        try:
            second = fn(*second_args)
        finally:
            first = future.result()
        return first, second

    def __enter__(self) -> Pair:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown()
