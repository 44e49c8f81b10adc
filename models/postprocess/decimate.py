"""Quadric edge-collapse decimation to a face budget, with watertightness kept or reported.

Backends (a dict registry, tried in order):

- ``fast-simplification`` (MIT; Fast-Quadric-Mesh-Simplification): ~10x faster than open3d on
  marching-cubes meshes, but on meshes with long thin triangles (CAD exports) it can stall
  above the target or pinch the surface; tried twice (``agg`` 7, then the more careful 5)
  unless it stalled;
- ``open3d`` (MIT; ``simplify_quadric_decimation``): slower, robust on those meshes.

Every candidate is checked (merged vertices, no boundary or non-manifold edges, consistent
winding, volume change within ``max_volume_change``, more for budgets of a few hundred faces)
when the input was watertight. A failed
candidate goes to the next backend, then to a less aggressive target (twice the faces), up to
the input itself, which is returned unchanged with ``reached_target=False`` so nobody is told
a mesh is decimated and watertight when it is not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from pykdtree.kdtree import KDTree

from models.errors import InvalidInput, UnknownComponent
from models.postprocess.holes import HoleReport, check_holes, fill_simple_holes, merged_trimesh
from models.structures import Mesh

DecimateFn = Callable[[np.ndarray, np.ndarray, int], tuple[np.ndarray, np.ndarray]]


def _fast_simplification(agg: float) -> DecimateFn:
    def run(vertices: np.ndarray, faces: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
        import fast_simplification

        v, f = fast_simplification.simplify(
            np.ascontiguousarray(vertices, dtype=np.float64),
            np.ascontiguousarray(faces, dtype=np.int64),
            target_count=target,
            agg=agg,
        )
        return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)

    return run


def _open3d(vertices: np.ndarray, faces: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d

    om = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(vertices, dtype=np.float64)),
        o3d.utility.Vector3iVector(np.asarray(faces, dtype=np.int32)),
    )
    out = om.simplify_quadric_decimation(int(target))
    return np.asarray(out.vertices, dtype=np.float64), np.asarray(out.triangles, dtype=np.int64)


@dataclass(frozen=True)
class Decimator:
    """One decimation backend."""

    run: DecimateFn
    """``run(vertices (V, 3) float64, faces (F, 3) int64, target_faces) -> (vertices, faces)``"""
    family: str
    """backends of one family share an algorithm: once one stalls above the target (it cannot
    collapse the mesh's thin triangles), the others of its family are skipped"""


#: decimation backends; ``fast-simplification-careful`` (agg 5 instead of 7, another collapse
#: order) is a cheap second try after a real pinch, before paying open3d's import (~6 s) and
#: its run time (~10x fast-simplification's)
DECIMATORS: dict[str, Decimator] = {
    "fast-simplification": Decimator(_fast_simplification(7.0), "fast-simplification"),
    "fast-simplification-careful": Decimator(_fast_simplification(5.0), "fast-simplification"),
    "open3d": Decimator(_open3d, "open3d"),
}


@dataclass(frozen=True)
class DecimateConfig:
    """How hard to try and what counts as a good result."""

    backends: tuple[str, ...] = ("fast-simplification", "fast-simplification-careful", "open3d")
    """keys of ``DECIMATORS``, tried in order for each target"""
    max_volume_change: float = 0.03
    """largest accepted relative change of the enclosed volume (watertight inputs only)"""
    coarse_volume_faces: float = 8.0
    """a candidate of F faces may change the volume by up to ``coarse_volume_faces / F`` when that
    is more than ``max_volume_change``: a closed surface of few faces cannot keep its volume (a
    sphere of 100 flat faces is about 5 % smaller), so small budgets would otherwise never be met"""
    target_slack: float = 0.10
    """a candidate counts as on target with up to this share more faces than asked"""
    repair: bool = True
    """try to close simple holes (fan fill) before rejecting a candidate"""


@dataclass(frozen=True)
class DecimationReport:
    """What decimation did, for metrics.json and the file metadata."""

    faces_in: int
    faces_target: int
    faces_out: int
    backend: str | None
    """backend that produced the result; None when the input was returned unchanged"""
    reached_target: bool
    """faces_out within ``target_slack`` of faces_target"""
    watertight_in: bool
    watertight_out: bool
    repaired: bool
    """simple holes were filled after decimation"""
    volume_change: float | None
    """relative volume change, None unless both meshes are watertight"""
    attempts: tuple[str, ...]
    """every candidate tried: 'backend@target: outcome'"""

    def as_dict(self) -> dict:
        """The report as a JSON-ready dict (``attempts`` as a list)."""
        d = self.__dict__.copy()
        d["attempts"] = list(self.attempts)
        return d


def transfer_vertex_attributes(src: Mesh, vertices: np.ndarray) -> dict:
    """Per-vertex attributes of ``src`` carried to new ``vertices`` (V', 3) by nearest source vertex.

    Nearest-vertex transfer keeps categorical attributes (provenance) categorical; scalar
    attributes (distance_to_scan) become the value of the nearest original vertex.
    """
    if not src.vertex_attributes or len(vertices) == 0:
        return {}
    _, idx = KDTree(np.asarray(src.vertices, dtype=np.float64)).query(
        np.asarray(vertices, dtype=np.float64), k=1
    )
    idx = np.asarray(idx, dtype=np.int64)
    return {
        name: np.asarray(values)[idx]
        for name, values in src.vertex_attributes.items()
        if len(values) == len(src.vertices)
    }


def _drop_index_degenerate(mesh: Mesh) -> Mesh:
    """``mesh`` without faces that name one vertex twice (after merging coincident vertices).

    fast-simplification can leave a collapsed ``[a, b, a]`` face; it has no area, but its edges
    are counted again and look like a pinch. Dropping it opens no hole: its two real edges
    ``(a, b)`` and ``(b, a)`` cancel each other.
    """
    tm = merged_trimesh(mesh)
    f = np.asarray(tm.faces, dtype=np.int64)
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    if keep.all():
        return Mesh(vertices=np.asarray(tm.vertices, dtype=np.float64), faces=f, units=mesh.units)
    used = np.unique(f[keep])
    remap = np.full(len(tm.vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return Mesh(
        vertices=np.asarray(tm.vertices, dtype=np.float64)[used], faces=remap[f[keep]], units=mesh.units
    )


def _judge(
    candidate: Mesh, ref: HoleReport, config: DecimateConfig
) -> tuple[bool, HoleReport, float | None, str]:
    rep = check_holes(candidate)
    if len(candidate.faces) == 0:
        return False, rep, None, "empty"
    if not ref.watertight:
        return True, rep, None, "ok (input not watertight, not checked)"
    if not rep.watertight:
        return (
            False,
            rep,
            None,
            f"holes: {rep.boundary_edges} boundary, {rep.non_manifold_edges} non-manifold edges",
        )
    assert rep.volume is not None  # a watertight mesh has a volume
    change = abs(rep.volume - ref.volume) / ref.volume if ref.volume else 0.0
    if change > max(config.max_volume_change, config.coarse_volume_faces / len(candidate.faces)):
        return False, rep, change, f"volume changed {change:.1%}"
    return True, rep, change, "ok"


def decimate(
    mesh: Mesh, target_faces: int, config: DecimateConfig = DecimateConfig()
) -> tuple[Mesh, DecimationReport]:
    """Reduce ``mesh`` (vertices (V, 3), faces (F, 3)) to about ``target_faces`` triangles.

    Watertight in, watertight out: a candidate that is not is rejected and a less aggressive
    target is tried, down to returning ``mesh`` itself. Vertex attributes are transferred by
    nearest original vertex; vertex normals are dropped (exporters recompute them).
    """
    if target_faces < 4:
        raise InvalidInput(f"face budget must be at least 4, got {target_faces}", code="invalid_option")
    for name in config.backends:
        if name not in DECIMATORS:
            raise UnknownComponent("decimator", name, list(DECIMATORS))
    ref = check_holes(mesh)
    n_in = len(mesh.faces)
    attempts: list[str] = []
    if target_faces >= n_in:
        report = DecimationReport(
            n_in, target_faces, n_in, None, True, ref.watertight, ref.watertight, False, 0.0, ()
        )
        return mesh, report
    base = merged_trimesh(mesh)
    fallback: tuple[Mesh, DecimationReport] | None = None
    stalled: set[str] = set()
    target = target_faces
    while target < n_in:
        for name in config.backends:
            backend = DECIMATORS[name]
            if backend.family in stalled:
                continue
            v, f = backend.run(base.vertices, base.faces, target)
            if len(f) > target * (1.0 + config.target_slack):
                stalled.add(backend.family)
            candidate = _drop_index_degenerate(Mesh(vertices=v, faces=f, units=mesh.units))
            ok, rep, change, why = _judge(candidate, ref, config)
            repaired = False
            if not ok and config.repair and rep.non_manifold_edges == 0 and rep.boundary_edges > 0:
                candidate = fill_simple_holes(candidate)
                ok, rep, change, why = _judge(candidate, ref, config)
                repaired = ok
                why = f"repaired: {why}" if ok else why
            if not ok:
                attempts.append(f"{name}@{target}: rejected, {why} ({len(candidate.faces)} faces)")
                continue
            cleaned = merged_trimesh(candidate)
            out = Mesh(
                vertices=np.asarray(cleaned.vertices, dtype=np.float64),
                faces=np.asarray(cleaned.faces, dtype=np.int64),
                units=mesh.units,
            )
            out = replace(out, vertex_attributes=transfer_vertex_attributes(mesh, out.vertices))
            on_target = len(out.faces) <= target_faces * (1.0 + config.target_slack)
            attempts.append(
                f"{name}@{target}: {why}, {'on' if on_target else 'above'} target ({len(out.faces)} faces)"
            )
            report = DecimationReport(
                n_in,
                target_faces,
                len(out.faces),
                name,
                on_target,
                ref.watertight,
                rep.watertight,
                repaired,
                change,
                tuple(attempts),
            )
            if on_target:
                return out, report
            if fallback is None or len(out.faces) < len(fallback[0].faces):
                fallback = (out, report)
        if fallback is not None:
            # a valid mesh exists at this target; a less aggressive target cannot beat it
            break
        target *= 2
    if fallback is not None:
        out, report = fallback
        return out, replace(report, attempts=tuple(attempts))
    attempts.append("kept the input: no candidate passed the checks")
    report = DecimationReport(
        n_in, target_faces, n_in, None, False, ref.watertight, ref.watertight, False, 0.0, tuple(attempts)
    )
    return mesh, report
