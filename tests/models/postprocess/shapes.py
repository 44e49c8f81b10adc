"""Dense watertight test meshes, generated (no files needed) plus the CAD samples in samples/.

- ``mc_bracket``: marching cubes of an analytic signed distance (a plate with two through
  holes and a round boss), in millimetres, like the pipeline's own output: ~40k small, even
  triangles;
- ``cad_plate``: a manifold3d CSG plate refined to long thin triangles, like a CAD export; the
  case where fast-simplification stalls and the open3d fallback must take over;
- ``sample_meshes``: every watertight mesh in samples/ (the I/O engineer's licensed CAD
  samples), loaded with trimesh so these tests do not depend on models.io.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from models.structures import Mesh

SAMPLES = Path(__file__).resolve().parents[3] / "samples"
MESH_SUFFIXES = (".stl", ".ply", ".obj", ".off", ".glb")


def _box_sdf(p: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def _cylinder_z_sdf(
    p: np.ndarray, center_xy: tuple[float, float], radius: float, z0: float, z1: float
) -> np.ndarray:
    d_r = np.hypot(p[..., 0] - center_xy[0], p[..., 1] - center_xy[1]) - radius
    half = (z1 - z0) / 2
    d_z = np.abs(p[..., 2] - (z0 + z1) / 2) - half
    outside = np.hypot(np.maximum(d_r, 0), np.maximum(d_z, 0))
    return outside + np.minimum(np.maximum(d_r, d_z), 0.0)


def mc_bracket(n: int = 96) -> Mesh:
    """Watertight marching-cubes mesh (vertices in mm, ~60 x 40 x 20 mm)."""
    from skimage.measure import marching_cubes

    lo, hi = np.array([-34.0, -24.0, -8.0]), np.array([34.0, 24.0, 16.0])
    axes = [np.linspace(lo[i], hi[i], n) for i in range(3)]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    plate = _box_sdf(p, np.array([30.0, 20.0, 4.0]))
    holes = np.minimum(_cylinder_z_sdf(p, (-18, 8), 5.0, -10, 10), _cylinder_z_sdf(p, (18, 8), 5.0, -10, 10))
    boss = _cylinder_z_sdf(p, (0, -6), 8.0, 0.0, 12.0)
    sdf = np.minimum(np.maximum(plate, -holes), boss)
    spacing = tuple((hi - lo) / (n - 1))
    v, f, _, _ = marching_cubes(sdf, 0.0, spacing=spacing)
    tm = trimesh.Trimesh(v + lo, f, process=True)
    assert tm.is_watertight and tm.volume > 0
    return Mesh(np.asarray(tm.vertices, dtype=np.float64), np.asarray(tm.faces, dtype=np.int64), units="mm")


def cad_plate(refine: int = 8) -> Mesh:
    """Watertight CSG plate with holes and a boss, edges split ``refine`` times (thin triangles)."""
    import manifold3d as m3d

    plate = m3d.Manifold.cube([60, 40, 8], True)
    for x in (-20, 0, 20):
        plate = plate - m3d.Manifold.cylinder(20, 5, 5, 48).translate([x, 10, -10])
    part = (plate + m3d.Manifold.cylinder(20, 8, 8, 48).translate([0, -10, 0])).refine(refine)
    mesh = part.to_mesh()
    return Mesh(
        np.asarray(mesh.vert_properties[:, :3], np.float64), np.asarray(mesh.tri_verts, np.int64), units="mm"
    )


def sample_meshes(min_faces: int = 1000) -> dict[str, Mesh]:
    """Watertight meshes in samples/ with at least ``min_faces`` faces, by file name (units: mm assumed)."""
    out: dict[str, Mesh] = {}
    if not SAMPLES.is_dir():
        return out
    for path in sorted(SAMPLES.iterdir()):
        if path.suffix.lower() not in MESH_SUFFIXES or path.stat().st_size > 20_000_000:
            continue
        try:
            tm = trimesh.load(path, force="mesh")
        except Exception:  # a point-cloud PLY or an unreadable file is simply not a mesh sample
            continue
        if isinstance(tm, trimesh.Trimesh) and len(tm.faces) >= min_faces and tm.is_watertight:
            out[path.name] = Mesh(
                np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64), units="mm"
            )
    return out


def chamfer_noise_floor(mesh: Mesh, n: int = 30_000) -> float:
    """Chamfer-L1 between two independent samplings of the SAME mesh, divided by its longest side.

    What ``compare_meshes(..., n_samples=n)`` reports for a perfect copy that was sampled
    differently: the bound a decimated mesh is held to is this floor plus a small excess.
    """
    from pykdtree.kdtree import KDTree

    from models.metrics.sampling import sample_surface

    a, _ = sample_surface(mesh, n, seed=10)
    b, _ = sample_surface(mesh, n, seed=11)
    length = float((mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)).max())
    d_ab, _ = KDTree(b).query(a, k=1)
    d_ba, _ = KDTree(a).query(b, k=1)
    return float(0.5 * (d_ab.mean() + d_ba.mean())) / length
