"""Partial -> complete training pairs for the completion network, built from dataset shards.

Each pair is normalised by a transform computed from the PARTIAL scan alone (the pipeline's
``normalize_unit_sphere``: bounding-box centre of the partial, farthest partial point at radius
1), because at inference the partial scan is all we have. The complete surface samples go
through the same transform, so they may reach beyond radius 1 where the scan missed a side.

The partial is prepared as the pipeline prepares a scan: floor returns dropped (the scene stage
separates the object from the floor before reconstruction), ``clean`` with the default config
(synthetic outliers mostly go there), normalisation, then farthest-point sampling to
``n_partial`` points (after a random pre-subsample to ``4 * n_partial`` to keep the cache build
cheap on two cores; FPS of the pre-subsample covers the scan just as well). Points are stored in
FPS order, because the network's displacement seeds are the first ``n_coarse`` points.

A cache (``.npz``) holds for every pair: ``partial`` (P, n_partial, 3) float32 unit frame,
``part`` (P,) int64 index into ``complete`` (K, n_complete, 3) float32 and ``complete_normals``
(K, n_complete, 3) float32 in millimetres, ``center`` (P, 3) float64 and ``scale`` (P,)
float64 (the partial's transform), ``preset`` (P,) str, ``family`` (K,) str.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models.data.dataset import load_part
from models.errors import InvalidInput
from models.preprocess import CleanConfig, clean, farthest_point_sample, normalize_unit_sphere

#: presets the network trains on (the brief's single view, two tripod views and noisy)
TRAIN_PRESETS = ("single-view", "tripod-2-views", "noisy")


@dataclass(frozen=True)
class PairConfig:
    """How pairs are cut from the shards."""

    n_partial: int = 2048
    """points of the partial input after FPS"""
    n_complete: int = 8192
    """surface samples kept per part (training draws its targets from these)"""
    presets: tuple[str, ...] = TRAIN_PRESETS
    """scanner presets whose scans become partial inputs"""
    min_points: int = 64
    """scans with fewer points after cleaning are skipped"""


def prepare_observed(points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """points_mm: (N, 3) a scan without floor returns -> ((M, 3) float32 every cleaned point in the
    unit frame, centre (3,), scale), as the pipeline hands a scan to the method: ``clean`` with the
    default config, then ``normalize_unit_sphere``.
    """
    from models.structures import PointCloud

    cloud, _ = clean(PointCloud(points=np.asarray(points_mm, dtype=np.float32), units="mm"), CleanConfig())
    unit, tf = normalize_unit_sphere(cloud)
    return unit.points.astype(np.float32), tf.center, float(tf.scale)


def prepare_partial(points_mm: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """points_mm: (N, 3) a scan without floor returns -> ((n, 3) float32 unit frame, centre (3,), scale).

    Mirrors the pipeline: ``prepare_observed`` (clean, normalise), then FPS to ``n`` points
    (repeats when the scan has fewer, as ``models.nets.occupancy_method.resample`` does).
    """
    p, center, scale = prepare_observed(points_mm)
    rng = np.random.default_rng(seed)
    if len(p) > 4 * n:
        p = p[rng.choice(len(p), 4 * n, replace=False)]
    if len(p) >= n:
        p = p[farthest_point_sample(p, n, seed=seed)]
    else:
        p = p[farthest_point_sample(p, len(p), seed=seed)]  # FPS order: the seeds come first
        p = p[np.concatenate([np.arange(len(p)), rng.integers(len(p), size=n - len(p))])]
    return p.astype(np.float32), center, scale


def pair_from_mesh(mesh, preset: str, seed: int, n_partial: int = 2048, n_complete: int = 8192):
    """One pair straight from a mesh (tests, benches without shards): scan it with ``preset``
    (floor returns dropped) -> (partial (n_partial, 3) float32 unit frame, complete
    (n_complete, 3) float32 surface samples in the same frame).
    """
    from models.data.sampling import surface_samples
    from models.data.scanner import scan_mesh_detailed

    scan = scan_mesh_detailed(mesh, preset, seed=seed)
    pts = scan.cloud.points[~scan.is_floor]
    partial, center, scale = prepare_partial(pts, n_partial, seed)
    surf, _ = surface_samples(mesh, n_complete, seed)
    complete = ((np.asarray(surf, dtype=np.float64) - center) * scale).astype(np.float32)
    return partial, complete


def build_cache(shards: list[Path], out: Path, config: PairConfig = PairConfig(), log=print) -> dict:
    """Cut pairs from ``shards`` and write the cache ``out`` (atomically). Returns counts."""
    partial: list[np.ndarray] = []  # per pair
    part: list[int] = []
    center: list[np.ndarray] = []
    scale: list[float] = []
    preset: list[str] = []
    comp: list[np.ndarray] = []  # per part
    comp_n: list[np.ndarray] = []
    family: list[str] = []
    t0 = time.perf_counter()
    for i, path in enumerate(shards):
        try:
            sample = load_part(path)
        except InvalidInput as e:
            log(f"skip {path.name}: {e}")
            continue
        rng = np.random.default_rng(int(sample.seed))
        pick = rng.choice(len(sample.surface_points), config.n_complete, replace=False)
        k = len(comp)
        comp.append(sample.surface_points[pick].astype(np.float32))
        comp_n.append(sample.surface_normals[pick].astype(np.float32))
        family.append(sample.family)
        for name in config.presets:
            for s in sample.scans.get(name, []):
                keep = ~s.is_floor
                if keep.sum() < config.min_points:
                    continue
                try:
                    p, c, sc = prepare_partial(s.points[keep], config.n_partial, int(s.seed))
                except InvalidInput:
                    continue
                partial.append(p)
                part.append(k)
                center.append(c)
                scale.append(sc)
                preset.append(name)
        if (i + 1) % 20 == 0:
            log(f"{i + 1}/{len(shards)} parts, {len(partial)} pairs, {time.perf_counter() - t0:.0f} s")
    arrays = {
        "partial": np.stack(partial),
        "part": np.asarray(part, dtype=np.int64),
        "center": np.asarray(center, dtype=np.float64),
        "scale": np.asarray(scale, dtype=np.float64),
        "preset": np.asarray(preset, dtype=np.str_),
        "complete": np.stack(comp),
        "complete_normals": np.stack(comp_n),
        "family": np.asarray(family, dtype=np.str_),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name("." + out.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)  # type: ignore[arg-type]  # numpy stub: **kwds could fill allow_pickle
    tmp.replace(out)
    return {"parts": len(comp), "pairs": len(partial), "seconds": time.perf_counter() - t0}


@dataclass(frozen=True)
class PairSet:
    """A loaded cache (fields as in the module docstring)."""

    partial: np.ndarray
    part: np.ndarray
    center: np.ndarray
    scale: np.ndarray
    preset: np.ndarray
    complete: np.ndarray
    complete_normals: np.ndarray
    family: np.ndarray

    def __len__(self) -> int:
        return len(self.partial)

    def target(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Pair ``i``'s complete surface samples in the partial's unit frame: ((K, 3), (K, 3) normals)."""
        pts = (self.complete[self.part[i]].astype(np.float64) - self.center[i]) * self.scale[i]
        return pts.astype(np.float32), self.complete_normals[self.part[i]]


def load_cache(path: Path) -> PairSet:
    """Read a cache written by ``build_cache``."""
    with np.load(path, allow_pickle=False) as z:
        return PairSet(**{k: z[k] for k in z.files})


def main() -> None:
    """Command line: cut the pair cache from the shards under ``--shards`` into ``--out``, as one file
    or, with ``--chunk``, as numbered files of that many parts each (existing ones are skipped, so a
    stopped build resumes).
    """
    import typer

    def build(
        shards: Path = typer.Option(..., help="folder of dataset shards (*.npz)"),
        out: Path = typer.Option(..., help="the cache file (with --chunk: the stem of numbered files)"),
        limit: int | None = typer.Option(None, help="use the first LIMIT shards only"),
        presets: str = typer.Option(",".join(TRAIN_PRESETS), help="scanner presets, comma-separated"),
        chunk: int = typer.Option(0, help="parts per cache file (0: one file)"),
    ) -> None:
        """Build the completion pair cache from dataset shards."""
        paths = sorted(shards.glob("*.npz"))[:limit]
        cfg = PairConfig(presets=tuple(presets.split(",")))
        if chunk <= 0:
            print(build_cache(paths, out, cfg, log=lambda m: print(m, flush=True)), flush=True)
            return
        # chunked: training can start on the first files while the rest are cut
        for k in range(0, len(paths), chunk):
            part = out.with_name(f"{out.stem}_{k // chunk:03d}.npz")
            if not part.exists():
                print(part.name, build_cache(paths[k : k + chunk], part, cfg, log=lambda m: None), flush=True)

    typer.run(build)


if __name__ == "__main__":
    main()
