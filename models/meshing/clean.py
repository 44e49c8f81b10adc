"""Mesh clean-up after extraction: weld, drop debris, make the winding consistent and outward."""

from __future__ import annotations

import igl
import numpy as np

from models.ops import topology
from models.ops.parity import propagate_parity
from models.ops.topology import face_areas, face_components, merge_vertices, signed_volume
from models.structures import Mesh

#: above this many components the nesting test (one winding-number query per component) is
#: skipped and every closed component is simply oriented outward
MAX_NESTING_COMPONENTS = 64


def _consistent_winding(faces: np.ndarray) -> np.ndarray:
    """Flip faces so that neighbours across every manifold edge traverse it in opposite
    directions (propagated over the face adjacency; non-orientable parts keep a tree-consistent
    choice).
    """
    f = faces
    n_f = len(f)
    he = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    owner = np.tile(np.arange(n_f), 3)
    undirected = np.sort(he, axis=1)
    key = undirected[:, 0] * (int(f.max()) + 1) + undirected[:, 1]
    order = np.argsort(key, kind="stable")
    k = key[order]
    pair = np.flatnonzero(k[1:] == k[:-1])
    # keep only edges with exactly two half-edges (manifold)
    single = np.ones(len(pair), dtype=bool)
    if len(pair) > 1:
        chained = pair[1:] == pair[:-1] + 1
        single[1:] &= ~chained
        single[:-1] &= ~chained
    pair = pair[single]
    a, b = order[pair], order[pair + 1]
    # same direction on the shared edge means one of the two faces is flipped
    same = he[a, 0] == he[b, 0]
    flip, _ = propagate_parity(n_f, owner[a], owner[b], same)
    out = f.copy()
    out[flip] = out[flip][:, ::-1]
    return out


def nesting_depths(v: np.ndarray, f: np.ndarray, labels: np.ndarray, n_comp: int) -> np.ndarray:
    """(n_comp,) int: how many other closed components enclose each component (0: outermost;
    odd: a cavity wall). A winding-number probe at one vertex per component, the others oriented
    outward; all zeros above ``MAX_NESTING_COMPONENTS`` components (the test is skipped).
    """
    depths = np.zeros(n_comp, dtype=np.int64)
    if not 1 < n_comp <= MAX_NESTING_COMPONENTS:
        return depths
    comps = [np.flatnonzero(labels == c) for c in range(n_comp)]
    volumes = np.array([signed_volume(v, f[idx]) for idx in comps])
    for c, idx in enumerate(comps):
        probe = v[f[idx[0], 0]][None, :]
        others = np.concatenate(
            [f[comps[j]] if volumes[j] >= 0 else f[comps[j]][:, ::-1] for j in range(n_comp) if j != c]
        )
        w = igl.fast_winding_number(v, np.ascontiguousarray(others, dtype=np.int64), probe)
        depths[c] = abs(int(np.rint(w[0])))
    return depths


def _orient_components(v: np.ndarray, f: np.ndarray, labels: np.ndarray, n_comp: int) -> np.ndarray:
    """Orient each component outward (positive signed volume) unless it is nested inside an odd
    number of other components (a cavity wall), which is oriented inward.
    """
    out = f.copy()
    want_positive = nesting_depths(v, f, labels, n_comp) % 2 == 0
    for c in range(n_comp):
        idx = np.flatnonzero(labels == c)
        if (signed_volume(v, f[idx]) >= 0) != want_positive[c]:
            out[idx] = out[idx][:, ::-1]
    return out


def clean_mesh(mesh: Mesh, min_component_share: float = 0.01) -> Mesh:
    """A cleaned copy of ``mesh``: coincident vertices welded, degenerate and duplicate faces
    removed, connected components with less than ``min_component_share`` of the total area
    dropped, winding made consistent within each component and oriented outward (cavity walls
    inward). Vertex normals and attributes are dropped because vertices are renumbered; units
    are kept.
    """
    v, f = merge_vertices(mesh.vertices, mesh.faces)
    if len(f) == 0:
        return Mesh(vertices=v, faces=f, units=mesh.units)
    _, unique_faces = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    f = f[np.sort(unique_faces)]
    areas = face_areas(v, f)
    n_comp, labels = face_components(f)
    comp_area = np.bincount(labels, weights=areas, minlength=n_comp)
    keep_comp = comp_area >= min_component_share * comp_area.sum()
    f = f[keep_comp[labels]]
    v, f = merge_vertices(v, f)  # drop vertices of removed components
    f = _consistent_winding(f)
    n_comp, labels = face_components(f)
    f = _orient_components(v, f, labels, n_comp)
    return Mesh(vertices=v, faces=np.ascontiguousarray(f, dtype=np.int64), units=mesh.units)


def drop_enclosed_cavities(mesh: Mesh) -> Mesh:
    """``mesh`` without its cavity walls (components enclosed by an odd number of others).

    A scanner never sees inside a closed solid, so a void a field encloses there is the field's
    guess, not something measured: a digital twin's volume, mass and sections should not carry it.
    ``mesh``: as ``clean_mesh`` returns it (cavity walls oriented inward).
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0:
        return mesh
    n_comp, labels = face_components(f)
    if n_comp < 2:
        return mesh
    v = np.asarray(mesh.vertices, dtype=np.float64)
    cavity = nesting_depths(v, f, labels, n_comp) % 2 == 1
    if not cavity.any():
        return mesh
    v, f = merge_vertices(v, f[~cavity[labels]])
    return Mesh(vertices=v, faces=np.ascontiguousarray(f, dtype=np.int64), units=mesh.units)


def is_watertight(mesh: Mesh) -> bool:
    """Closed and consistently wound after welding coincident vertices (every edge has exactly
    two faces, traversing it in opposite directions).
    """
    return topology.is_watertight(mesh.vertices, mesh.faces)
