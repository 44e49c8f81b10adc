"""Combinatorial facts about triangle meshes (edges, manifoldness, components, volume).

Pure numpy on ``vertices: (V, 3)``, ``faces: (F, 3) int``; vertices at exactly the same
position are merged first (``merge_vertices``) so that unwelded meshes from STL or from
per-face exporters are judged by their geometry, not by their indexing.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def merge_vertices(
    vertices: Float[np.ndarray, "V 3"], faces: Int[np.ndarray, "F 3"], tolerance: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Weld vertices that coincide (exactly, or on a grid ``tolerance`` wide) and drop faces that
    collapse to fewer than three distinct vertices. Returns ``(vertices (V', 3) float64,
    faces (F', 3) int64)``; unreferenced vertices are removed.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) == 0 or len(f) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    keys = np.round(v / tolerance).astype(np.int64) if tolerance > 0 else v
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    f = inverse.reshape(-1)[f]
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[ok]
    used, f_new = np.unique(f, return_inverse=True)
    return v[first][used], f_new.reshape(-1, 3).astype(np.int64)


def _directed_edges(faces: np.ndarray) -> np.ndarray:
    """(3F, 2) directed half-edges a->b of every face, in face order."""
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def edge_face_counts(faces: Int[np.ndarray, "F 3"]) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges ``(E, 2)`` (sorted pairs) and how many faces use each ``(E,)``."""
    e = np.sort(_directed_edges(np.asarray(faces, dtype=np.int64)), axis=1)
    edges, counts = np.unique(e, axis=0, return_counts=True)
    return edges, counts


def is_edge_manifold(faces: Int[np.ndarray, "F 3"]) -> bool:
    """No undirected edge is shared by more than two faces."""
    if len(faces) == 0:
        return True
    return bool((edge_face_counts(faces)[1] <= 2).all())


def is_closed_oriented(faces: Int[np.ndarray, "F 3"]) -> bool:
    """Every directed half-edge occurs exactly once and its twin occurs too: each edge has two
    faces that traverse it in opposite directions (closed, consistently wound).
    """
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return False
    he = _directed_edges(f)
    n = int(f.max()) + 1
    code = he[:, 0] * n + he[:, 1]
    twin = he[:, 1] * n + he[:, 0]
    uniq, counts = np.unique(code, return_counts=True)
    if (counts != 1).any():
        return False
    return bool(np.isin(twin, uniq, assume_unique=False).all())


def face_components(faces: Int[np.ndarray, "F 3"]) -> tuple[int, np.ndarray]:
    """Connected components of faces sharing a vertex: ``(count, labels (F,) int)``."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    n_v = int(f.max()) + 1
    rows = np.repeat(np.arange(len(f)), 3)
    graph = coo_matrix((np.ones(len(rows)), (rows, f.reshape(-1) + len(f))), shape=(len(f) + n_v,) * 2)
    _, labels = connected_components(graph, directed=False)
    face_labels = labels[: len(f)]
    uniq, face_labels = np.unique(face_labels, return_inverse=True)
    return len(uniq), face_labels.astype(np.int64)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64 triangle areas."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Divergence-theorem volume; positive for a closed mesh wound counter-clockwise seen from
    outside (outward normals). Meaningless for open meshes.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return 0.0
    c = v.mean(axis=0)  # subtract a centre to keep the triple products well conditioned
    a, b, d = v[f[:, 0]] - c, v[f[:, 1]] - c, v[f[:, 2]] - c
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


def is_watertight(vertices: Float[np.ndarray, "V 3"], faces: Int[np.ndarray, "F 3"]) -> bool:
    """Closed and consistently oriented after welding coincident vertices (see
    ``is_closed_oriented``). Vertex-only contacts (two solids touching at a point) pass.
    """
    _v, f = merge_vertices(vertices, faces)
    return is_closed_oriented(f)
