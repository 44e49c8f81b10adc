"""A virtual terrestrial (tripod) laser scanner: ray casting with real occlusion.

The part rests on the floor (its lowest point at z = ``mesh.bounds[0, 2]``). Each view stands a
tripod around and above the part, at a slant range of ``standoff x part diagonal`` clipped to
``range_m`` (0.5-3 m for a 50-500 mm part), looking down at ``elevation_deg``, never higher than
``max_height_m`` above the floor. The scanner sweeps azimuth and elevation in equal angular steps
(as a real scanner does), restricted to the window that covers the part's bounding box, and keeps
the first hit of every ray (embree through ``mesh.ray``), so occlusion and self-shadowing are real.
Because the step is angular, point spacing grows with range (density falls as 1/r^2); the step is
coarsened or refined per view only to keep the window within ``[min_rays, max_rays]``, the way an
operator picks a resolution setting for the job.

Then, per hit: a return probability falling with range (``exp(-(r / range_falloff_m)^2)``) and with
incidence (kept with certainty below ``grazing_start_deg``, never beyond ``grazing_stop_deg``,
linear in between); Gaussian range noise along the ray with
``sigma = sigma_m + sigma_per_m * range`` (metres); a share of outliers (half "mixed pixels" on the
ray in front of or behind the true return, half uniform in the padded box); and optionally the
floor plane, which both occludes and returns points.

All parameters are in metres or degrees; the mesh and the returned cloud are in ``units``
(``METRES_PER_UNIT`` converts). Deterministic: ``np.random.default_rng(seed)`` drives everything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import trimesh

from models.errors import InvalidInput, UnknownComponent
from models.structures import METRES_PER_UNIT, PointCloud


@dataclass(frozen=True)
class ScannerConfig:
    """How a virtual scan is taken. Lengths in metres, angles in degrees."""

    views: int = 2
    """tripod positions, spread evenly in azimuth around the part (with jitter)"""
    range_m: tuple[float, float] = (0.5, 3.0)
    """slant range from scanner to part centre is clipped to this interval"""
    standoff: tuple[float, float] = (2.5, 6.0)
    """slant range / part bounding-box diagonal, drawn uniformly per view"""
    elevation_deg: tuple[float, float] = (15.0, 45.0)
    """angle of the line of sight above the horizontal (looking down at the part)"""
    max_height_m: float = 2.0
    """tripod head height above the floor is capped here (elevation lowered to fit)"""
    azimuth_jitter_deg: float = 20.0
    """uniform jitter of each view's azimuth around the even spread"""
    angular_step_deg: float = 0.1
    """nominal angular step of the sweep in azimuth and elevation"""
    min_rays: int = 5_000
    """rays per view window are kept at least this many (finer step for small or far parts)"""
    max_rays: int = 30_000
    """... and at most this many (coarser step for large or near parts)"""
    sigma_m: float = 0.0002
    """range noise standard deviation at zero range"""
    sigma_per_m: float = 0.0002
    """range noise standard deviation added per metre of range"""
    grazing_start_deg: float = 65.0
    """incidence angle (from the surface normal) below which every return is kept"""
    grazing_stop_deg: float = 85.0
    """incidence angle beyond which no return comes back; linear in between"""
    range_falloff_m: float | None = 8.0
    """return probability exp(-(r / falloff)^2); None: no range dropout"""
    outlier_share: float = 0.003
    """outliers as a share of the final cloud"""
    floor: bool = False
    """cast rays against the floor plane too (it occludes and returns points)"""
    floor_size: float = 3.0
    """half-width of the floor square, in part bounding-box diagonals"""


SCANNER_PRESETS: dict[str, ScannerConfig] = {
    # ideal data: four views, no noise, no dropout, no outliers (an upper bound on coverage)
    "clean": ScannerConfig(
        views=4, sigma_m=0.0, sigma_per_m=0.0, grazing_start_deg=90.0, grazing_stop_deg=90.0,
        range_falloff_m=None, outlier_share=0.0,
    ),
    # one station: the most incomplete input the service must handle
    "single-view": ScannerConfig(views=1),
    "tripod-2-views": ScannerConfig(views=2),
    "tripod-4-views": ScannerConfig(views=4),
    # a bad day: 4x the ranging noise, more grazing dropout, 3 % outliers, the floor in view
    "noisy": ScannerConfig(
        views=2, sigma_m=0.0008, sigma_per_m=0.0008, grazing_start_deg=50.0, grazing_stop_deg=80.0,
        outlier_share=0.03, floor=True,
    ),
}  # fmt: skip


@dataclass(frozen=True)
class ScanResult:
    """A scan with the ground truth the scanner knows about each point.

    cloud: PointCloud, points (N, 3) float32 in the mesh's units, scanner_positions (S, 3),
        scan_index (N,) int32, intensity (N,) float32 in [0, 1]
    is_outlier: (N,) bool, synthetic outliers
    is_floor: (N,) bool, returns from the floor plane
    face_index: (N,) int64, the mesh face each point came from (-1 for outliers and floor)
    true_normals: (N, 3) float32 normal of that face (zeros for outliers; +z for the floor)
    grids: per view (columns, rows) of its sweep: columns step azimuth, rows elevation
    cell_index: (N,) int64 each return's cell ``column * rows + row`` in its view's sweep (the
        order a PTX file lists them); -1 for outliers
    The cloud's ``no_return_directions`` are the sweep's rays that brought nothing back (they
    missed, or dropped out at grazing incidence or range), as a gridded format records them.
    """

    cloud: PointCloud
    is_outlier: np.ndarray
    is_floor: np.ndarray
    face_index: np.ndarray
    true_normals: np.ndarray
    grids: list[tuple[int, int]] = field(default_factory=list)
    cell_index: np.ndarray | None = None


def get_preset(config: ScannerConfig | str) -> ScannerConfig:
    if isinstance(config, ScannerConfig):
        return config
    try:
        return SCANNER_PRESETS[config]
    except KeyError:
        raise UnknownComponent("scanner preset", str(config), list(SCANNER_PRESETS)) from None


def place_scanners(
    mesh: trimesh.Trimesh, config: ScannerConfig, rng: np.random.Generator, mpu: float
) -> np.ndarray:
    """Tripod positions (S, 3) float64 in mesh units around and above the part."""
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2
    diag_m = float(np.linalg.norm(hi - lo)) * mpu
    az0 = rng.uniform(0, 2 * math.pi)
    out = []
    for i in range(config.views):
        az = (
            az0
            + 2 * math.pi * i / config.views
            + math.radians(rng.uniform(-1, 1) * config.azimuth_jitter_deg)
        )
        dist_m = float(np.clip(rng.uniform(*config.standoff) * diag_m, *config.range_m))
        el = math.radians(rng.uniform(*config.elevation_deg))
        height_m = (centre[2] - lo[2]) * mpu + dist_m * math.sin(el)
        if height_m > config.max_height_m:
            el = math.asin(max(0.0, (config.max_height_m - (centre[2] - lo[2]) * mpu) / dist_m))
        d = dist_m / mpu
        out.append(
            centre + d * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        )
    return np.array(out, dtype=np.float64)


def sweep_directions(
    origin: np.ndarray, lo: np.ndarray, hi: np.ndarray, config: ScannerConfig, rng: np.random.Generator
) -> np.ndarray:
    """Unit ray directions (columns, rows, 3) float64 of an equal-angle sweep covering the box
    [lo, hi]: columns step azimuth, rows elevation."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    # the box point nearest the scanner bounds the elevation when the scanner is above the box
    v = np.vstack([corners, np.clip(origin, lo, hi)]) - origin
    centre_az = math.atan2(*(((lo + hi) / 2 - origin)[[1, 0]]))
    az = np.angle(np.exp(1j * (np.arctan2(v[:, 1], v[:, 0]) - centre_az)))  # relative, wrapped to (-pi, pi]
    el = np.arctan2(v[:, 2], np.linalg.norm(v[:, :2], axis=1))
    if (lo[:2] <= origin[:2]).all() and (origin[:2] <= hi[:2]).all():
        az = np.array([-math.pi, math.pi])  # standing over the box: sweep the full circle
    span_az, span_el = az.max() - az.min(), el.max() - el.min()
    step = math.radians(config.angular_step_deg)
    n = (span_az / step) * (span_el / step)
    if n > config.max_rays:
        step *= math.sqrt(n / config.max_rays)
    elif n < config.min_rays:
        step *= math.sqrt(n / config.min_rays)
    # random phase of the sweep grid, so that repeated scans do not sample the same spots
    ph_az, ph_el = rng.uniform(0, step, size=2)
    a = centre_az + np.arange(az.min() - step + ph_az, az.max() + step, step)
    e = np.arange(el.min() - step + ph_el, el.max() + step, step)
    A, E = np.meshgrid(a, e, indexing="ij")
    ce = np.cos(E)
    return np.stack([ce * np.cos(A), ce * np.sin(A), np.sin(E)], axis=-1)


def scan_mesh_detailed(
    mesh: trimesh.Trimesh,
    config: ScannerConfig | str,
    seed: int,
    units: str = "mm",
    scanner_positions: np.ndarray | None = None,
) -> ScanResult:
    """Scan ``mesh`` (in ``units``) and return the cloud plus per-point ground truth.

    scanner_positions: optional (S, 3) tripod positions in mesh units, replacing the placement
    (tests use this to aim at known faces); ``config.views`` is then ignored.
    """
    cfg = get_preset(config)
    if units not in METRES_PER_UNIT or units == "unknown":
        raise InvalidInput(f"unknown units {units!r}", code="invalid_option", details={"units": units})
    if len(mesh.faces) == 0:
        raise InvalidInput("cannot scan an empty mesh", code="no_points")
    mpu = METRES_PER_UNIT[units]
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    if scanner_positions is None:
        positions = place_scanners(mesh, cfg, rng, mpu)
    else:
        positions = np.asarray(scanner_positions, dtype=np.float64).reshape(-1, 3)
    diag = float(np.linalg.norm(hi - lo))
    floor_z = float(lo[2])
    normals_all = mesh.face_normals
    tri_origin = mesh.triangles[:, 0, :]

    pts, idx, face, nrm, floor_flag, intens = [], [], [], [], [], []
    grids, cells, missed, missed_index = [], [], [], []
    for s, origin in enumerate(positions):
        # the sweep covers the part's box only: the floor is seen just around the part
        sweep = sweep_directions(origin, lo, hi, cfg, rng)
        grids.append((sweep.shape[0], sweep.shape[1]))
        dirs = sweep.reshape(-1, 3)
        origins = np.broadcast_to(origin, dirs.shape)
        tri = np.asarray(mesh.ray.intersects_first(origins, dirs), dtype=np.int64)
        hit = tri >= 0
        t = np.full(len(dirs), np.inf)
        n = normals_all[np.maximum(tri, 0)]
        # exact ray-plane distance in float64 (embree reports the face in float32 precision)
        denom = np.einsum("ij,ij->i", dirs, n)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hit = np.einsum("ij,ij->i", tri_origin[np.maximum(tri, 0)] - origin, n) / denom
        t[hit] = t_hit[hit]
        on_floor = np.zeros(len(dirs), dtype=bool)
        if cfg.floor:
            down = dirs[:, 2] < -1e-9
            tf = np.full(len(dirs), np.inf)
            tf[down] = (floor_z - origin[2]) / dirs[down, 2]
            fp = origin + dirs * np.where(np.isfinite(tf), tf, 0)[:, None]
            inside_sq = (np.abs(fp[:, 0] - (lo[0] + hi[0]) / 2) < cfg.floor_size * diag) & (
                np.abs(fp[:, 1] - (lo[1] + hi[1]) / 2) < cfg.floor_size * diag
            )
            # the floor wins only where it is strictly nearer: the part's own base lies on it
            on_floor = down & inside_sq & (tf < t - 1e-6 * diag)
            t = np.where(on_floor, tf, t)
            n = np.where(on_floor[:, None], np.array([0.0, 0.0, 1.0]), n)
            hit = hit | on_floor
        cos_inc = -np.einsum("ij,ij->i", dirs, n)
        valid = hit & np.isfinite(t) & (t > 0) & (cos_inc > 1e-6)
        r_m = t * mpu
        keep_p = np.ones(len(dirs))
        inc = np.degrees(np.arccos(np.clip(cos_inc, -1, 1)))
        if cfg.grazing_stop_deg < 90.0 or cfg.grazing_start_deg < 90.0:
            width = max(cfg.grazing_stop_deg - cfg.grazing_start_deg, 1e-9)
            keep_p *= np.clip((cfg.grazing_stop_deg - inc) / width, 0.0, 1.0)
        if cfg.range_falloff_m is not None:
            keep_p *= np.exp(-((np.where(valid, r_m, 0.0) / cfg.range_falloff_m) ** 2))
        u = rng.random(len(dirs))
        keep = valid & (u < keep_p)
        cells.append(np.flatnonzero(keep))
        missed.append(dirs[~keep].astype(np.float32))
        missed_index.append(np.full(int((~keep).sum()), s, dtype=np.int32))
        sigma_units = (cfg.sigma_m + cfg.sigma_per_m * r_m[keep]) / mpu
        noise = rng.standard_normal(int(keep.sum())) * sigma_units
        p = origin + dirs[keep] * (t[keep] + noise)[:, None]
        pts.append(p)
        idx.append(np.full(len(p), s, dtype=np.int32))
        face.append(np.where(on_floor[keep], -1, tri[keep]))
        nrm.append(n[keep])
        floor_flag.append(on_floor[keep])
        # a plausible intensity: Lambertian return over squared range, scaled into [0, 1]
        intens.append(np.clip(cos_inc[keep] * (cfg.range_m[0] / np.maximum(r_m[keep], 1e-9)) ** 2, 0, 1))

    points = np.concatenate(pts) if pts else np.zeros((0, 3))
    scan_index = np.concatenate(idx)
    face_index = np.concatenate(face).astype(np.int64)
    true_normals = np.concatenate(nrm)
    is_floor = np.concatenate(floor_flag)
    intensity = np.concatenate(intens)
    is_outlier = np.zeros(len(points), dtype=bool)
    cell_index = np.concatenate(cells).astype(np.int64) if cells else np.zeros(0, np.int64)

    n_true = len(points)
    if cfg.outlier_share > 0 and n_true > 0:
        n_out = int(round(cfg.outlier_share * n_true / (1 - cfg.outlier_share)))
        n_mixed = n_out // 2
        src = rng.integers(0, n_true, size=n_mixed)
        org = positions[scan_index[src]]
        ray = points[src] - org
        # mixed pixels: the beam straddles an edge and reports a range between the two surfaces
        mixed = org + ray * rng.uniform(0.85, 1.15, size=(n_mixed, 1))
        pad = 0.1 * (hi - lo) + 1e-3 * diag
        uni = rng.uniform(lo - pad, hi + pad, size=(n_out - n_mixed, 3))
        out_pts = np.concatenate([mixed, uni])
        out_idx = np.concatenate([scan_index[src], rng.integers(0, len(positions), size=n_out - n_mixed)])
        points = np.concatenate([points, out_pts])
        scan_index = np.concatenate([scan_index, out_idx.astype(np.int32)])
        face_index = np.concatenate([face_index, np.full(n_out, -1, dtype=np.int64)])
        true_normals = np.concatenate([true_normals, np.zeros((n_out, 3))])
        is_floor = np.concatenate([is_floor, np.zeros(n_out, dtype=bool)])
        is_outlier = np.concatenate([is_outlier, np.ones(n_out, dtype=bool)])
        intensity = np.concatenate([intensity, rng.uniform(0, 0.2, size=n_out)])
        cell_index = np.concatenate([cell_index, np.full(n_out, -1, dtype=np.int64)])

    cloud = PointCloud(
        points=np.ascontiguousarray(points, dtype=np.float32),
        intensity=intensity.astype(np.float32),
        units=units,
        scanner_positions=positions.astype(np.float32),
        scan_index=scan_index.astype(np.int32),
        source_format="virtual-scanner",
        meta={
            "seed": int(seed),
            "views": int(len(positions)),
            "outliers": int(is_outlier.sum()),
            "no_return_model": "spherical",
        },
        no_return_directions=np.concatenate(missed) if missed else None,
        no_return_scan_index=np.concatenate(missed_index) if missed else None,
    )
    return ScanResult(
        cloud=cloud,
        is_outlier=is_outlier,
        is_floor=is_floor,
        face_index=face_index,
        true_normals=true_normals.astype(np.float32),
        grids=grids,
        cell_index=cell_index,
    )


def scan_mesh(mesh: trimesh.Trimesh, config: ScannerConfig | str, seed: int, units: str = "mm") -> PointCloud:
    """A virtual tripod scan of ``mesh``: PointCloud (N, 3) float32 in ``units``, scanner_positions
    (S, 3) and scan_index (N,) filled. ``config`` is a ScannerConfig or a SCANNER_PRESETS key."""
    return scan_mesh_detailed(mesh, config, seed, units).cloud


def with_views(config: ScannerConfig | str, views: int) -> ScannerConfig:
    """A copy of a config with another number of views."""
    return replace(get_preset(config), views=int(views))
