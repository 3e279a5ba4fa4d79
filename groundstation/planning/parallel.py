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
import signal
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import TypeVar

#: What the two calls of ``Pair.run`` return.
R = TypeVar("R")


def default_workers() -> int:
    """Two where this process may run on two cores or more, else one."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return min(2, cores)


def _serve(conn: Connection, parent_end: Connection) -> None:
    """The worker's loop: call each ``(fn, args)`` that arrives and send back ``(True, result)``
    or ``(False, exception)``, until ``None`` arrives or the pipe closes. ``parent_end``, the
    pipe's other end, came with the fork and is closed first: otherwise this process would hold it
    open itself and never see the pipe close when the parent dies (killed, say), and would wait
    forever. Ctrl-C is the parent's to handle (it waits for the call in hand, then stops the
    worker): ignored here, so the worker prints no traceback of its own."""
    parent_end.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        fn, args = job
        try:
            reply = (True, fn(*args))
        except Exception as error:  # noqa: BLE001 - raised again in the parent, by Pair.run
            reply = (False, error)
        conn.send(reply)


class Pair:
    """``Pair(workers)``: ``run(fn, a, b)`` returns ``(fn(*a), fn(*b))``, the first in a worker
    process when ``workers >= 2``; use as a context manager (the worker exits at the end).

    The worker is forked once, with the modules (numpy, the solvers) already imported, and takes
    its calls through a pipe. ``run`` writes the call to the pipe itself before it starts the
    second: the worker starts 0.3-0.5 ms later. Through a ``ProcessPoolExecutor`` the call was
    pickled and sent by the executor's threads, which wait for this thread's solver calls to let
    go of the GIL: 2.0-2.2 ms a call on the 64-swap's sweeps (docs/performance.md, "Seventh pass")."""

    def __init__(self, workers: int | None = None) -> None:
        workers = default_workers() if workers is None else workers
        self._conn: Connection | None = None
        self._process: mp.process.BaseProcess | None = None
        # a daemonic process (a multiprocessing.Pool's worker) may not start processes of its own
        if workers >= 2 and "fork" in mp.get_all_start_methods() and not mp.current_process().daemon:
            context = mp.get_context("fork")
            self._conn, child = context.Pipe()
            self._process = context.Process(target=_serve, args=(child, self._conn), daemon=True)
            self._process.start()
            child.close()

    def run(self, fn: Callable[..., R], first_args: tuple[object, ...], second_args: tuple[object, ...]) -> tuple[R, R]:
        """Both calls' results; an exception in either is raised here, after both have ended."""
        if self._conn is None:
            return fn(*first_args), fn(*second_args)
        self._conn.send((fn, first_args))
        try:
            second = fn(*second_args)
        finally:
            try:
                ok, first = self._conn.recv()
            except EOFError:
                raise RuntimeError("the planning worker process ended without an answer") from None
        if not ok:
            raise first
        return first, second

    def __enter__(self) -> Pair:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._conn is not None and self._process is not None:
            try:
                self._conn.send(None)
            except OSError:  # the worker is gone already
                pass
            self._process.join()
            self._conn.close()
