"""Trajectory planning: pure numerics, no I/O.

``plan_mission(mission)`` is the one entry point: it checks cheap feasibility bounds, runs the
SCP loop (``scp.py``), verifies the result independently (``verify.py``) and returns a
``groundstation.trajectory.Plan`` whose samples are the exact integrals of its accelerations.
"""

from __future__ import annotations

from groundstation.planning.planner import plan_mission, problem_from_mission

__all__ = ["plan_mission", "problem_from_mission"]
