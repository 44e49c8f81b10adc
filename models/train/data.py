"""Training samples for the occupancy network: parts -> augmented, normalised input clouds,
occupancy queries with exact labels, and the kd-tree neighbourhoods (built here, in the loader
worker, so the training process only runs the network).

A *part source* yields ``TrainPart`` records (a watertight mesh, complete surface samples and
partial scans, all in the part's own frame and units). Sources are a registry:

- ``"shards"``: files written by ``python -m models.data.generate`` and read with
  ``models.data.dataset.load_part`` (the data engineer's format);
- ``"generated"`` / ``"generated-val"``: parts ``indices`` of the train / val split made on
  the fly exactly as ``models.data.generate`` makes them (when shards lag behind);
- ``"primitives"``: small unions of boxes, cylinders and spheres built here with manifold3d,
  with a crude one-sided "scan" (points facing a random viewpoint); for unit tests and for
  development before models.data existed.

Labels are computed on the fly with libigl's fast winding number on the original mesh, after
mapping the queries back through the augmentation, so mirrors (which flip the orientation of a
transformed mesh) cannot corrupt them.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import trimesh

from models.errors import UnknownComponent
from models.nets.config import NetConfig
from models.nets.graph import (
    EncoderGraph,
    build_encoder_graph,
    collate_graphs,
    query_neighbours,
)
from models.preprocess.sampling import farthest_point_sample


@dataclass(frozen=True)
class QueryPool:
    """Queries labelled once per part, in the part's frame (labels cost a winding-number
    evaluation whose set-up dominates for a thousand queries, so a pool is drawn from instead).

    points: (P, 3) float32; inside: (P,) bool; near: (P,) bool (near-surface, else uniform in
    the padded bounding box ``lo``..``hi``: (3,) float64)
    """

    points: np.ndarray
    inside: np.ndarray
    near: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


@dataclass(frozen=True)
class TrainPart:
    """One training part in its own frame and units.

    vertices: (V, 3) float64, faces: (F, 3) int64, a watertight mesh (ground truth)
    surface: (S, 3) float32 complete surface samples
    scans: list of (n_i, 3) float32 partial scans (virtual scanner output); may be empty
    name: family and seed, for logs
    """

    vertices: np.ndarray
    faces: np.ndarray
    surface: np.ndarray
    scans: list[np.ndarray] = field(default_factory=list)
    name: str = ""
    pool: QueryPool | None = None
    """labelled queries computed once per part (``with_query_pool``); None: label on the fly"""
    completions: dict[str, np.ndarray] = field(default_factory=dict, compare=False, repr=False)
    """stage-1 completions of ``scans`` by a hash of the scan's points, filled on first use
    (``completed_scan``); the loader keeps parts, so each scan is completed once per worker"""


@dataclass(frozen=True)
class SampleConfig:
    """How one training sample is drawn from a part."""

    input_points: int = 2048
    """points fed to the encoder (FPS from the chosen input cloud)"""
    queries: int = 1024
    """occupancy queries per sample"""
    near_share: float = 0.5
    """share of queries near the surface (the rest uniform in the box)"""
    near_sigma: float = 0.03
    """std of the Gaussian offset of near-surface queries, in unit-sphere units"""
    box_half_extent: float = 1.05
    """uniform queries fill [-h, h]^3 of the normalised frame (the meshing grid's box)"""
    partial_share: float = 0.7
    """probability that the input is a partial virtual scan (else complete surface samples)"""
    input_noise: float = 0.005
    """std of the Gaussian noise added to the input points, unit-sphere units"""
    rotate: bool = True
    """random rotation (uniform on SO(3))"""
    mirror: bool = True
    """random mirror along each axis with probability 1/2"""
    completion_share: float = 0.0
    """probability that a partial-scan input is replaced by stage 1's output (the shipped
    completion network, ``models.completion``), so the occupancy network is fine-tuned on what
    the two-stage method feeds it (the paper feeds FMPNet's output straight in)"""
    completion_cache: Path | None = None
    """folder of completed scans on disk, shared by workers and runs (``completed_scan``); None:
    completions are kept in memory with their part only"""


#: inputs of the one-part overfit check: complete surface samples, no noise or augmentation
OVERFIT_SAMPLES = SampleConfig(
    input_points=512, queries=4096, partial_share=0.0, input_noise=0.0, rotate=False, mirror=False
)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """(3, 3) float64 rotation, uniform on SO(3) (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def inside_mesh(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(M,) bool: inside a watertight mesh, by libigl's fast winding number > 0.5."""
    import igl

    w = igl.fast_winding_number(
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int64),
        np.ascontiguousarray(points, dtype=np.float64),
    )
    return np.asarray(w) > 0.5


@dataclass(frozen=True)
class Sample:
    """One training sample in the augmented, normalised frame (float32 numpy).

    points: (N, 3) encoder input; graph: its neighbourhoods; queries: (Q, 3);
    query_idx: (Q, k) into the encoded points; labels: (Q,) float32 0/1
    """

    points: np.ndarray
    graph: EncoderGraph
    queries: np.ndarray
    query_idx: np.ndarray
    labels: np.ndarray


def make_sample(part: TrainPart, net: NetConfig, cfg: SampleConfig, rng: np.random.Generator) -> Sample:
    """Augment, normalise by the INPUT cloud (as inference does), sample and label queries."""
    use_scan = part.scans and rng.random() < cfg.partial_share
    scan = int(rng.integers(len(part.scans))) if use_scan else -1
    cloud = np.asarray(part.scans[scan] if use_scan else part.surface, dtype=np.float64)
    if use_scan and cfg.completion_share > 0 and rng.random() < cfg.completion_share:
        cloud = completed_scan(part, scan, cfg.completion_cache)
    # x_aug = (x - c) @ A * s with A a rotation times a mirror; normalise by the input cloud
    a = random_rotation(rng) if cfg.rotate else np.eye(3)
    if cfg.mirror:
        a = a * np.where(rng.random(3) < 0.5, -1.0, 1.0)[None, :]
    c = cloud.mean(axis=0)
    radius = float(np.linalg.norm(cloud - c, axis=1).max()) or 1.0
    s = 1.0 / radius
    pts = ((cloud - c) @ a * s).astype(np.float32)
    if len(pts) > 2 * cfg.input_points:
        # FPS costs O(n * N): a random 2n subset first keeps the loader worker cheap
        pts = pts[rng.choice(len(pts), 2 * cfg.input_points, replace=False)]
    if len(pts) > cfg.input_points:
        pts = pts[farthest_point_sample(pts, cfg.input_points, seed=int(rng.integers(1 << 31)))]
    elif len(pts) < cfg.input_points:
        pts = pts[
            np.concatenate([np.arange(len(pts)), rng.integers(len(pts), size=cfg.input_points - len(pts))])
        ]
    pts = pts + rng.normal(scale=cfg.input_noise, size=pts.shape).astype(np.float32)
    # queries: near the true (complete) surface + uniform in the normalised box
    n_near = int(round(cfg.queries * cfg.near_share))
    h = cfg.box_half_extent
    uni = rng.uniform(-h, h, size=(cfg.queries - n_near, 3))
    if part.pool is None:
        surf = part.surface[rng.integers(len(part.surface), size=n_near)].astype(np.float64)
        near = (surf - c) @ a * s + rng.normal(scale=cfg.near_sigma, size=(n_near, 3))
        q = np.concatenate([near, uni]).astype(np.float32)
        # back to the part's frame for exact labels: x = q / s @ A^-1 + c, A^-1 = A^T
        labels = inside_mesh(part.vertices, part.faces, (q.astype(np.float64) / s) @ a.T + c)
    else:
        pool = part.pool
        near_i = np.flatnonzero(pool.near)
        far_i = np.flatnonzero(~pool.near)
        pick_near = near_i[rng.integers(len(near_i), size=n_near)]
        # a uniform query outside the padded box is outside the part: label 0 without a test;
        # those inside it are swapped for pool queries, uniform in that box and labelled
        uni_part = (uni / s) @ a.T + c
        in_box = np.all((uni_part >= pool.lo) & (uni_part <= pool.hi), axis=1)
        pick_box = far_i[rng.integers(len(far_i), size=int(in_box.sum()))]
        q_part = np.concatenate([pool.points[pick_near], pool.points[pick_box], uni_part[~in_box]])
        labels = np.concatenate(
            [pool.inside[pick_near], pool.inside[pick_box], np.zeros(int((~in_box).sum()), bool)]
        )
        q = ((q_part.astype(np.float64) - c) @ a * s).astype(np.float32)
    labels = labels.astype(np.float32)
    graph, enc = build_encoder_graph(pts, net)
    qi = query_neighbours(enc, q, net.decoder_k)
    return Sample(pts, graph, q, qi, labels)


def completed_cloud(partial: np.ndarray, seed: int) -> np.ndarray:
    """(n, 3) float64 partial scan in the part's frame -> (m, 3) float64 stage-1 completion in
    the same frame, by ``models.completion.scan.complete_scan`` (clean, unit sphere, complete,
    back), the stage ``c2r3d`` runs at inference, minus the auto skip. A scan that the cleaner
    rejects as degenerate is fed as it is (inference would refuse it; training just moves on).
    """
    from models.completion.method import DEFAULT_OPTIONS, get_completion_network
    from models.completion.scan import complete_scan
    from models.errors import InvalidInput

    model, _ = get_completion_network("cpu")
    try:
        return complete_scan(model, partial, DEFAULT_OPTIONS, seed=seed).points.astype(np.float64)
    except InvalidInput:
        return partial


def completed_scan(part: TrainPart, index: int, cache: Path | None = None) -> np.ndarray:
    """(m, 3) float64 stage-1 completion of ``part.scans[index]`` in the part's frame, computed
    once: memoised on the part, and, with ``cache``, stored as ``<cache>/<key>.npy``, the key a
    hash of the scan's points and the completion weights' sha256, so a file can only be reused
    for the same scan through the same network (by another worker, or a later run).

    The completion is seeded by the scan's content, so it is the same wherever it is computed.
    The completion network runs on the CPU, in the loader worker (a 2048-point pass: 0.15-0.2 s
    on 2 cores); a GPU run's trainer never waits for it twice.
    """
    scan = np.ascontiguousarray(part.scans[index], dtype=np.float32)
    digest = hashlib.sha256(scan.tobytes())
    memo = digest.hexdigest()
    done = part.completions.get(memo)
    if done is not None:
        return done
    path = None
    if cache is not None:
        from models.completion.method import get_completion_network

        _, record = get_completion_network("cpu")
        digest.update(str(record.get("sha256", "")).encode())
        path = Path(cache) / f"{digest.hexdigest()[:24]}.npy"
        if path.exists():
            try:
                done = np.load(path).astype(np.float64)
            except (OSError, ValueError):
                done = None  # a torn file (a killed writer): complete again and replace it
    if done is None:
        done = completed_cloud(scan.astype(np.float64), seed=int.from_bytes(digest.digest()[:4], "little"))
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npy")
            np.save(tmp, done.astype(np.float32))
            os.replace(tmp, path)  # atomic: readers see the whole file or none
    part.completions[memo] = done
    return done


def with_query_pool(
    part: TrainPart, seed: int, n_uniform: int = 16_384, n_near: int = 16_384, padding: float = 0.1
) -> TrainPart:
    """``part`` with a labelled query pool: ``n_uniform`` uniform in the bounding box padded by
    ``padding`` x its largest extent, ``n_near`` surface samples offset by N(0, sigma^2),
    sigma = 0.01 or 0.03 x the largest extent (half each; ~0.02 / 0.06 of the unit sphere).
    """
    if part.pool is not None:
        return part
    rng = np.random.default_rng(seed)
    v = part.vertices
    extent = float((v.max(0) - v.min(0)).max())
    lo, hi = v.min(0) - padding * extent, v.max(0) + padding * extent
    uni = rng.uniform(lo, hi, size=(n_uniform, 3))
    surf = part.surface[rng.integers(len(part.surface), size=n_near)].astype(np.float64)
    sig = np.where(rng.random(n_near) < 0.5, 0.01, 0.03)[:, None] * extent
    near = surf + rng.normal(size=(n_near, 3)) * sig
    pts = np.concatenate([near, uni])
    pool = QueryPool(
        pts.astype(np.float32),
        inside_mesh(part.vertices, part.faces, pts),
        np.concatenate([np.ones(n_near, bool), np.zeros(n_uniform, bool)]),
        lo,
        hi,
    )
    return replace(part, pool=pool)


@dataclass(frozen=True)
class Batch:
    """Batched tensors: points (B, N, 3), graph, queries (B, Q, 3), query_idx (B, Q, k), labels (B, Q)."""

    points: torch.Tensor
    graph: EncoderGraph
    queries: torch.Tensor
    query_idx: torch.Tensor
    labels: torch.Tensor


def collate(samples: list[Sample]) -> Batch:
    """Samples stacked into one batch of tensors (same N, Q and k in every sample)."""
    return Batch(
        torch.from_numpy(np.stack([s.points for s in samples])),
        collate_graphs([s.graph for s in samples]),
        torch.from_numpy(np.stack([s.queries for s in samples])),
        torch.from_numpy(np.stack([s.query_idx for s in samples])),
        torch.from_numpy(np.stack([s.labels for s in samples])),
    )


# ---------------------------------------------------------------- part sources


def primitive_part(seed: int, n_surface: int = 20_000) -> TrainPart:
    """A random union of 1-3 boxes / cylinders / spheres (manifold3d, watertight), in [-1, 1]^3."""
    from manifold3d import Manifold

    rng = np.random.default_rng(seed)
    solid = None
    for _ in range(int(rng.integers(1, 4))):
        kind = int(rng.integers(3))
        size = rng.uniform(0.3, 1.0, size=3)
        if kind == 0:
            m = Manifold.cube(tuple(size), center=True)
        elif kind == 1:
            m = Manifold.cylinder(float(size[2]), float(size[0] / 2), -1.0, 32, True)
        else:
            m = Manifold.sphere(float(size[0] / 2), 32)
        rot = tuple(float(v) for v in rng.uniform(0, 90, size=3))
        m = m.rotate(rot).translate(tuple(float(v) for v in rng.uniform(-0.3, 0.3, size=3)))
        solid = m if solid is None else solid + m
    assert solid is not None  # at least one primitive is drawn
    mesh = trimesh.Trimesh(solid.to_mesh().vert_properties[:, :3], solid.to_mesh().tri_verts, process=False)
    surface, fi = trimesh.sample.sample_surface(mesh, n_surface, seed=seed)
    normals = mesh.face_normals[fi]
    scans = []
    for _ in range(2):
        view = rng.normal(size=3)
        view /= np.linalg.norm(view)
        # one-sided "scan": the points facing the viewpoint, thinned; no occlusion (crude)
        keep = (normals @ view > 0.1) & (rng.random(len(surface)) < 0.5)
        scans.append(surface[keep].astype(np.float32))
    return TrainPart(
        np.asarray(mesh.vertices, dtype=np.float64),
        np.asarray(mesh.faces, dtype=np.int64),
        surface.astype(np.float32),
        scans,
        f"primitives-{seed}",
    )


def _primitive_source(seeds: range, data_dir: Path | None) -> Iterator[Callable[[], TrainPart]]:
    for s in seeds:
        yield functools.partial(primitive_part, s)


def _shard_source(seeds: range, data_dir: Path | None) -> Iterator[Callable[[], TrainPart]]:
    from models.data.dataset import load_part

    if data_dir is None:
        raise ValueError("the shards source needs data_dir")
    files = sorted(p for p in Path(data_dir).iterdir() if p.is_file() and not p.name.startswith("."))
    for f in files:

        def load(f: Path = f) -> TrainPart:
            return part_from_shard(load_part(f), f.stem)

        yield load


def part_from_shard(
    ps,
    name: str,
    n_surface: int = 10_000,
    n_pool: int = 16_384,
    max_scans: int = 4,
    max_scan_points: int = 8192,
) -> TrainPart:
    """Adapt the data engineer's ``PartSample`` to a TrainPart, with its stored occupancy
    samples as the query pool (uniform in the padded box first, then near-surface).

    Floor returns are dropped from the scans (the ground truth is the part alone, and a floor
    would dominate the input's normalisation); synthetic outliers are kept, for robustness.
    Only ``n_surface`` surface samples and ``n_pool`` occupancy samples are kept, to bound the
    worker's cache.
    """
    rng = np.random.default_rng(0)
    scans = []
    for clouds in ps.scans.values():
        for cl in clouds:
            pts = np.asarray(cl.points, dtype=np.float32)[~np.asarray(cl.is_floor, dtype=bool)]
            if len(pts) > max_scan_points:
                # make_sample thins to 2 x input_points at random before FPS anyway
                pts = pts[rng.choice(len(pts), max_scan_points, replace=False)]
            if len(pts) >= 64:
                scans.append(pts)
    if len(scans) > max_scans:
        scans = [scans[i] for i in sorted(rng.choice(len(scans), max_scans, replace=False))]
    surf = np.asarray(ps.surface_points, dtype=np.float32)
    if len(surf) > n_surface:
        surf = surf[rng.choice(len(surf), n_surface, replace=False)]
    occ = np.asarray(ps.occ_points, dtype=np.float32)
    near = np.arange(len(occ)) >= int(ps.occ_counts[0])
    keep = rng.choice(len(occ), min(n_pool, len(occ)), replace=False)
    lo, hi = np.asarray(ps.bbox_min, np.float64), np.asarray(ps.bbox_max, np.float64)
    pad = float(ps.occ_padding) * float((hi - lo).max())
    pool = QueryPool(occ[keep], np.asarray(ps.occ_inside, bool)[keep], near[keep], lo - pad, hi + pad)
    return TrainPart(
        np.asarray(ps.mesh_vertices, dtype=np.float64),
        np.asarray(ps.mesh_faces, dtype=np.int64),
        surf,
        scans,
        name,
        pool,
    )


def _generated(
    split: str, make_missing: bool = True
) -> Callable[[range, Path | None], Iterator[Callable[[], TrainPart]]]:
    """Parts ``indices`` of ``split``: read from its shard in ``data_dir`` when that exists
    (``models.data.generate`` may still be writing them), otherwise made on the fly with the same
    family and seed and scanned with three of the generator's presets. With ``make_missing``
    False a missing shard raises FileNotFoundError instead (the stream then draws another part:
    on a loaded 2-core machine, making parts in the loader starves training).
    """

    def source(indices: range, data_dir: Path | None) -> Iterator[Callable[[], TrainPart]]:
        from models.data.generate import part_of, scan_seed, shard_name
        from models.data.parts import make_part
        from models.data.sampling import surface_samples
        from models.data.scanner import SCANNER_PRESETS, scan_mesh_detailed

        presets = [p for p in ("tripod-2-views", "single-view", "noisy") if p in SCANNER_PRESETS]

        def build(index: int) -> TrainPart:
            if data_dir is not None:
                shard = Path(data_dir) / shard_name(split, index)
                if shard.is_file():
                    from models.data.dataset import load_part

                    return part_from_shard(load_part(shard), shard.stem)
            if not make_missing:
                raise FileNotFoundError(f"no shard for part {index} of {split} in {data_dir}")
            fam, seed = part_of(split, index)
            mesh = make_part(fam, seed)
            surf, _ = surface_samples(mesh, 20_000, seed * 1000 + 998)
            scans = []
            for p in presets:
                sc = scan_mesh_detailed(mesh, p, scan_seed(seed, p, 0))
                pts = np.asarray(sc.cloud.points, dtype=np.float32)[~np.asarray(sc.is_floor, dtype=bool)]
                if len(pts) >= 64:
                    scans.append(pts)
            return TrainPart(
                np.asarray(mesh.vertices, np.float64),
                np.asarray(mesh.faces, np.int64),
                np.asarray(surf, np.float32),
                scans,
                f"{fam}-{seed}",
            )

        for i in indices:
            yield functools.partial(build, i)

    return source


#: name -> (seeds, data_dir) -> iterator of part loaders (lazy: parts are built in the worker)
PART_SOURCES: dict[str, Callable[[range, Path | None], Iterator[Callable[[], TrainPart]]]] = {
    "primitives": _primitive_source,
    "shards": _shard_source,
    "generated": _generated("train"),
    "generated-val": _generated("val"),
    "train-shards": _generated("train", make_missing=False),
}


def part_loaders(source: str, seeds: range, data_dir: Path | None) -> list[Callable[[], TrainPart]]:
    """One loader per part of the ``PART_SOURCES`` entry ``source`` over ``seeds``: a callable that
    builds (or loads) its part when called, so nothing is built up front. UnknownComponent for an
    unknown source.
    """
    try:
        fn = PART_SOURCES[source]
    except KeyError:
        raise UnknownComponent("part source", source, list(PART_SOURCES)) from None
    return list(fn(seeds, data_dir))


class OccupancyStream(torch.utils.data.IterableDataset):
    """An endless stream of samples: random part (cached once built), random augmentation.

    ``seed`` and ``epoch_seed`` (the step a run resumed at) make the stream reproducible and
    different after a resume; each worker draws from its own generator.
    """

    def __init__(
        self,
        loaders: list[Callable[[], TrainPart]],
        net: NetConfig,
        cfg: SampleConfig,
        seed: int,
        epoch_seed: int = 0,
        cache_size: int = 1000,
    ):
        super().__init__()
        self.loaders, self.net, self.cfg = loaders, net, cfg
        self.seed, self.epoch_seed, self.cache_size = seed, epoch_seed, cache_size

    def __iter__(self) -> Iterator[Sample]:
        info = torch.utils.data.get_worker_info()
        wid = 0 if info is None else info.id
        rng = np.random.default_rng([self.seed, self.epoch_seed, wid])
        cache: dict[int, TrainPart] = {}
        while True:
            i = int(rng.integers(len(self.loaders)))
            part = cache.get(i)
            if part is None:
                try:
                    part = with_query_pool(self.loaders[i](), seed=i)
                except Exception:
                    continue
                if len(cache) < self.cache_size:
                    cache[i] = part
            yield make_sample(part, self.net, self.cfg, rng)


__all__ = [
    "OVERFIT_SAMPLES",
    "PART_SOURCES",
    "Batch",
    "OccupancyStream",
    "QueryPool",
    "Sample",
    "SampleConfig",
    "TrainPart",
    "collate",
    "completed_cloud",
    "completed_scan",
    "inside_mesh",
    "make_sample",
    "part_loaders",
    "primitive_part",
    "random_rotation",
    "with_query_pool",
]
