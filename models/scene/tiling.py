"""Tiled reconstruction of assets larger than one pass can resolve: overlapping tiles, each
normalised into its own unit sphere for an occupancy provider, blended with a smooth partition
of unity, meshed block by block on one global lattice and welded into one watertight mesh.

Vocabulary. The *lattice* is one regular grid of ``cell``-wide cells over the object's padded
bounding box. A *block* is ``tile_cells`` cells per axis of it; tile t owns block t (its *core*)
and sees its points out to ``overlap`` x tile width beyond the core (its *support*), plus as much
again for context. An *occupancy provider* is ``provider(tile_cloud) -> occupancy`` where
``tile_cloud`` is the tile's points (and normals) in a unit sphere and ``occupancy`` maps
(M, 3) float32 points of that unit sphere to (M,) float32, inside above 0.5.

Blending. Along each axis where a neighbour exists, a tile's weight ramps with a smoothstep
from 0 at ``core - margin`` to 1 at ``core + margin``; smoothstep(t) + smoothstep(1 - t) = 1,
so the weights of neighbouring tiles sum to one (a partition of unity) and the blended field
``sum w_t o_t / sum w_t`` is as smooth as the tiles' own fields: no seam can appear where one
tile hands over to the next. Tiles with fewer than ``min_tile_points`` points contribute
nothing (their weight is dropped from the sum); a point no tile covers is outside.

Meshing. Each block is evaluated coarse-to-fine (two refinements from ``tile_cells / 4``, as
``models.meshing.extract_coarse_to_fine``), with a halo of ``HALO`` coarse cells so that the
decision which fine points are evaluated exactly depends on the global coarse grid only:
neighbouring blocks agree on which face points are exact. On top of that every shared face is
copied from the block that computed it first (blocks are visited in lexicographic order, faces
x, y, z), so the two sides hold bit-identical values even when a provider's rounding depends on
its batch (torch matmuls do; a Hoppe field on a real Kinect scan did): marching cubes puts
identical vertices there and an exact weld joins the blocks without cracks. Faces shared with a
block that has no points near it are forced outside, and so is the lattice boundary, so the
surface is closed. Only blocks whose coarse grid straddles the level are refined.

Memory is bounded by a block's grid ((tile_cells + 4 HALO)^3 floats), the providers of three
slabs of tiles across the longest axis (blocks are visited slab by slab; older providers are
dropped), the input points, and the output mesh: not by the bounding box's volume.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage
from skimage import measure

from models.errors import InvalidInput, ReconstructionFailed
from models.meshing import Occupancy, clean_mesh
from models.methods import ProgressFn, no_progress
from models.ops.grid import cell_points_mask, straddling_cells, upsample_linear
from models.ops.topology import merge_vertices, signed_volume
from models.preprocess.sight import SightLines
from models.structures import Mesh, PointCloud

OccupancyProvider = Callable[[PointCloud], Occupancy]

#: coarse cells of halo around a block (two refinement levels need two; see module doc)
HALO = 2
#: refinement levels inside a block (tile_cells must be divisible by 2**LEVELS)
LEVELS = 2
TILING_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class TilingConfig:
    """When and how an object is reconstructed in tiles."""

    mode: str = "auto"
    """auto: tile when ``detail`` asks for more cells than ``resolution`` across the object;
    on: always tile; off: never"""
    detail: float | None = None
    """target cell size in the scan's units (e.g. 1 mm on a 3 m machine); None: longest extent /
    resolution, as an untiled pass would have"""
    tile_cells: int = 64
    """lattice cells per tile core edge (a multiple of 4)"""
    overlap: float = 0.25
    """blend margin on each side of a core, as a share of the core width"""
    min_tile_points: int = 64
    """tiles with fewer points contribute nothing"""
    max_tiles: int = 20_000
    """refuse plans with more tiles than this (InvalidInput ``too_large``)"""
    level: float = 0.5
    """iso-level of the occupancy"""

    def __post_init__(self) -> None:
        if self.mode not in TILING_MODES:
            raise InvalidInput(
                f"tiling must be one of {', '.join(TILING_MODES)}, got {self.mode!r}", code="invalid_option"
            )
        if self.detail is not None and not self.detail > 0:
            raise InvalidInput(f"detail must be > 0, got {self.detail}", code="invalid_option")
        if self.tile_cells < 8 or self.tile_cells % (2**LEVELS):
            raise InvalidInput(
                f"tile_cells must be a multiple of {2**LEVELS} and >= 8, got {self.tile_cells}",
                code="invalid_option",
            )
        if not 0 < self.overlap <= 0.5:
            raise InvalidInput(f"overlap must be in (0, 0.5], got {self.overlap}", code="invalid_option")


@dataclass(frozen=True)
class TilePlan:
    """The pre-flight answer: how many tiles, how many queries, roughly how long."""

    tiled: bool
    """whether the object is tiled"""
    reason: str
    """why (or why not)"""
    cell: float
    """lattice cell size (in the frame of the points the plan was made for)"""
    origin: tuple[float, float, float]
    """lattice point 0"""
    blocks: tuple[int, int, int]
    """tiles per axis"""
    tiles: int
    """tiles in all"""
    occupied_tiles: int
    """tiles holding at least ``min_tile_points`` points"""
    max_queries: int
    """upper bound on occupancy queries (every occupied tile's block dense, times its overlaps)"""
    expected_queries: int
    """queries of a surface through every occupied block: the coarse haloed grid plus
    ``FINE_QUERIES_PER_FACE`` x tile_cells^2 refined near the surface"""
    estimated_seconds: float | None
    """occupied tiles x the provider's build seconds + expected_queries / its measured rate;
    None when no rate is known"""

    def to_dict(self) -> dict:
        """The plan as a JSON-ready dict."""
        return asdict(self)


#: refined queries per tile_cells^2 of an occupied block, for the pre-flight estimate: the most
#: ``python -m bench.scene_scale`` observed, rounded up (docs/benchmarks.md)
FINE_QUERIES_PER_FACE = 30


def _plan(
    lo: np.ndarray,
    hi: np.ndarray,
    resolution: int,
    config: TilingConfig,
    occupied_of: Callable[[np.ndarray, tuple[int, int, int]], int],
    units_per_scan_unit: float,
    queries_per_second: float | None,
    build_seconds: float,
) -> TilePlan:
    longest = float((hi - lo).max())
    untiled_cell = longest * 1.1 / resolution
    cell = untiled_cell if config.detail is None else config.detail * units_per_scan_unit
    needed = longest / cell
    if config.mode == "off":
        tiled, reason = False, "tiling off"
    elif config.mode == "on":
        tiled, reason = True, "tiling on"
    elif needed > resolution:
        tiled, reason = True, f"detail needs {needed:.0f} cells across the object, one pass has {resolution}"
    else:
        tiled, reason = (
            False,
            f"one pass of {resolution} cells reaches the detail ({needed:.0f} cells needed)",
        )
    b = config.tile_cells
    pad = 3 * cell  # room for the surface to close inside the lattice
    origin = lo - pad
    cells = np.ceil((hi - lo + 2 * pad) / cell)
    nblocks = np.maximum(1, np.ceil(cells / b))
    blocks = (int(nblocks[0]), int(nblocks[1]), int(nblocks[2]))
    tiles = math.prod(blocks)
    occupied = occupied_of(origin, blocks) if tiles <= config.max_tiles else tiles
    overlap_factor = (1 + 2 * config.overlap) ** 3
    max_queries = int(occupied * (b + 1) ** 3 * overlap_factor)
    coarse = (b // 2**LEVELS + 2 * HALO + 1) ** 3
    expected = int(occupied * (coarse + FINE_QUERIES_PER_FACE * b * b))
    seconds = None if not queries_per_second else occupied * build_seconds + expected / queries_per_second
    return TilePlan(
        tiled=tiled,
        reason=reason,
        cell=float(cell),
        origin=tuple(origin.tolist()),
        blocks=blocks,
        tiles=tiles,
        occupied_tiles=int(occupied),
        max_queries=max_queries,
        expected_queries=expected,
        estimated_seconds=seconds,
    )


def plan_tiles(
    points: np.ndarray,
    resolution: int,
    config: TilingConfig,
    *,
    units_per_scan_unit: float = 1.0,
    queries_per_second: float | None = None,
    build_seconds: float = 0.0,
) -> TilePlan:
    """Decide whether and how ``points`` (N, 3) are tiled. ``units_per_scan_unit`` converts the
    config's lengths (scan units) into the points' frame (the pipeline's unit-sphere scale);
    ``queries_per_second`` and ``build_seconds`` (per tile) are the provider's measured speed.
    A plan over ``config.max_tiles`` does not count occupied tiles (it is refused anyway).
    """

    def occupied_of(origin: np.ndarray, blocks: tuple[int, int, int]) -> int:
        width = plan_cell * config.tile_cells
        keys = np.minimum(np.floor((points - origin) / width).astype(np.int64), np.array(blocks) - 1)
        lin = (keys[:, 0] * blocks[1] + keys[:, 1]) * blocks[2] + keys[:, 2]
        counts = np.bincount(lin, minlength=math.prod(blocks))
        return int((counts >= config.min_tile_points).sum())

    lo = points.min(axis=0).astype(np.float64)
    hi = points.max(axis=0).astype(np.float64)
    longest = float((hi - lo).max())
    plan_cell = longest * 1.1 / resolution if config.detail is None else config.detail * units_per_scan_unit
    return _plan(
        lo, hi, resolution, config, occupied_of, units_per_scan_unit, queries_per_second, build_seconds
    )


def plan_extent(
    lo: np.ndarray,
    hi: np.ndarray,
    resolution: int,
    config: TilingConfig,
    *,
    queries_per_second: float | None = None,
    build_seconds: float = 0.0,
) -> TilePlan:
    """The plan of an object known only by its bounding box (scan units), e.g. a crop of a scan
    too large to parse before the job is accepted: every tile counts as occupied (an upper bound).
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return _plan(
        lo,
        hi,
        resolution,
        config,
        lambda origin, blocks: math.prod(blocks),
        1.0,
        queries_per_second,
        build_seconds,
    )


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


class _Tiles:
    """Lazily built tile providers and the blended occupancy over scan-frame points."""

    def __init__(
        self,
        cloud: PointCloud,
        provider: OccupancyProvider,
        plan: TilePlan,
        config: TilingConfig,
        sight: SightLines | None = None,
    ):
        self.cloud, self.provider, self.plan, self.config = cloud, provider, plan, config
        self.sight = sight
        self.free_queries = 0
        self.width = plan.cell * config.tile_cells
        self.margin = config.overlap * self.width
        self.origin = np.asarray(plan.origin)
        self.blocks = np.asarray(plan.blocks)
        keys = np.floor((cloud.points - self.origin) / self.width).astype(np.int64)
        keys = np.clip(keys, 0, self.blocks - 1)
        lin = (keys[:, 0] * self.blocks[1] + keys[:, 1]) * self.blocks[2] + keys[:, 2]
        self.order = np.argsort(lin, kind="stable")
        self.starts = np.searchsorted(lin[self.order], np.arange(int(np.prod(self.blocks)) + 1))
        self.cache: dict[tuple[int, int, int], tuple | None] = {}
        self.built = 0

    def _points_near(self, t: tuple[int, int, int], reach: float) -> np.ndarray:
        lo = self.origin + np.asarray(t) * self.width - reach
        hi = lo + self.width + 2 * reach
        span = int(math.ceil(reach / self.width))
        runs = []
        for a in range(max(0, t[0] - span), min(self.blocks[0], t[0] + span + 1)):
            for b in range(max(0, t[1] - span), min(self.blocks[1], t[1] + span + 1)):
                for c in range(max(0, t[2] - span), min(self.blocks[2], t[2] + span + 1)):
                    k = (a * self.blocks[1] + b) * self.blocks[2] + c
                    runs.append(self.order[self.starts[k] : self.starts[k + 1]])
        idx = np.concatenate(runs) if runs else np.zeros(0, dtype=np.int64)
        p = self.cloud.points[idx]
        inside = ((p >= lo) & (p <= hi)).all(axis=1)
        return np.sort(idx[inside])

    def tile(self, t: tuple[int, int, int]):
        """(occupancy, centre, scale) of tile t, or None when it holds too few points."""
        if t not in self.cache:
            # the provider sees the support plus as much again for context
            idx = self._points_near(t, 2 * self.margin)
            if len(idx) < self.config.min_tile_points:
                self.cache[t] = None
            else:
                sub = self.cloud.select(idx)
                centre = self.origin + (np.asarray(t) + 0.5) * self.width
                p = sub.points.astype(np.float64) - centre
                scale = 1.0 / max(float(np.linalg.norm(p, axis=1).max()), 1e-12)
                unit = sub.with_points((p * scale).astype(np.float32), normals=sub.normals)
                self.cache[t] = (self.provider(unit), centre, scale)
                self.built += 1
        return self.cache[t]

    def weight(self, t: tuple[int, int, int], x: np.ndarray) -> np.ndarray:
        """(M,) partition-of-unity weight of tile t at scan-frame points x."""
        w = np.ones(len(x))
        lo = self.origin + np.asarray(t) * self.width
        for a in range(3):
            if t[a] > 0:
                w *= _smoothstep((x[:, a] - (lo[a] - self.margin)) / (2 * self.margin))
            if t[a] < self.blocks[a] - 1:
                w *= _smoothstep(((lo[a] + self.width + self.margin) - x[:, a]) / (2 * self.margin))
        return w

    def evict_before(self, slab: int, axis: int) -> None:
        for key in [k for k in self.cache if k[axis] < slab]:
            del self.cache[key]

    def occupancy(self, x: np.ndarray, block: tuple[int, int, int]) -> np.ndarray:
        """(M,) float32 blended occupancy at scan-frame points x (M, 3) float64 near ``block``."""
        num = np.zeros(len(x))
        den = np.zeros(len(x))
        for da in (-1, 0, 1):
            for db in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    t = (block[0] + da, block[1] + db, block[2] + dc)
                    if not all(0 <= t[i] < self.blocks[i] for i in range(3)):
                        continue
                    w = self.weight(t, x)
                    sel = w > 0
                    if not sel.any():
                        continue
                    got = self.tile(t)
                    if got is None:
                        continue
                    occ, centre, scale = got
                    q = ((x[sel] - centre) * scale).astype(np.float32)
                    num[sel] += w[sel] * np.asarray(occ(q), dtype=np.float64)
                    den[sel] += w[sel]
        out = np.zeros(len(x), dtype=np.float32)
        ok = den > 0
        out[ok] = (num[ok] / den[ok]).astype(np.float32)
        return out


def _block_values(
    tiles: _Tiles, block: tuple[int, int, int], lattice_cells: np.ndarray
) -> tuple[np.ndarray, int]:
    """(tile_cells + 1)^3 values of a block (trilinear from the coarse grid where no surface is
    near) and the query count.
    """
    cfg, plan = tiles.config, tiles.plan
    b = cfg.tile_cells
    ratio = 2**LEVELS
    bc = b // ratio
    rc = bc + 2 * HALO  # coarse cells of the haloed block
    start = np.asarray(block) * b - HALO * ratio  # lattice index of the haloed block's first point
    origin = np.asarray(plan.origin)
    level = cfg.level

    def evaluate(index: np.ndarray, step: int) -> np.ndarray:
        lattice = start + index * step
        x = origin + lattice * plan.cell
        if tiles.sight is None:
            values = tiles.occupancy(x, block)
        else:
            # space a scanner looked through is outside; the providers are not asked there
            free = tiles.sight.free(x.astype(np.float32))
            tiles.free_queries += int(free.sum())
            values = np.full(len(x), level - 1.0, dtype=np.float32)
            if (~free).any():
                values[~free] = tiles.occupancy(x[~free], block)
        # the lattice boundary (and beyond) is outside: the surface closes there
        out_of = ((lattice <= 0) | (lattice >= lattice_cells)).any(axis=1)
        values[out_of] = level - 1.0
        return values

    grid = np.indices((rc + 1,) * 3).reshape(3, -1).T
    values = evaluate(grid, ratio).reshape((rc + 1,) * 3)
    queries = len(grid)
    refine = bool(straddling_cells(values, level).any())
    exact = np.ones(values.shape, dtype=bool)
    cube = np.ones((3, 3, 3), dtype=bool)
    step = ratio
    for _ in range(LEVELS):
        active = ndimage.binary_dilation(straddling_cells(values, level), structure=cube)
        values = upsample_linear(values)
        known = np.zeros(values.shape, dtype=bool)
        known[::2, ::2, ::2] = exact
        need = (cell_points_mask(active) & ~known) if refine else np.zeros(values.shape, dtype=bool)
        step //= 2
        index = np.argwhere(need)
        if len(index):
            values[need] = evaluate(index, step)
        queries += len(index)
        exact = known | need
    h = HALO * ratio
    core = values[h : h + b + 1, h : h + b + 1, h : h + b + 1].copy()
    # a node exactly at the level (e.g. the mean of two symmetric sigmoid values) makes
    # skimage's marching cubes emit degenerate triangles that leave holes: nudge it inside-out
    core[core == np.float32(level)] = np.float32(level) - np.float32(1e-6)
    return core, queries


def tiled_mesh(
    cloud: PointCloud,
    provider: OccupancyProvider,
    plan: TilePlan,
    config: TilingConfig = TilingConfig(),
    progress: ProgressFn = no_progress,
    sight: SightLines | None = None,
) -> tuple[Mesh, dict]:
    """Mesh ``cloud`` (points (N, 3) in any frame; normals if the provider needs them) tile by tile.

    ``sight``: the scanners' lines of sight in the cloud's frame; every lattice point a scanner
    looked through is outside (``models.preprocess.sight``). Returns the welded, cleaned,
    outward-wound mesh in the cloud's frame and a report {"plan", "blocks_meshed",
    "providers_built", "queries", "free_queries", "seconds"}.
    """
    t0 = time.perf_counter()
    tiles = _Tiles(cloud, provider, plan, config, sight)
    blocks = plan.blocks
    lattice_cells = np.asarray(blocks) * config.tile_cells
    axes = tuple(int(a) for a in np.argsort(-np.asarray(blocks), kind="stable"))  # longest axis outermost
    verts, faces = [], []
    n_verts = 0
    queries = 0
    meshed = 0
    total = int(np.prod(blocks))
    done = 0
    # a block far from every point cannot hold surface: it is never evaluated, and the faces its
    # live neighbours share with it are forced outside so their surfaces close there
    live = {
        (a, b, c)
        for a in range(blocks[0])
        for b in range(blocks[1])
        for c in range(blocks[2])
        if len(tiles._points_near((a, b, c), tiles.margin))
    }
    outside = np.float32(config.level - 1.0)
    upper_faces: dict[tuple[tuple[int, int, int], int], np.ndarray] = {}
    cells = config.tile_cells

    def face(axis: int, index: int) -> tuple:
        sl: list[slice | int] = [slice(None)] * 3
        sl[axis] = index
        return tuple(sl)

    for i in range(blocks[axes[0]]):
        tiles.evict_before(i - 1, axes[0])
        for key in [key for key in upper_faces if key[0][axes[0]] < i - 1]:
            del upper_faces[key]
        for j in range(blocks[axes[1]]):
            for k in range(blocks[axes[2]]):
                at = [0, 0, 0]
                at[axes[0]], at[axes[1]], at[axes[2]] = i, j, k
                block = (at[0], at[1], at[2])
                done += 1
                if block not in live:
                    continue
                values, q = _block_values(tiles, block, lattice_cells)
                queries += q
                # shared faces hold one set of values by construction (copied from the block
                # that computed them first), so no provider's batch-dependent rounding can open
                # a crack between blocks; x, then y, then z keeps shared edges consistent too
                for axis in range(3):
                    lower = tuple(block[a] - (a == axis) for a in range(3))
                    upper = tuple(block[a] + (a == axis) for a in range(3))
                    if lower in live:
                        values[face(axis, 0)] = upper_faces[(lower, axis)]
                    elif block[axis] > 0:
                        values[face(axis, 0)] = outside
                    if block[axis] < blocks[axis] - 1 and upper not in live:
                        values[face(axis, cells)] = outside
                for axis in range(3):
                    upper_faces[(block, axis)] = values[face(axis, cells)].copy()
                if not ((values > config.level).any() and (values <= config.level).any()):
                    continue
                v, f, _, _ = measure.marching_cubes(values, level=config.level)
                if len(f) == 0:
                    continue
                lattice = v.astype(np.float64) + np.asarray(block) * config.tile_cells
                verts.append(np.asarray(plan.origin) + lattice * plan.cell)
                faces.append(f.astype(np.int64) + n_verts)
                n_verts += len(v)
                meshed += 1
            progress("tiles", done / total)
    if not faces:
        raise ReconstructionFailed("no tile produced a surface")
    v, f = merge_vertices(np.concatenate(verts), np.concatenate(faces))
    if signed_volume(v, f) < 0:
        f = f[:, ::-1].copy()
    mesh = clean_mesh(Mesh(vertices=v, faces=f, units=cloud.units))
    report = {
        "plan": plan.to_dict(),
        "blocks_meshed": meshed,
        "providers_built": tiles.built,
        "queries": int(queries),
        "free_queries": tiles.free_queries,
        "seconds": time.perf_counter() - t0,
    }
    return mesh, report
