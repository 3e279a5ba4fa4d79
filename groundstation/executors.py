"""Where ``gs plan``'s jobs run: this process, local worker processes, or a Ray cluster.

Each executor has one method, ``run(fn, jobs, progress)``, which yields ``fn(job)`` for every
job as the jobs finish (in any order), and ``parallel``, how many jobs it runs at once. Jobs are
pure (``planning/batch.run_job``), so the executor changes when a plan is ready, never what it is.

- ``InProcess``: one after the other, here (``--workers 1``, or a single job); the only one that
  passes ``progress`` (the per-iteration lines) on.
- ``LocalPool``: ``--workers N`` forked worker processes (fork: they start with numpy and the
  solvers already imported). A job may use ``N // jobs running`` processes itself
  (``parallel.Pair``), so ``--workers N`` bounds the processes planning at once.
- ``RayCluster``: ``--ray ADDRESS``, as ``ray.init`` takes it (``auto``, ``HOST:PORT``,
  ``ray://HOST:10001``, or ``local`` to start a cluster of ``--workers`` CPUs for this run);
  one Ray task of one CPU per job. Ray is an optional extra (``pip install 'groundstation[ray]'``)
  and the cluster's nodes must have groundstation installed, at the same version.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any

from groundstation.errors import InputError


def core_count() -> int:
    """Cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


class InProcess:
    """Every job here, one after the other."""

    parallel = 1

    def __init__(self, workers: int | None = None):
        self.workers = workers  # what each job may use itself

    def run(self, fn, jobs, progress=None):
        for job in jobs:
            yield fn(replace(job, workers=self.workers), progress)

    def close(self) -> None:
        pass


class LocalPool:
    """``workers`` forked processes; with fewer than two jobs, the job runs here instead."""

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self.parallel = self.workers

    def run(self, fn, jobs, progress=None):
        jobs = list(jobs)
        running = min(self.workers, len(jobs))
        if running > 1:  # imported here: a one-job run never pays for multiprocessing
            import multiprocessing as mp
            from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
        if running <= 1 or "fork" not in mp.get_all_start_methods():
            yield from InProcess(self.workers).run(fn, jobs, progress)
            return
        inner = max(1, self.workers // running)
        pool = ProcessPoolExecutor(max_workers=running, mp_context=mp.get_context("fork"))
        try:
            pending = {pool.submit(fn, replace(job, workers=inner)) for job in jobs}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    yield future.result()
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        pass


def _reachable(address: str, timeout_s: float = 3.0) -> str | None:
    """Why nothing answers at ``HOST:PORT`` or ``ray://HOST:PORT`` (None: something does; other
    forms, ``auto`` and ``local``, are left to Ray)."""
    import socket

    rest = address[len("ray://") :] if address.startswith("ray://") else address
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit():
        return None
    try:
        with socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout=timeout_s):
            return None
    except OSError as e:
        return e.strerror or str(e) or type(e).__name__


class RayCluster:
    """Each job a Ray task (``num_cpus=1``) on the cluster at ``address``."""

    def __init__(self, address: str, workers: int):
        try:
            import ray
        except ImportError:
            raise InputError(
                "--ray: Ray is not installed; install the extra: pip install 'groundstation[ray]'"
            ) from None
        self._ray = ray
        why = _reachable(address)
        if why is not None:
            raise InputError(f"--ray {address}: no Ray cluster answers there ({why})")
        kwargs: dict[str, Any] = dict(log_to_driver=False, logging_level="ERROR", configure_logging=True)
        if address == "local":
            kwargs.update(num_cpus=max(1, int(workers)), include_dashboard=False)
        try:
            ray.init(address=address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError, SystemExit) as e:
            first = str(e).splitlines()[0] if str(e) else type(e).__name__
            if "token" in first.lower() and "authentication" in first.lower():
                # Ray >= 2.5x clusters use token authentication by default (docs/shows.md, "Ray")
                raise InputError(f"--ray {address}: the cluster refused this client ({first})") from None
            raise InputError(f"--ray {address}: no Ray cluster answers there ({first})") from None
        self.parallel = max(1, int(ray.cluster_resources().get("CPU", 1)))

    def run(self, fn, jobs, progress=None):
        ray = self._ray
        task = ray.remote(num_cpus=1, max_retries=0)(fn)
        pending = [task.remote(replace(job, workers=1)) for job in jobs]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    yield ray.get(ref)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        self._ray.shutdown()


def open_executor(workers: int | None = None, ray_address: str | None = None):
    """The executor for ``--workers`` / ``--ray`` (``InputError`` for a bad value or a Ray address
    where no cluster answers)."""
    if workers is not None and workers < 1:
        raise InputError(f"--workers: expected at least 1, got {workers}")
    workers = core_count() if workers is None else workers
    if ray_address is not None:
        if not ray_address.strip():
            raise InputError("--ray: expected an address (auto, HOST:PORT, ray://HOST:10001 or local)")
        return RayCluster(ray_address.strip(), workers)
    return LocalPool(workers)
