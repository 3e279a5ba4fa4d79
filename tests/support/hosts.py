"""Loopback addresses of the tests' own, one set per pytest-xdist worker.

The suite runs on two workers (``-n 2`` in pyproject.toml). The flight and simulator tests bind
DESIGN.md's ports (14540 + k, 5760 + 10 k), so each worker takes its own loopback address for
them: worker ``gwN`` uses 127.0.0.(base + 16 N). Ports then never collide between workers, and
nothing else on the machine listens there.
"""

from __future__ import annotations

import os


def worker_index() -> int:
    """0 for ``gw0`` or outside xdist, N for ``gwN``."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return int(name[2:]) if name.startswith("gw") and name[2:].isdigit() else 0


def worker_host(base: int) -> str:
    """This worker's loopback address for a family of tests (``base`` 7: simulator, 8: flights)."""
    return f"127.0.0.{base + 16 * worker_index()}"
