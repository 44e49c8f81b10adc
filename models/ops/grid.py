"""Regular 3-D grids over the cube [-h, h]^3: coordinates, upsampling, straddling cells.

Convention: a grid of ``r`` cells per axis has ``r + 1`` points per axis, point ``i`` at
``-h + i * 2h / r``; value arrays are ``(r + 1, r + 1, r + 1)`` indexed ``[x, y, z]``.
"""

from __future__ import annotations

import numpy as np


def grid_coordinates(resolution: int, half_extent: float, index: np.ndarray) -> np.ndarray:
    """index: (M, 3) int grid indices -> (M, 3) float32 coordinates (computed in float64)."""
    step = 2.0 * half_extent / resolution
    return (np.asarray(index, dtype=np.float64) * step - half_extent).astype(np.float32)


def upsample_linear(values: np.ndarray) -> np.ndarray:
    """(r+1,)*3 -> (2r+1,)*3 trilinear upsampling: even indices copy, odd ones average their
    neighbours along each axis in turn (separable, so exactly trilinear).
    """
    out = np.asarray(values, dtype=np.float32)
    for axis in range(3):
        n = out.shape[axis]
        shape = list(out.shape)
        shape[axis] = 2 * n - 1
        up = np.empty(shape, dtype=np.float32)
        even = [slice(None)] * 3
        odd = [slice(None)] * 3
        even[axis] = slice(0, None, 2)
        odd[axis] = slice(1, None, 2)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis] = slice(0, n - 1)
        hi[axis] = slice(1, n)
        up[tuple(even)] = out
        up[tuple(odd)] = 0.5 * (out[tuple(lo)] + out[tuple(hi)])
        out = up
    return out


def straddling_cells(values: np.ndarray, level: float) -> np.ndarray:
    """(r+1,)*3 corner values -> (r,)*3 bool: cells with at least one corner > level and one
    corner <= level (the cells marching cubes puts triangles in).
    """
    v = np.asarray(values)
    corners = [v[a:a + v.shape[0] - 1, b:b + v.shape[1] - 1, c:c + v.shape[2] - 1]
               for a in (0, 1) for b in (0, 1) for c in (0, 1)]  # fmt: skip
    inside = np.zeros(corners[0].shape, dtype=bool)
    outside = np.zeros(corners[0].shape, dtype=bool)
    for c in corners:
        above = c > level
        inside |= above
        outside |= ~above
    return inside & outside


def cell_points_mask(cells: np.ndarray) -> np.ndarray:
    """(r,)*3 bool cells at resolution r -> (2r+1,)*3 bool: the 27 points of each marked cell
    on the grid refined once (corners, edge midpoints, face centres, centre).
    """
    r = cells.shape[0]
    mask = np.zeros((2 * r + 1,) * 3, dtype=bool)
    for a in range(3):
        for b in range(3):
            for c in range(3):
                mask[a:a + 2 * r:2, b:b + 2 * r:2, c:c + 2 * r:2] |= cells  # fmt: skip
    return mask
