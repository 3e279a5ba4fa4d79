"""Distances in continuous time (planning/collisions.py): the exact minimum over a step and the
fleet's closest approach, both against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.planning import collisions as col
from groundstation.planning.collisions import closest_approach, metric_scale, segment_min_distance
from groundstation.trajectory import integrate


def test_exact_segment_minimum_matches_dense_sampling():
    rng = np.random.default_rng(2)
    d0, dv, da = rng.normal(size=(500, 3)), rng.normal(size=(500, 3)), 4 * rng.normal(size=(500, 3))
    dist, tau = segment_min_distance(d0, dv, da, 0.2)
    fine = np.linspace(0, 0.2, 4001)
    curve = d0[:, None] + dv[:, None] * fine[None, :, None] + 0.5 * da[:, None] * fine[None, :, None] ** 2
    brute = np.linalg.norm(curve, axis=2).min(axis=1)
    assert np.all(dist <= brute + 1e-12)
    assert np.all(brute - dist < 1e-6)


def test_lower_bound_never_exceeds_the_exact_minimum_and_is_tight_for_far_segments():
    """The cheap bound that lets the searches skip the exact minimum: never above it (so no
    segment within a radius is skipped), zero where the segment passes through the origin, and
    close to it for segments that stay far away (the ones it is there to skip)."""
    rng = np.random.default_rng(3)
    scale = metric_scale(2.0)
    d0, dv, da = rng.normal(size=(20000, 3)), 3 * rng.normal(size=(20000, 3)), 10 * rng.normal(size=(20000, 3))
    d0[:50] = 0.0  # starting at the other vehicle
    exact = segment_min_distance(d0, dv, da, 0.2, scale)[0]
    bound = col.segment_distance_lower_bound(d0, dv, da, 0.2, scale)
    assert np.all(bound <= exact + 1e-12)
    assert np.all(bound[:50] == 0.0)
    far = exact > 2.0
    assert far.sum() > 1000 and np.all(bound[far] > 0.75 * exact[far])


@pytest.mark.parametrize("num_vehicles", [30, 101, 140])
def test_dense_and_tree_pair_searches_find_the_same_pair_steps(num_vehicles, monkeypatch):
    """``candidate_pair_segments`` computes every pair at once up to ``DENSE_PAIR_SEARCH_MAX_N``
    vehicles and uses a KD-tree above: both give the same set of (i, j, k)."""
    rng = np.random.default_rng(num_vehicles)
    K, h = 20, 0.2
    a = rng.normal(scale=1.5, size=(num_vehicles, K, 3))
    p, v = np.empty((num_vehicles, K + 1, 3)), np.empty((num_vehicles, K + 1, 3))
    for n in range(num_vehicles):
        p[n], v[n] = integrate(rng.uniform(-4, 4, size=3), np.zeros(3), a[n], h)
    scale = metric_scale(2.0)
    found = {}
    for limit in (0, 1000):
        monkeypatch.setattr(col, "DENSE_PAIR_SEARCH_MAX_N", limit)
        i, j, k = col.candidate_pair_segments(p, v, h, 0.6, scale)
        assert np.all(i < j)
        found[limit] = set(zip(i.tolist(), j.tolist(), k.tolist()))
    assert len(found[0]) > 50 and found[0] == found[1000]


def test_exact_segment_minimum_in_degenerate_cases():
    """Straight relative motion (no cubic term), a path that touches the other vehicle (a triple
    root of the derivative), no relative motion at all, and a minimum at the segment's end."""
    h = 0.2
    da = np.array([[0.0, 0, 0], [3.0, -1.0, 2.0], [0.0, 0, 0], [0.0, 0, 0], [1e-9, 0, 0]])
    dv = np.array([[-1.0, 0, 0], -0.1 * da[1], [0.0, 0, 0], [-1.0, 0, 0], [-1.0, 0, 0]])
    d0 = np.array([[0.1, 0.3, 0], 0.005 * da[1], [0.2, 0.1, 0], [1.0, 0.0, 0], [0.1, 0.3, 0]])
    dist, tau = segment_min_distance(d0, dv, da, h)
    np.testing.assert_allclose(dist, [0.3, 0.0, np.hypot(0.2, 0.1), 0.8, 0.3], atol=1e-9)
    np.testing.assert_allclose(tau[[0, 1, 3]], [0.1, 0.1, 0.2], atol=1e-4)
    at = np.linalg.norm(d0 + dv * tau[:, None] + 0.5 * da * tau[:, None] ** 2, axis=1)
    np.testing.assert_allclose(at, dist, atol=1e-12)  # the distance is the one at the time reported


def _brute_closest(p, v, a, h, scale):
    N, K = a.shape[0], a.shape[1]
    i, j = np.triu_indices(N, 1)
    ii, kk = np.repeat(i, K), np.tile(np.arange(K), i.size)
    jj = np.repeat(j, K)
    d, tau = segment_min_distance(p[ii, kk] - p[jj, kk], v[ii, kk] - v[jj, kk], a[ii, kk] - a[jj, kk], h, scale)
    return d, ii, jj, kk, tau


@pytest.mark.parametrize("radius_m", [0.2, 0.6, 3.0])
def test_closest_approach_equals_all_pairs_brute_force(radius_m):
    """The pruned search (growing radius, lower bounds) finds the same minimum and the same
    violating segments as checking every pair and every segment."""
    rng = np.random.default_rng(5)
    N, K, h = 14, 30, 0.2
    a = rng.normal(scale=1.5, size=(N, K, 3))
    p, v = np.empty((N, K + 1, 3)), np.empty((N, K + 1, 3))
    for n in range(N):
        p[n], v[n] = integrate(rng.uniform(-3, 3, size=3), np.zeros(3), a[n], h)
    scale = metric_scale(2.0)
    d, ii, jj, kk, tau = _brute_closest(p, v, a, h, scale)
    dist, i, j, t, (bi, bj, bk, bd, bt) = closest_approach(p, v, a, h, radius_m, scale, search_radius_m=20.0)
    best = int(np.argmin(d))
    assert dist == pytest.approx(d[best], abs=1e-12)
    assert (i, j) == (ii[best], jj[best]) and t == pytest.approx(kk[best] * h + tau[best])
    bad = d < radius_m
    assert sorted(zip(bi, bj, bk)) == sorted(zip(ii[bad], jj[bad], kk[bad]))
    assert (bad.sum() == 0) == (radius_m == 0.2)  # the smallest radius is met, the others are not
