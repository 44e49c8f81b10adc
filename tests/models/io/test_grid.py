"""A gridded scan's no-return directions recovered from its grid (models.io.grid)."""

import numpy as np

from models.io.grid import NoReturnCollector, pinhole_directions, spherical_directions


def _sweep(az: np.ndarray, el: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cells (R*C, 2) as (row, column), directions (R*C, 3)) of a sweep: columns step azimuth."""
    col, row = np.meshgrid(np.arange(len(az)), np.arange(len(el)), indexing="ij")
    a, e = az[col.ravel()], el[row.ravel()]
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=1)
    return np.stack([row.ravel(), col.ravel()], axis=1), d


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The small angle between unit vectors (the chord; arccos loses float32 vectors' precision)."""
    return np.linalg.norm(a - b, axis=1)


def test_a_sweeps_empty_cells_get_the_directions_the_scanner_fired_into():
    step = np.radians(0.2)
    cells, d = _sweep(np.radians(10) + step * np.arange(80), np.radians(-15) + step * np.arange(50))
    empty = np.random.default_rng(0).random(len(cells)) < 0.3
    # ranging noise moves a return along its ray only, so the directions stay on the sweep
    found = spherical_directions(cells[~empty], d[~empty] * 3.0, cells[empty])
    assert found is not None and found.shape == (int(empty.sum()), 3)
    assert _angle(found.astype(np.float64), d[empty]).max() < 0.01 * step


def test_a_panorama_is_unwrapped_across_the_azimuth_seam():
    step = 2 * np.pi / 360
    cells, d = _sweep(np.pi - 5 * step + step * np.arange(360), np.radians(-30) + step * np.arange(20))
    empty = (cells[:, 1] % 7 == 0) & (cells[:, 0] > 3)
    found = spherical_directions(cells[~empty], d[~empty], cells[empty])
    assert found is not None
    assert _angle(found.astype(np.float64), d[empty]).max() < 0.01 * step


def test_cells_that_are_not_a_sweep_give_no_directions():
    step = np.radians(0.2)
    cells, d = _sweep(step * np.arange(40), step * np.arange(30))
    shuffled = d[np.random.default_rng(1).permutation(len(d))]
    assert spherical_directions(cells[10:], shuffled[10:], cells[:10]) is None


def test_a_rotated_pinhole_cameras_empty_pixels_get_their_rays():
    w, h, f = 64, 48, 60.0
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(u.ravel() - 31.5) / f, (v.ravel() - 23.5) / f, np.ones(w * h)], axis=1)
    c, s = np.cos(0.4), np.sin(0.4)
    rotation = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    d = rays @ rotation.T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pixels = np.stack([v.ravel(), u.ravel()], axis=1)
    empty = np.random.default_rng(2).random(len(d)) < 0.2
    found = pinhole_directions(pixels[~empty], d[~empty] * 2.5, pixels[empty])
    assert found is not None
    assert _angle(found.astype(np.float64), d[empty]).max() < 1e-4


def test_the_collector_turns_scanner_directions_into_the_clouds_frame_and_labels_the_model():
    step = np.radians(0.3)
    cells, d = _sweep(step * np.arange(30), step * np.arange(20))
    empty = cells[:, 1] < 3
    rotation = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # row vectors: d_cloud = d @ rotation
    collector = NoReturnCollector("spherical")
    collector.start_scan(20, 30)
    collector.add(cells, np.where(empty[:, None], 0.0, d), ~empty)
    collector.end_scan(0, rotation)
    directions, index = collector.result()
    np.testing.assert_allclose(directions, d[empty] @ rotation, atol=1e-5)
    assert (index == 0).all()
    assert collector.meta() == {"no_return_directions": int(empty.sum()), "no_return_model": "spherical"}


def test_a_grid_narrow_in_one_axis_is_thinned_along_the_other():
    from models.io.grid import MAX_NO_RETURNS_PER_SCAN, grid_strides

    for rows, cols in [(2, 5_000_000_000), (5_000_000_000, 3), (40_000, 40_000), (480, 640)]:
        row_stride, col_stride = grid_strides(rows, cols)
        kept = -(-rows // row_stride) * -(-cols // col_stride)
        assert kept <= 1.01 * MAX_NO_RETURNS_PER_SCAN
    assert grid_strides(480, 640) == (1, 1)
