"""The roundabout warm start groups vehicles by the connected components of their conflicts
(planning/warmstart.py): a union-find that must label exactly as scipy's connected_components."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from groundstation.planning.warmstart import _components


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 40).flatmap(
        lambda n: st.tuples(st.just(n), st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=60))
    )
)
def test_components_label_as_scipy_does(case):
    n, edges = case
    i = np.array([a for a, _ in edges], dtype=np.int64)
    j = np.array([b for _, b in edges], dtype=np.int64)
    graph = sp.coo_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    assert np.array_equal(_components(n, i, j), connected_components(graph, directed=False)[1])
