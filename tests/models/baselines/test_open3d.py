import numpy as np
import open3d as o3d
import pytest

from models.baselines._open3d import checked_mesh, keep_largest_component, mean_spacing
from models.errors import ReconstructionFailed

POINTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)


def _o3d_mesh(vertices, faces) -> o3d.geometry.TriangleMesh:
    return o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(vertices, np.float64)),
        o3d.utility.Vector3iVector(np.asarray(faces, np.int32).reshape(-1, 3)),
    )


def test_checked_mesh_empty_open3d_result_raises():
    with pytest.raises(ReconstructionFailed, match="empty"):
        checked_mesh(o3d.geometry.TriangleMesh(), "poisson", "m", POINTS)


def test_checked_mesh_zero_area_raises():
    collinear = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]
    with pytest.raises(ReconstructionFailed):
        checked_mesh(_o3d_mesh(collinear, [[0, 1, 2]]), "poisson", "m", POINTS)


def test_checked_mesh_sliver_of_the_input_raises():
    tiny = [[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]]
    with pytest.raises(ReconstructionFailed, match="degenerate"):
        checked_mesh(_o3d_mesh(tiny, [[0, 1, 2]]), "alpha", "m", POINTS)


def test_checked_mesh_tetrahedron_passes_with_float64_int64():
    faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    mesh = checked_mesh(_o3d_mesh(POINTS, faces), "alpha", "mm", POINTS)
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    assert mesh.faces.shape == (4, 3) and mesh.units == "mm"


def test_keep_largest_component_drops_the_smaller_piece():
    faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    two = np.vstack([POINTS, POINTS + 5])
    mesh = _o3d_mesh(two, faces + [[a + 4, b + 4, c + 4] for a, b, c in faces[:1]])
    keep_largest_component(mesh)
    assert len(mesh.triangles) == 4 and len(mesh.vertices) == 4


def test_mean_spacing_of_a_regular_grid_is_its_step():
    g = np.stack(np.meshgrid(*[np.arange(5) * 0.1] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    assert mean_spacing(g) == pytest.approx(0.1, rel=1e-5)
