"""Propagate a binary "flip" relation over a graph: the shared core of normal orientation
(Hoppe-style propagation over a kNN graph) and face-winding repair (over the face adjacency).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree


def propagate_parity(
    n_nodes: int,
    rows: np.ndarray,
    cols: np.ndarray,
    disagree: np.ndarray,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Choose a flip per node so that neighbours agree, along a spanning forest of the graph.

    rows, cols: (E,) int edge endpoints (either direction; duplicates allowed);
    disagree: (E,) bool, True where the edge says its two nodes are of opposite parity;
    weights: (E,) float > 0, when given the forest is a minimum spanning forest (cheapest edges
    trusted first), otherwise any BFS forest.
    Returns ``(flip (n_nodes,) bool relative to each component's root, labels (n_nodes,) int
    component of each node)``. Edges off the forest are ignored, so contradictory input (a
    non-orientable surface) yields some consistent-on-the-tree answer, never an error.
    """
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    disagree = np.asarray(disagree, dtype=bool)
    if n_nodes == 0:
        return np.zeros(0, dtype=bool), np.zeros(0, dtype=np.int64)
    # csgraph drops zero weights as absent edges: keep every weight strictly positive
    w = np.ones(len(rows)) if weights is None else np.asarray(weights, dtype=np.float64) + 1e-9
    graph = coo_matrix((w, (rows, cols)), shape=(n_nodes, n_nodes)).tocsr()
    graph = graph.maximum(graph.T)
    tree = minimum_spanning_tree(graph).tocoo() if weights is not None else graph.tocoo()
    _, labels = connected_components(tree, directed=False)

    # parent pointers from one BFS out of a virtual node wired to one root per component
    # (one BFS per component would cost O(N) each)
    roots = np.unique(labels, return_index=True)[1]
    virtual = n_nodes
    forest = coo_matrix(
        (
            np.ones(len(tree.data) + len(roots)),
            (np.r_[tree.row, np.full(len(roots), virtual)], np.r_[tree.col, roots]),
        ),
        shape=(n_nodes + 1, n_nodes + 1),
    ).tocsr()
    _, pred = breadth_first_order(forest, virtual, directed=False, return_predecessors=True)
    parent = pred[:n_nodes].astype(np.int64)
    parent[roots] = roots

    # parity of each node against its parent, looked up from the edge list
    key = np.minimum(rows, cols) * n_nodes + np.maximum(rows, cols)
    order = np.argsort(key, kind="stable")
    key_sorted = key[order]
    child = np.arange(n_nodes)
    q = np.minimum(child, parent) * n_nodes + np.maximum(child, parent)
    pos = np.clip(np.searchsorted(key_sorted, q), 0, max(len(key_sorted) - 1, 0))
    flip = np.zeros(n_nodes, dtype=np.int8)
    has = parent != child
    if len(key_sorted):
        flip[has] = disagree[order[pos[has]]]
    # pointer jumping accumulates the parity up to the root in O(log depth) vectorised steps
    anc = parent
    while True:
        up = anc[anc]
        if np.array_equal(up, anc):
            break
        flip = flip ^ flip[anc]
        anc = up
    return flip.astype(bool), labels.astype(np.int64)
