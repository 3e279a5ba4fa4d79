"""No test is skipped where the suite is meant to run whole (issue 15, item 7).

The README's test command installs the ``test`` extra, which brings everything every test needs
(jsonschema, cvxopt, ray, mavsdk, hypothesis, the habit tools). So a skip there means a check
silently did not run: the session fails and names the skipped tests. ``--allow-skips`` lets a
developer with a partial environment run the rest (``pytest --allow-skips``); CI never passes it.
"""

from __future__ import annotations

import pytest


def pytest_addoption(parser):
    parser.addoption(
        "--allow-skips",
        action="store_true",
        help="do not fail the session when tests are skipped (a partial environment)",
    )


SKIPPED: list[str] = []  # "node id: reason" of every skipped test in this session


def pytest_runtest_logreport(report):
    if report.skipped and not hasattr(report, "wasxfail"):
        SKIPPED.append(f"{report.nodeid}: {_reason(report)}")


def pytest_sessionfinish(session, exitstatus):
    if SKIPPED and not session.config.getoption("--allow-skips") and exitstatus == 0:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if SKIPPED and not config.getoption("--allow-skips"):
        terminalreporter.section("skipped tests fail the session (pass --allow-skips to allow them)")
        for line in SKIPPED:
            terminalreporter.write_line(line)


def _reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)
