"""The roundabout warm start (planning/warmstart.py): its path is timed by arc length like the
straight path, so the targets start and end at rest and stay apart at every step."""

from __future__ import annotations

import numpy as np

from groundstation.planning.decoupled import own_trajectories
from groundstation.planning.planner import problem_from_mission
from groundstation.planning.problem import SCPSettings
from groundstation.planning.warmstart import along_the_arc, roundabout_targets
from groundstation.scenarios import antipodal_swap


def _ellipse(rho_m: float, sigma1_m: float):
    def offset(x: np.ndarray) -> np.ndarray:
        return rho_m * np.sqrt(np.clip(1.0 - (x / sigma1_m) ** 2, 0.0, None))

    return offset


def test_the_target_covers_the_same_fraction_of_its_arc_as_the_straight_path_of_its_line():
    """A rest-to-rest straight profile over [6, -6] m and an ellipse offset (rho 5 m): at every
    step the arc length covered (integrated in the ellipse's angle) is the straight path's fraction
    of the whole arc, and the targets lie on the ellipse; timed by sigma alone the first step
    jumps sideways instead (over 5x as far)."""
    tau = np.linspace(0.0, 1.0, 51)
    sigma = 6.0 * (1.0 - 2.0 * (3.0 * tau**2 - 2.0 * tau**3))
    offset = _ellipse(5.0, 6.0)
    x, y = along_the_arc(sigma, offset)

    angle = np.arctan2(y / 5.0, x / 6.0)  # x = 6 cos(angle), y = 5 sin(angle), angle 0 -> pi
    fine = np.linspace(0.0, np.pi, 100_001)
    speed = np.hypot(6.0 * np.sin(fine), 5.0 * np.cos(fine))
    arc = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(fine))])
    fraction = (sigma - sigma[0]) / (sigma[-1] - sigma[0])
    assert np.allclose(np.interp(angle, fine, arc) / arc[-1], fraction, atol=1e-3)
    assert np.allclose((x / 6.0) ** 2 + (y / 5.0) ** 2, 1.0, atol=1e-3)

    first_step = np.hypot(x[1] - x[0], y[1] - y[0])
    sigma_timed_step = np.hypot(sigma[1] - sigma[0], offset(sigma[1:2])[0] - offset(sigma[:1])[0])
    assert first_step <= 1.01 * fraction[1] * arc[-1]
    assert sigma_timed_step > 5.0 * first_step


def test_a_straight_offset_leaves_the_timing_alone():
    """With a constant offset the path is the straight line itself: the targets are sigma's."""
    sigma = np.linspace(4.0, -4.0, 21) ** 3 / 16.0
    x, y = along_the_arc(sigma, lambda s: np.full_like(s, 0.3))
    assert np.allclose(x, sigma, atol=1e-9) and np.allclose(y, 0.3)


def test_the_roundabout_of_a_16_swap_keeps_every_pair_apart_and_starts_and_ends_at_rest():
    """Every target pair of an exact 16-swap is at least R apart at every step (a rotating copy
    of a circle with chords of at least ``SPACING`` R), and the targets' first and last steps are
    as short as the straight paths' times the ratio of the lengths (at rest at both ends)."""
    pb = problem_from_mission(antipodal_swap(16))
    p, v, a = own_trajectories(pb, SCPSettings())
    target = roundabout_targets(pb, p, v, a)
    assert target is not None
    gaps = np.linalg.norm(target[:, None] - target[None], axis=3)
    gaps[np.arange(16), np.arange(16)] = np.inf
    assert gaps.min() >= pb.radius_m
    straight = np.linalg.norm(np.diff(p, axis=1), axis=2)
    moved = np.linalg.norm(np.diff(target, axis=1), axis=2)
    ratio = moved.sum(axis=1) / straight.sum(axis=1)  # the roundabout path's length over the line's
    assert np.all(moved[:, 0] <= 1.05 * ratio * straight[:, 0])
    assert np.all(moved[:, -1] <= 1.05 * ratio * straight[:, -1])
