import numpy as np

from models.preprocess.symmetry import MirrorPlane, find_mirror_planes, mirrored_points

HALF = np.array([0.6, 0.4, 0.3])


def _two_faces_of_a_box(n: int = 3000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A box seen from +x +y: its +x face and its +y face, outward normals."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-HALF, HALF, (n, 3))
    a[:, 0] = HALF[0]
    b = rng.uniform(-HALF, HALF, (n, 3))
    b[:, 1] = HALF[1]
    normals = np.concatenate([np.tile([1.0, 0, 0], (n, 1)), np.tile([0, 1.0, 0], (n, 1))])
    return np.concatenate([a, b]).astype(np.float32), normals.astype(np.float32)


def _axis(plane: MirrorPlane) -> int:
    return int(np.argmax(np.abs(plane.normal)))


def test_a_box_seen_on_two_faces_has_both_middle_planes():
    points, normals = _two_faces_of_a_box()
    planes = find_mirror_planes(points, normals, tolerance=0.03)
    assert {_axis(p) for p in planes} >= {0, 1}
    for plane in planes:
        assert abs(plane.offset) < 0.05 and plane.support > 0.3


def test_the_mirror_image_holds_the_unseen_faces():
    points, normals = _two_faces_of_a_box()
    planes = find_mirror_planes(points, normals, tolerance=0.03)
    mirrored, mirrored_normals = mirrored_points(points, normals, planes)
    back = mirrored[:, 0] < -HALF[0] + 0.05
    assert back.sum() > 1000
    assert np.allclose(mirrored_normals[back].mean(axis=0), [-1, 0, 0], atol=0.1)


def test_no_plane_puts_its_image_where_a_scanner_saw_empty_space():
    points, normals = _two_faces_of_a_box()

    # a scanner looked through the slab where the +x face's mirror image would be
    def seen_empty(q):
        return (q[:, 0] < -0.3) & (q[:, 1] > -0.3) & (q[:, 1] < 0.35)

    unchecked = find_mirror_planes(points, normals, tolerance=0.03)
    assert max(seen_empty(p.reflect(points)).mean() for p in unchecked) > 0.2
    checked = find_mirror_planes(points, normals, tolerance=0.03, free_test=seen_empty)
    assert checked and all(seen_empty(p.reflect(points)).mean() <= 0.03 for p in checked)


def test_mirrored_points_seen_empty_are_dropped():
    points, normals = _two_faces_of_a_box()
    plane = MirrorPlane(np.array([1.0, 0, 0], np.float32), 0.0, 1.0, 0.0)
    mirrored, _ = mirrored_points(points, normals, [plane], free_test=lambda q: q[:, 0] < -0.5)
    assert len(mirrored) > 0 and mirrored[:, 0].min() >= -0.5


def test_a_scan_without_symmetry_has_no_plane():
    rng = np.random.default_rng(1)
    points = rng.normal(size=(2000, 3)).astype(np.float32)
    normals = rng.normal(size=(2000, 3))
    normals = (normals / np.linalg.norm(normals, axis=1, keepdims=True)).astype(np.float32)
    assert find_mirror_planes(points, normals, tolerance=0.02) == []
