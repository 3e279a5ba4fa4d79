"""parallel.Pair: the first call runs in the forked worker, the second here, both results come
back in order; an exception in the worker's call is raised after both calls have ended; the
worker exits with the pair; with one worker both calls run here."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from groundstation.planning.parallel import Pair


def whose(tag: str) -> tuple[str, int]:
    """The tag and the process that ran the call."""
    return tag, os.getpid()


def fail_or_wait(tag: str) -> str:
    """Fail in the worker ("first"), take a while here ("second")."""
    if tag == "first":
        raise ValueError("the first call failed")
    time.sleep(0.05)
    return tag


def test_the_first_call_runs_in_the_worker_and_the_results_come_back_in_order():
    with Pair(2) as pair:
        first, second = pair.run(whose, ("a",), ("b",))
        again = pair.run(whose, ("c",), ("d",))
        process = pair._process
    assert first[0] == "a" and second == ("b", os.getpid())
    assert first[1] != os.getpid() and again[0][1] == first[1]  # one worker, forked once
    assert again[1] == ("d", os.getpid())
    assert process is not None and not process.is_alive()  # it exits with the pair


def test_an_exception_in_the_workers_call_is_raised_after_both_calls_end():
    with Pair(2) as pair:
        started = time.perf_counter()
        with pytest.raises(ValueError, match="the first call failed"):
            pair.run(fail_or_wait, ("first",), ("second",))
        assert time.perf_counter() - started >= 0.05  # the second call ran to its end first
        assert pair.run(whose, ("after",), ("here",))[0][0] == "after"  # the worker lives on


def test_with_one_worker_both_calls_run_here():
    with Pair(1) as pair:
        first, second = pair.run(whose, ("a",), ("b",))
    assert first == ("a", os.getpid()) and second == ("b", os.getpid())


def test_the_worker_ends_when_its_parent_dies_without_a_word():
    """A parent killed mid-plan sends no ``None``: the worker sees its pipe close and ends."""
    code = (
        "import os, sys\n"
        "from groundstation.planning.parallel import Pair\n"
        "pair = Pair(2)\n"
        "print(pair._process.pid, flush=True)\n"
        "os._exit(0)  # no __exit__, no atexit: as if killed\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30, check=True)
    worker = int(out.stdout.split()[0])
    deadline = time.monotonic() + 10.0
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(worker)


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(") ")[-1][0] != "Z"
    except FileNotFoundError:
        return False
