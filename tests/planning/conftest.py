"""Fixtures of the planning tests: the demo show and its plan, planned once per test module."""

from __future__ import annotations

import pytest
from support.shows import DEMO_SHOW

from groundstation.executors import InProcess
from groundstation.planning.batch import PlanOptions, plan_one
from groundstation.show import load_show


@pytest.fixture(scope="module")
def demo_show():
    return load_show(DEMO_SHOW)


@pytest.fixture(scope="module")
def demo_plan(demo_show):
    return plan_one(demo_show, PlanOptions(), InProcess())
