"""The graph routines of planning/graphs.py (the roundabout warm start's clusters, the blocks'
coupling graph and its spectral bisection) must give exactly what scipy.sparse.csgraph gives."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components as scipy_components
from scipy.sparse.csgraph import laplacian

from groundstation.planning.graphs import connected_components, normalized_laplacian

graphs = st.integers(1, 40).flatmap(
    lambda n: st.tuples(st.just(n), st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=60))
)


def _edges(edges: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([a for a, _ in edges], dtype=np.int64), np.array([b for _, b in edges], dtype=np.int64)


@settings(max_examples=200, deadline=None)
@given(graphs)
def test_components_label_as_scipy_does(case):
    n, edges = case
    i, j = _edges(edges)
    graph = sp.coo_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    assert np.array_equal(connected_components(n, i, j), scipy_components(graph, directed=False)[1])


@settings(max_examples=200, deadline=None)
@given(graphs, st.integers(0, 2**32 - 1))
def test_normalized_laplacian_is_scipys_bit_for_bit(case, seed):
    """Weighted, with repeated edges, self-loops and isolated nodes: the same bits, so the Fiedler
    vector and hence the blocks are the same as with scipy's."""
    n, edges = case
    i, j = _edges(edges)
    weight = np.random.default_rng(seed).choice([1.0, 10.0, 0.3], size=i.size)
    w = sp.coo_matrix((weight, (i, j)), shape=(n, n)).tocsr()
    dense = (w + w.T).toarray()
    ours = normalized_laplacian(dense)
    assert ours.tobytes() == laplacian(dense.copy(), normed=True).tobytes()
    assert np.array_equal(dense, (w + w.T).toarray())  # the input is left alone
