"""Whether a mesh is the solid part or a skin around it.

Chamfer distance and F-score barely see a reconstruction that follows the seen surface as a
sheet a few millimetres thick and leaves the part's inside empty: the seen surface is right.
Volume, genus and the thickness of the solid do see it:

- ``shell_thickness``: rays cast inwards (against the outward face normal) from area-uniform
  surface samples; the distance to the next surface is the local thickness of the solid. Its
  median over the size of the object is small for a shell (both walls of a sheet are close) and
  large for a solid part (the ray crosses the part);
- ``solidity``: volume, genus, thickness and plain warnings (``SolidityWarning`` codes) for a
  thin shell or a genus that few real parts have;
- ``reference_solidity``: with a reference, the volume ratio (winding-number volumes, so a
  reference with small holes counts), the genus error, and completeness
  split into the reference surface a scanner saw and the part none saw, so completion is measured
  on its own.
"""

from __future__ import annotations

import numpy as np
import trimesh
from jaxtyping import Float

from models.metrics.compare import winding_inside
from models.metrics.quality import mesh_quality
from models.metrics.sampling import sample_surface
from models.ops.knn import KnnIndex
from models.structures import Mesh

#: median thickness over the longest extent below which the mesh is reported as a thin shell
THIN_SHELL_RELATIVE = 0.02
#: genus above which the mesh is reported as implausible for a machined, cast or moulded part
IMPLAUSIBLE_GENUS = 10
#: a reconstruction enclosing less than this share of the reference's volume counts as hollow
HOLLOW_VOLUME_RATIO = 0.8


def _ray_mesh(mesh: Mesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(
        np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64), process=False
    )


def _first_hits(target: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(M,) distance along each ray to its first hit on ``target`` (inf where none)."""
    out = np.full(len(origins), np.inf)
    if len(origins) == 0:
        return out
    locations, ray_index, _ = target.ray.intersects_location(origins, directions, multiple_hits=False)
    if len(ray_index):
        out[ray_index] = np.linalg.norm(locations - origins[ray_index], axis=1)
    return out


def shell_thickness(mesh: Mesh, samples: int = 2000, seed: int = 0) -> dict:
    """Median distance from the surface inwards to the next surface, in the mesh's units and over
    its longest extent; ``hit_share`` is the share of rays that met a surface (under 1 for an open
    mesh). ``None`` values for a mesh without faces.
    """
    if len(mesh.faces) == 0:
        return {"median": None, "relative": None, "hit_share": None, "rays": 0}
    points, normals = sample_surface(mesh, samples, seed=seed)
    points, normals = np.asarray(points, np.float64), np.asarray(normals, np.float64)
    extent = float(np.ptp(np.asarray(mesh.vertices, np.float64), axis=0).max())
    # start just inside the surface so a ray does not hit the face it leaves
    origins = points - normals * (1e-6 * extent)
    depth = _first_hits(_ray_mesh(mesh), origins, -normals)
    hit = np.isfinite(depth)
    median = float(np.median(depth[hit])) if hit.any() else None
    return {
        "median": median,
        "relative": median / extent if median is not None and extent > 0 else None,
        "hit_share": float(hit.mean()),
        "rays": int(len(depth)),
    }


def solidity(mesh: Mesh, units: str = "unknown", quality: dict | None = None, seed: int = 0) -> dict:
    """Volume, genus, shell thickness and warnings of a reconstruction (lengths in ``units``).

    ``warnings`` holds ``{"code", "message"}`` dicts: ``thin_shell`` when the median thickness is
    under ``THIN_SHELL_RELATIVE`` of the longest extent, ``implausible_genus`` above
    ``IMPLAUSIBLE_GENUS``, ``not_watertight`` when the volume means nothing.
    """
    quality = quality or mesh_quality(mesh)
    thickness = shell_thickness(mesh, seed=seed)
    warnings = []
    if not quality["watertight"]:
        warnings.append(
            {"code": "not_watertight", "message": "the mesh is open: its volume and genus mean nothing"}
        )
    relative = thickness["relative"]
    if relative is not None and relative < THIN_SHELL_RELATIVE:
        warnings.append(
            {
                "code": "thin_shell",
                "message": (
                    f"the mesh is a thin shell: its median wall is {thickness['median']:.3g} {units} "
                    f"({100 * relative:.1f} % of its size); if the part is solid, its unseen side "
                    "was not filled in (check a section)"
                ),
            }
        )
    genus = quality["genus"]
    if genus is not None and genus > IMPLAUSIBLE_GENUS:
        warnings.append(
            {
                "code": "implausible_genus",
                "message": f"genus {genus}: more tunnels through the mesh than real parts have; check a section",
            }
        )
    return {
        "volume": quality["volume"] if quality["watertight"] else None,
        "genus": genus,
        "shell_thickness": thickness["median"],
        "shell_thickness_relative": relative,
        "thickness_hit_share": thickness["hit_share"],
        "units": units,
        "warnings": warnings,
    }


def visible_from(
    reference: Mesh, points: Float[np.ndarray, "M 3"], normals: Float[np.ndarray, "M 3"], origins: np.ndarray
) -> np.ndarray:
    """(M,) bool: some scanner at ``origins (S, 3)`` sees the reference surface point (it faces the
    scanner and the segment to it crosses no other part of ``reference``).
    """
    target = _ray_mesh(reference)
    extent = float(np.ptp(np.asarray(reference.vertices, np.float64), axis=0).max())
    seen = np.zeros(len(points), dtype=bool)
    for origin in np.asarray(origins, np.float64).reshape(-1, 3):
        to_scanner = origin - points
        distance = np.linalg.norm(to_scanner, axis=1)
        direction = to_scanner / np.maximum(distance, 1e-12)[:, None]
        facing = np.einsum("ij,ij->i", direction, normals) > 0.0
        todo = np.flatnonzero(facing & ~seen)
        start = points[todo] + normals[todo] * (1e-5 * extent)
        blocked = _first_hits(target, start, direction[todo]) < distance[todo]
        seen[todo[~blocked]] = True
    return seen


def volume_ratio(mesh: Mesh, reference: Mesh, points: int = 100_000, seed: int = 0) -> float | None:
    """The volume ``mesh`` encloses over the reference's, by the winding number on uniform points
    in the union of both boxes (as ``compare_meshes``' IoU), so that a reference with small holes
    (a scanned sculpture's open base) still has a volume; None when the reference encloses none.
    """
    lo = np.minimum(np.min(mesh.vertices, axis=0), np.min(reference.vertices, axis=0))
    hi = np.maximum(np.max(mesh.vertices, axis=0), np.max(reference.vertices, axis=0))
    q = np.random.default_rng(seed + 3).uniform(lo, hi, size=(points, 3))
    inside_ref = int(winding_inside(reference, q).sum())
    return float(winding_inside(mesh, q).sum() / inside_ref) if inside_ref else None


def reference_solidity(
    mesh: Mesh,
    reference: Mesh,
    scanner_positions: np.ndarray | None,
    taus: tuple[float, ...] = (0.01, 0.02),
    samples: int = 20_000,
    seed: int = 0,
    quality: dict | None = None,
    reference_quality: dict | None = None,
) -> dict:
    """Volume ratio, genus error, ``hollow`` and completeness split by what the scanners saw.

    mesh, reference: in one frame and unit. ``scanner_positions (S, 3)`` in that frame; without
    them the split is left out. Completeness (``recall@tau``: the share of reference samples within
    tau of the reconstruction; ``mean``: their mean distance) is over the reference's longest
    extent, as in ``compare_meshes``' unit-cube convention. ``quality``, ``reference_quality``: the
    meshes' ``mesh_quality`` when the caller has it already.
    """
    q_mesh = quality or mesh_quality(mesh)
    q_ref = reference_quality or mesh_quality(reference)
    ratio = volume_ratio(mesh, reference, seed=seed) if len(mesh.faces) else 0.0
    genus_error = (
        q_mesh["genus"] - q_ref["genus"]
        if q_mesh["genus"] is not None and q_ref["genus"] is not None
        else None
    )
    out: dict = {
        "volume_ratio": ratio,
        "hollow": bool(ratio < HOLLOW_VOLUME_RATIO) if ratio is not None else None,
        "genus": q_mesh["genus"],
        "reference_genus": q_ref["genus"],
        "genus_error": genus_error,
    }
    if scanner_positions is None or len(scanner_positions) == 0 or len(mesh.faces) == 0:
        return out
    ref_v = np.asarray(reference.vertices, np.float64)
    extent = float(np.ptp(ref_v, axis=0).max())
    points, normals = sample_surface(reference, samples, seed=seed)
    points, normals = np.asarray(points, np.float64), np.asarray(normals, np.float64)
    seen = visible_from(reference, points, normals, scanner_positions)
    pred_points, _ = sample_surface(mesh, 4 * samples, seed=seed + 1)
    distance = KnnIndex(np.asarray(pred_points, np.float32)).query(points.astype(np.float32), 1).dists[:, 0]
    distance = distance.astype(np.float64) / extent
    out["seen_share"] = float(seen.mean())
    for name, part in (("seen", seen), ("unseen", ~seen)):
        block: dict = {"samples": int(part.sum())}
        if part.any():
            block["mean"] = float(distance[part].mean())
            for tau in taus:
                block[f"recall@{tau:g}"] = float((distance[part] < tau).mean())
        out[f"completeness_{name}"] = block
    return out


__all__ = [
    "HOLLOW_VOLUME_RATIO",
    "IMPLAUSIBLE_GENUS",
    "THIN_SHELL_RELATIVE",
    "reference_solidity",
    "shell_thickness",
    "solidity",
    "visible_from",
    "volume_ratio",
]
