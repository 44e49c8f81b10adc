import numpy as np

from models.ops.grid import cell_points_mask, grid_coordinates, straddling_cells, upsample_linear


def test_grid_coordinates_span_the_cube():
    c = grid_coordinates(4, 1.0, np.array([[0, 0, 0], [4, 4, 4], [2, 1, 3]]))
    np.testing.assert_allclose(c, [[-1, -1, -1], [1, 1, 1], [0, -0.5, 0.5]])


def test_upsample_linear_is_exact_for_trilinear_functions():
    i = np.arange(5, dtype=np.float32)
    x, y, z = np.meshgrid(i, i, i, indexing="ij")
    coarse = 1 + 2 * x - y + 0.5 * z + 0.25 * x * y * z
    fine = upsample_linear(coarse)
    j = np.arange(9, dtype=np.float32) / 2
    X, Y, Z = np.meshgrid(j, j, j, indexing="ij")
    np.testing.assert_allclose(fine, 1 + 2 * X - Y + 0.5 * Z + 0.25 * X * Y * Z, rtol=1e-6)


def test_straddling_cells_and_cell_points_mask():
    v = np.zeros((4, 4, 4), dtype=np.float32)
    v[1, 1, 1] = 1.0  # one inside corner touches the 8 cells around it
    cells = straddling_cells(v, 0.5)
    assert cells.shape == (3, 3, 3) and cells.sum() == 8 and cells[:2, :2, :2].all()
    one = np.zeros((3, 3, 3), dtype=bool)
    one[2, 0, 1] = True
    mask = cell_points_mask(one)
    assert mask.shape == (7, 7, 7) and mask.sum() == 27 and mask[4:7, 0:3, 2:5].all()
