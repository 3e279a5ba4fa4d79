"""Two graph routines on the vehicles, without scipy.sparse.csgraph (importing it costs 0.05-0.1 s
of a process: it pulls in scipy.linalg): the connected components of a conflict graph
(the roundabout warm start's clusters, the blocks' coupling graph) and the normalised Laplacian
of the spectral bisection (``blocks._fiedler_halves``). Each gives what scipy's routine gives:
tests/planning/test_graphs.py compares them.
"""

from __future__ import annotations

import numpy as np

from groundstation.arrays import FloatArray, IntArray


def connected_components(n: int, i: IntArray, j: IntArray) -> IntArray:
    """Connected components of the graph with edges (i, j) on n nodes: each node's label, the
    components numbered in the order of their lowest node (as scipy's ``connected_components``
    numbers them), by union-find with path halving."""
    parent = list(range(n))

    def root(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    edges = np.unique(np.asarray(i, np.int64) * n + np.asarray(j, np.int64))  # a pair once, not per step
    for a, b in zip((edges // n).tolist(), (edges % n).tolist()):
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)  # the root is the component's lowest node
    roots = np.array([root(x) for x in range(n)], dtype=np.int64)
    _, labels = np.unique(roots, return_inverse=True)  # roots in increasing order: lowest node first
    return np.asarray(labels, dtype=np.int64)


def normalized_laplacian(weights: FloatArray) -> FloatArray:
    """``I - D^(-1/2) W D^(-1/2)`` of the symmetric weight matrix ``W`` (dense; its diagonal
    ignored; ``D`` the degrees), with 0 on the diagonal of an isolated node: what
    ``scipy.sparse.csgraph.laplacian(W, normed=True)`` returns, by the same operations."""
    m = np.array(weights, dtype=float)
    np.fill_diagonal(m, 0.0)
    degree = m.sum(axis=0)
    isolated = degree == 0
    root = np.where(isolated, 1, np.sqrt(degree))
    m /= root
    m /= root[:, np.newaxis]
    m *= -1
    m.flat[:: len(root) + 1] = 1 - isolated
    return m
