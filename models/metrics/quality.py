"""Reference-free facts about a mesh: topology, area, volume."""

from __future__ import annotations

from models.ops.topology import (
    edge_face_counts,
    face_areas,
    face_components,
    is_closed_oriented,
    merge_vertices,
    signed_volume,
)
from models.structures import Mesh


def mesh_quality(mesh: Mesh) -> dict:
    """Topology and size of ``mesh`` (coincident vertices welded first), JSON-serialisable.

    Keys: ``watertight`` (every edge has exactly two faces traversing it in opposite
    directions), ``manifold`` (edge-manifold: no edge with more than two faces),
    ``boundary_edges`` (edges with one face), ``components`` (face components sharing vertices),
    ``euler_characteristic`` (V - E + F; 2 per sphere-like closed component, 0 for a torus),
    ``genus`` (for a watertight single component: (2 - chi) / 2, else None), ``area``,
    ``volume`` (signed, positive when wound outward; only meaningful when watertight),
    ``vertices``, ``faces`` (counts as given, before welding), all in the mesh's own units.
    """
    v, f = merge_vertices(mesh.vertices, mesh.faces)
    if len(f):
        edges, counts = edge_face_counts(f)
        n_edges = len(edges)
        manifold = bool((counts <= 2).all())
        boundary = int((counts == 1).sum())
    else:
        n_edges, manifold, boundary = 0, True, 0
    watertight = is_closed_oriented(f)
    components = face_components(f)[0]
    chi = int(len(v) - n_edges + len(f))
    return {
        "watertight": bool(watertight),
        "manifold": manifold,
        "boundary_edges": boundary,
        "components": int(components),
        "euler_characteristic": chi,
        "genus": int((2 - chi) // 2) if watertight and components == 1 else None,
        "area": float(face_areas(v, f).sum()) if len(f) else 0.0,
        "volume": float(signed_volume(v, f)),
        "vertices": int(len(mesh.vertices)),
        "faces": int(len(mesh.faces)),
    }


__all__ = ["mesh_quality"]
