"""Surface extraction from an occupancy function: a dense-grid reference and a coarse-to-fine
extraction that queries only near the level set, both finished by marching cubes.

The occupancy is any callable ``occupancy(points: (M, 3) float32) -> (M,) float``, "inside"
where the value exceeds ``level``, in the normalised frame (the unit sphere; the grid spans
``[-half_extent, half_extent]^3``). Network queries dominate the cost (marching cubes itself
takes 0.05 s at 128^3, ../shared/NOTES.md), so the coarse-to-fine path exists to avoid them.

Coarse-to-fine (in the spirit of Occupancy Networks' MISE): evaluate the full grid at
``base_resolution``; then repeatedly (1) mark cells whose corners straddle the level, (2) dilate
the mark by one cell in every direction so that surfaces passing between coarse corners next
to a detected crossing are still found, (3) double the resolution, filling every new grid point
by trilinear interpolation of the coarse values, and (4) evaluate the occupancy exactly at the
points of the marked cells. At the target resolution marching cubes sees a full grid whose
values are exact wherever the surface was found. A feature smaller than a base cell that
touches no coarse corner and lies beyond the dilation can be missed: ``base_resolution`` bounds
the smallest detail that is guaranteed to be seen (2 * half_extent / base_resolution).

The grid is padded with one layer of "outside" values (``level - 1``) before marching cubes so
that a solid touching the box still gets a closed, watertight surface; faces are wound
counter-clockwise seen from outside (checked with the signed volume and flipped if needed).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from skimage import measure

from models.errors import InvalidInput, ReconstructionFailed
from models.methods import ProgressFn, no_progress
from models.ops.grid import cell_points_mask, grid_coordinates, straddling_cells, upsample_linear
from models.ops.topology import signed_volume
from models.structures import Mesh

Occupancy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class MeshingConfig:
    """How an occupancy function becomes a mesh."""

    resolution: int = 128
    """grid cells per axis at the finest level (the grid has resolution + 1 points per axis)"""
    level: float = 0.5
    """iso-level: inside where occupancy > level"""
    half_extent: float = 1.05
    """the grid spans [-half_extent, half_extent]^3 in the normalised frame"""
    base_resolution: int = 32
    """coarse-to-fine: cells per axis of the first, fully evaluated grid; resolution must be
    base_resolution times a power of two"""
    chunk_size: int = 65536
    """points per occupancy call (bounds the network's memory)"""
    closing_cells: int = 0
    """close gaps and tunnels up to about this many cells wide before marching cubes (a grey-scale
    closing of the field with a cube of this side); 0 or 1: the field as evaluated"""


@dataclass(frozen=True)
class MeshingResult:
    """A mesh and what it cost."""

    mesh: Mesh
    """in the normalised frame, float64 vertices, faces wound outward"""
    n_queries: int
    """occupancy values evaluated (grid points sent to the callable)"""
    seconds: float
    """wall time of the whole extraction, occupancy calls included"""
    levels: list[dict] = field(default_factory=list)
    """per resolution level: {"resolution", "queries", "active_cells"} (coarse-to-fine only)"""


def _check(config: MeshingConfig) -> None:
    if config.resolution < 2 or config.base_resolution < 2:
        raise InvalidInput("resolutions must be >= 2", code="invalid_option")
    if not config.half_extent > 0 or config.chunk_size < 1:
        raise InvalidInput("half_extent and chunk_size must be positive", code="invalid_option")


def _evaluate(occupancy: Occupancy, points: np.ndarray, chunk: int) -> np.ndarray:
    """Occupancy over (M, 3) float32 points in chunks -> (M,) float32, checked."""
    out = np.empty(len(points), dtype=np.float32)
    for start in range(0, len(points), chunk):
        part = points[start : start + chunk]
        v = np.asarray(occupancy(part), dtype=np.float32).reshape(-1)
        if v.shape[0] != len(part):
            raise ReconstructionFailed(f"occupancy returned {v.shape[0]} values for {len(part)} points")
        out[start : start + len(part)] = v
    if not np.isfinite(out).all():
        raise ReconstructionFailed("occupancy returned non-finite values")
    return out


def _evaluate_mask(
    occupancy: Occupancy, values: np.ndarray, mask: np.ndarray, config: MeshingConfig, resolution: int
) -> int:
    """Overwrite ``values[mask]`` with exact occupancy; returns the number of queries."""
    index = np.argwhere(mask)
    if len(index):
        pts = grid_coordinates(resolution, config.half_extent, index)
        values[mask] = _evaluate(occupancy, pts, config.chunk_size)
    return len(index)


def marching_cubes(values: np.ndarray, config: MeshingConfig) -> Mesh:
    """(r+1,)*3 grid values -> watertight mesh in the normalised frame (see module doc)."""
    r = values.shape[0] - 1
    step = 2.0 * config.half_extent / r
    if config.closing_cells > 1:
        values = ndimage.grey_closing(values, size=(config.closing_cells,) * 3)
    outside = np.float32(config.level - 1.0)
    padded = np.pad(values.astype(np.float32), 1, mode="constant", constant_values=outside)
    if not (padded > config.level).any():
        raise ReconstructionFailed("the occupancy is nowhere above the level: no surface in the grid")
    verts, faces, _, _ = measure.marching_cubes(padded, level=config.level, spacing=(step, step, step))
    verts = verts.astype(np.float64) - (config.half_extent + step)  # undo the pad and the origin
    faces = faces.astype(np.int64)
    if signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1].copy()
    return Mesh(vertices=verts, faces=faces)


def extract_dense(
    occupancy: Occupancy, config: MeshingConfig = MeshingConfig(), progress: ProgressFn = no_progress
) -> MeshingResult:
    """Evaluate the occupancy on every point of the full grid, then marching cubes (the
    reference the coarse-to-fine path is tested against). Queries: (resolution + 1)^3.
    """
    _check(config)
    t0 = time.perf_counter()
    r = config.resolution
    n = r + 1
    values = np.empty(n**3, dtype=np.float32)
    # one z-slab at a time keeps the coordinate array small at 256^3 and above
    slab = max(1, config.chunk_size // (n * n))
    jk = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), axis=-1).reshape(-1, 2)
    for i0 in range(0, n, slab):
        i1 = min(n, i0 + slab)
        ii = np.repeat(np.arange(i0, i1), n * n)
        index = np.c_[ii, np.tile(jk, (i1 - i0, 1))]
        pts = grid_coordinates(r, config.half_extent, index)
        values[i0 * n * n : i1 * n * n] = _evaluate(occupancy, pts, config.chunk_size)
        progress("meshing", i1 / n)
    mesh = marching_cubes(values.reshape(n, n, n), config)
    return MeshingResult(mesh=mesh, n_queries=n**3, seconds=time.perf_counter() - t0)


def extract_coarse_to_fine(
    occupancy: Occupancy, config: MeshingConfig = MeshingConfig(), progress: ProgressFn = no_progress
) -> MeshingResult:
    """Coarse-to-fine extraction (see module doc); the same surface as ``extract_dense``
    wherever the surface is resolved at ``base_resolution``, for a fraction of the queries.
    """
    _check(config)
    t0 = time.perf_counter()
    ratio = config.resolution / config.base_resolution
    steps = round(math.log2(ratio)) if ratio >= 1 else -1
    if steps < 0 or config.base_resolution * 2**steps != config.resolution:
        raise InvalidInput(
            f"resolution {config.resolution} must be base_resolution {config.base_resolution} "
            "times a power of two",
            code="invalid_option",
        )
    r = config.base_resolution
    values = np.empty((r + 1,) * 3, dtype=np.float32)
    n_queries = _evaluate_mask(occupancy, values, np.ones_like(values, dtype=bool), config, r)
    levels = [{"resolution": r, "queries": n_queries, "active_cells": r**3}]
    exact = np.ones(values.shape, dtype=bool)  # which grid values are exact, not interpolated
    cube = np.ones((3, 3, 3), dtype=bool)
    for step in range(steps):
        active = ndimage.binary_dilation(straddling_cells(values, config.level), structure=cube)
        values = upsample_linear(values)
        known = np.zeros(values.shape, dtype=bool)
        known[::2, ::2, ::2] = exact
        need = cell_points_mask(active) & ~known
        r *= 2
        q = _evaluate_mask(occupancy, values, need, config, r)
        exact = known | need
        n_queries += q
        levels.append({"resolution": r, "queries": q, "active_cells": int(active.sum())})
        progress("meshing", (step + 1) / (steps + 1))
    mesh = marching_cubes(values, config)
    progress("meshing", 1.0)
    return MeshingResult(mesh=mesh, n_queries=n_queries, seconds=time.perf_counter() - t0, levels=levels)
