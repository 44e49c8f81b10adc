"""Hole and manifold checks for meshes after post-processing.

A decimated mesh can silently lose watertightness: an edge collapse may pinch two sheets
together (a non-manifold edge) or leave a boundary loop. These checks are topological and run
after coincident vertices are merged, because a pinch that is only hidden by duplicated
vertices is still a hole for a slicer or a physics engine.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from models.structures import Mesh


@dataclass(frozen=True)
class HoleReport:
    """Topology facts of one mesh (after merging coincident vertices)."""

    watertight: bool
    """every edge is shared by exactly two faces and the winding is consistent"""
    boundary_edges: int
    """edges used by one face only (the rims of holes)"""
    non_manifold_edges: int
    """edges used by more than two faces (pinches)"""
    winding_consistent: bool
    """neighbouring faces agree on their orientation"""
    components: int
    """connected pieces"""
    volume: float | None
    """enclosed volume in the mesh's units cubed, None unless watertight"""

    def as_dict(self) -> dict:
        """The report as a JSON-ready dict."""
        return asdict(self)


def merged_trimesh(mesh: Mesh | trimesh.Trimesh) -> trimesh.Trimesh:
    """A trimesh copy with coincident vertices merged and unused vertices dropped."""
    tm = trimesh.Trimesh(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64), process=False
    )
    tm.merge_vertices(merge_tex=True, merge_norm=True)
    tm.remove_unreferenced_vertices()
    return tm


def check_holes(mesh: Mesh | trimesh.Trimesh) -> HoleReport:
    """Count boundary and non-manifold edges of ``mesh`` (vertices (V, 3), faces (F, 3))."""
    tm = merged_trimesh(mesh)
    if len(tm.faces) == 0:
        return HoleReport(False, 0, 0, False, 0, None)
    edges = np.sort(tm.edges, axis=1).astype(np.int64)
    # one int64 key per undirected edge: a 1-D unique is ~10x faster than unique(axis=0)
    _, counts = np.unique(edges[:, 0] * (len(tm.vertices) + 1) + edges[:, 1], return_counts=True)
    boundary = int(np.count_nonzero(counts == 1))
    non_manifold = int(np.count_nonzero(counts > 2))
    winding = bool(tm.is_winding_consistent)
    watertight = boundary == 0 and non_manifold == 0 and winding
    components = len(trimesh.graph.connected_components(tm.face_adjacency, nodes=np.arange(len(tm.faces))))
    volume = float(abs(tm.volume)) if watertight else None
    return HoleReport(watertight, boundary, non_manifold, winding, components, volume)


def fill_simple_holes(mesh: Mesh) -> Mesh:
    """Close boundary loops that a fan of triangles can close (``trimesh.repair.fill_holes``).

    Only helps with simple holes; pinches (non-manifold edges) are left as they are, and the
    caller must check the result again.
    """
    tm = merged_trimesh(mesh)
    trimesh.repair.fill_holes(tm)
    trimesh.repair.fix_winding(tm)
    return Mesh(
        vertices=np.asarray(tm.vertices, dtype=np.float64),
        faces=np.asarray(tm.faces, dtype=np.int64),
        units=mesh.units,
    )
