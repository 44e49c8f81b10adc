"""The paper's occupancy network as registered methods (`c2r3d-nocomplete`, the ablations) and its field.

``c2r3d-nocomplete``: stage 2 of the paper alone. The cloud (already in the unit sphere) is
resampled to the network's trained input size by farthest-point sampling, encoded once, and its
occupancy field is meshed coarse-to-fine (``models.meshing.extract_coarse_to_fine``) with
batched decoder queries under ``torch.inference_mode``, at the iso-level recorded with the
weights (calibrated on validation parts, see ``models.train.export``; 0.5 by default). Where
the scan saw the surface the field is anchored to the scan's own (``models.nets.anchor``,
``NetworkOptions.anchor``); the ``MethodResult``'s report says how the field was queried.

Weights load lazily, once per process and device, from ``models/weights/`` through
``models.checkpoints.load_networks`` (hash-checked; ``WeightsUnavailable`` when missing or
corrupt). That cache is the one piece of process state, as the style guide allows for networks.
``ablation-no_dc`` / ``ablation-no_lsa`` / ``ablation-no_ba``: the same stage with the paper's
Table 6 ablations, for the benchmarks; each loads its own weights from
``models/weights/ablations/<flag>/`` (trained by the protocol in models/weights/MODEL_CARD.md).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from jaxtyping import Float

from models.checkpoints import DEFAULT_CHECKPOINT_DIR, LoadedNetworks, load_networks
from models.errors import InvalidInput, ReconstructionFailed
from models.meshing import MeshingConfig, Occupancy, clean_mesh, extract_coarse_to_fine
from models.methods import MethodResult, NetworkOptions, ProgressFn, check_views, no_progress
from models.nets.anchor import AnchorConfig, anchored_field, should_anchor
from models.nets.graph import build_encoder_graph, collate_graphs
from models.nets.occupancy import OccupancyNetwork
from models.nets.support import SupportConfig, SupportedOccupancy, support_plane
from models.ops.knn import KnnIndex
from models.preprocess import farthest_point_sample
from models.preprocess.sight import CarvedOccupancy
from models.structures import PointCloud

_CACHE: dict[tuple[str, str], LoadedNetworks] = {}
_LOCK = threading.Lock()


def get_networks(device: str = "cpu", checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR) -> LoadedNetworks:
    """The hash-checked networks for ``device``, loaded on first use and cached per process."""
    key = (str(Path(checkpoint_dir).resolve()), str(device))
    with _LOCK:
        if key not in _CACHE:
            _CACHE[key] = load_networks(Path(checkpoint_dir), device)
        return _CACHE[key]


def clear_network_cache() -> None:
    """Forget loaded networks (tests, or after new weights were written)."""
    with _LOCK:
        _CACHE.clear()


@dataclass(frozen=True)
class InferenceConfig:
    """How the network is queried."""

    query_chunk: int = 65_536
    """queries per neighbour search (one kd-tree call; bounds the index arrays: chunk x k)"""
    decode_chunk: int = 1024
    """queries per decoder forward pass on the CPU: the (chunk, k, C) activations of each layer
    then stay in the L2/L3 cache (1024 x 32 x 128 floats = 16 MB); at 65 536 every layer wrote
    1 GB to memory and decoding ran ~3x slower (``python -m bench.decoder_speed``). GPUs decode a
    whole ``query_chunk`` per pass."""
    half_precision_on_gpu: bool = True
    """bfloat16 autocast on CUDA devices"""
    half_precision_on_cpu: bool = False
    """bfloat16 autocast on the CPU (worth it only where the CPU has bf16 matrix units, e.g. AMX)"""
    views: int = 4
    """test-time views averaged: view 0 is the input as given, view i > 0 a fixed random rotation
    (a mirror for odd i) of it with its own farthest-point subset; the occupancy is the mean of
    the views' probabilities (each view decodes every query, so the time grows with ``views``;
    the accuracy gained per view is in docs/benchmarks.md)"""
    anchor: AnchorConfig = AnchorConfig()
    """where the scan's own field replaces the network's (``NetworkOptions.anchor``, models.nets.anchor)"""
    support: SupportConfig = SupportConfig()
    """when the field is cut at the plane the part stood on (models.nets.support; with every
    ``NetworkOptions.anchor`` mode but ``off``)"""

    def __post_init__(self) -> None:
        check_views(self.views)


def resample(points: Float[np.ndarray, "N 3"], n: int, seed: int) -> np.ndarray:
    """Exactly ``n`` points: FPS when there are more, all of them plus random repeats when fewer
    (training saw the same repeats for small scans).
    """
    if len(points) > n:
        return points[farthest_point_sample(points, n, seed=seed)]
    if len(points) < n:
        rng = np.random.default_rng(seed)
        return points[
            np.concatenate([np.arange(len(points)), rng.integers(len(points), size=n - len(points))])
        ]
    return points


class NetworkOccupancy:
    """A cloud encoded once; calling it evaluates occupancy at (M, 3) points of the cloud's frame.

    The input is mapped into the frame the network was trained in (centred on the input's
    centroid, scaled so its farthest point lies at radius 1, then multiplied by ``transform``, an
    orthogonal (3, 3) matrix, identity by default), and every query goes through the same map, so
    the pipeline's normaliser and the training one may differ without harm.
    """

    def __init__(
        self,
        net: OccupancyNetwork,
        points: Float[np.ndarray, "N 3"],
        device: str = "cpu",
        config: InferenceConfig = InferenceConfig(),
        transform: Float[np.ndarray, "3 3"] | None = None,
    ):
        self.net, self.device, self.config = net, device, config
        p = np.asarray(points, dtype=np.float64)
        self.center = p.mean(axis=0)
        self.scale = 1.0 / (float(np.linalg.norm(p - self.center, axis=1).max()) or 1.0)
        self.transform = np.eye(3) if transform is None else np.asarray(transform, dtype=np.float64)
        pn = self._to_network(p)
        graph, enc = build_encoder_graph(pn, net.config)
        self.index = KnnIndex(enc)
        self.k = min(net.config.decoder_k, len(enc))
        on_gpu = device.startswith("cuda")
        self.autocast_device = "cuda" if on_gpu else "cpu"
        self.autocast = config.half_precision_on_gpu if on_gpu else config.half_precision_on_cpu
        self.decode_chunk = config.query_chunk if on_gpu else max(1, config.decode_chunk)
        with torch.inference_mode(), self._autocast():
            self.encoded = net.encode(
                torch.from_numpy(pn)[None].to(device), collate_graphs([graph]).to(device)
            )
        self.queries = 0

    def _to_network(self, points: np.ndarray) -> np.ndarray:
        return (((points - self.center) * self.scale) @ self.transform.T).astype(np.float32)

    def _autocast(self):
        return torch.autocast(self.autocast_device, dtype=torch.bfloat16, enabled=self.autocast)

    def __call__(self, points: Float[np.ndarray, "M 3"]) -> Float[np.ndarray, " M"]:
        """(M,) float32 occupancy probabilities of query points in the unit sphere, decoded in
        chunks.
        """
        q = self._to_network(np.asarray(points, dtype=np.float64))
        out = np.empty(len(q), dtype=np.float32)
        step = self.config.query_chunk
        with torch.inference_mode(), self._autocast():
            for s in range(0, len(q), step):
                chunk = torch.from_numpy(q[s : s + step])[None].to(self.device)
                idx = torch.from_numpy(self.index.query(q[s : s + step], self.k).idx)[None].to(self.device)
                for d in range(0, chunk.shape[1], self.decode_chunk):
                    part = slice(d, d + self.decode_chunk)
                    logits = self.net.decode(self.encoded, chunk[:, part], idx[:, part])
                    out[s + d : s + d + logits.shape[1]] = torch.sigmoid(logits.float())[0].cpu().numpy()
        self.queries += len(q)
        return out


def with_views(inference: InferenceConfig, params: NetworkOptions) -> InferenceConfig:
    """``inference`` with the caller's ``params.views`` when set."""
    return inference if params.views is None else replace(inference, views=params.views)


def view_transforms(views: int, seed: int) -> list[np.ndarray]:
    """``views`` orthogonal (3, 3) matrices: the identity, then random rotations (Haar, from
    ``seed``), every second one composed with the mirror x -> -x (training saw both).
    """
    rng = np.random.default_rng(seed + 7919)
    out = [np.eye(3)]
    for i in range(1, views):
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))  # Haar-uniform
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        if i % 2 == 1:
            q = q @ np.diag([-1.0, 1.0, 1.0])
        out.append(q)
    return out


class AveragedOccupancy:
    """The mean of several fields' probabilities at the same (M, 3) points (test-time views)."""

    def __init__(self, fields: list[NetworkOccupancy]):
        if not fields:
            raise ValueError("AveragedOccupancy needs at least one field")
        self.fields = fields

    @property
    def queries(self) -> int:
        """Network decodings so far, over every view."""
        return sum(f.queries for f in self.fields)

    def __call__(self, points: Float[np.ndarray, "M 3"]) -> Float[np.ndarray, " M"]:
        """(M,) float32 occupancy: the mean of every view's field."""
        total = self.fields[0](points).astype(np.float64)
        for f in self.fields[1:]:
            total += f(points)
        return (total / len(self.fields)).astype(np.float32)


def network_field(
    net: OccupancyNetwork,
    points: Float[np.ndarray, "N 3"],
    n: int,
    seed: int,
    device: str = "cpu",
    config: InferenceConfig = InferenceConfig(),
) -> NetworkOccupancy | AveragedOccupancy:
    """The occupancy field of a cloud (any size, unit sphere): ``config.views`` views, each
    resampled to the network's ``n`` input points with its own seed.
    """
    pts = np.asarray(points, dtype=np.float32)
    fields = [
        NetworkOccupancy(net, resample(pts, n, seed + i), device, config, transform)
        for i, transform in enumerate(view_transforms(config.views, seed))
    ]
    return fields[0] if len(fields) == 1 else AveragedOccupancy(fields)


def meshing_config(resolution: int, chunk: int, level: float = 0.5) -> MeshingConfig:
    """Coarse-to-fine from the largest power-of-two divisor of ``resolution`` not below 32."""
    base = resolution
    while base % 2 == 0 and base // 2 >= 32:
        base //= 2
    return MeshingConfig(resolution=resolution, base_resolution=base, chunk_size=chunk, level=level)


def iso_level(loaded: LoadedNetworks) -> float:
    """The occupancy level the weights were calibrated for (``iso_level`` in the weights
    record, chosen on validation parts by ``models.train.export``); 0.5 when absent.
    """
    return float(loaded.record.get("iso_level", 0.5))


def reconstruct_network(
    cloud: PointCloud,
    params: NetworkOptions,
    progress: ProgressFn = no_progress,
    *,
    checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR,
    inference: InferenceConfig = InferenceConfig(),
    observed: PointCloud | None = None,
) -> MethodResult:
    """``c2r3d-nocomplete``: cloud in the unit sphere -> watertight mesh in the same frame, with
    ``report["inference"]``: {"views", "iso_level", "queries" (network decodings, all views),
    "anchor": ``models.nets.anchor.should_anchor``'s report, "support": ``support_plane``'s}.

    ``observed``: the scan the field is anchored to (``params.anchor``, ``models.nets.anchor``;
    outward normals needed, else nothing is anchored); None: ``cloud`` itself. The two-stage
    method passes the scan while ``cloud`` is its completed cloud.
    """
    loaded = get_networks(params.device, checkpoint_dir)
    inference = with_views(inference, params)
    n = loaded.config.input_points
    if len(cloud.points) < loaded.config.neighbours:
        raise InvalidInput(
            f"the network needs at least {loaded.config.neighbours} points, got {len(cloud.points)}",
            code="too_few_points",
        )
    progress("occupancy", 0.0)
    network = network_field(loaded.occupancy, cloud.points, n, params.seed, params.device, inference)
    level = iso_level(loaded)
    config = meshing_config(params.resolution, inference.query_chunk, level)
    scan = cloud if observed is None else observed
    anchor, anchor_report = should_anchor(
        params.anchor, scan.points, scan.normals, inference.anchor, scan.scan_index
    )
    occupancy: Occupancy = network
    cell = 2.0 * config.half_extent / params.resolution
    if anchor:
        occupancy = anchored_field(
            network, scan.points, scan.require_normals(), cell, level, inference.anchor
        )
    support_report: dict = {"applied": False}
    if params.anchor != "off":
        height, support_report = support_plane(
            scan.points, scan.normals, scan.scanner_positions, cell, inference.support, scan.scan_index
        )
        if height is not None:
            occupancy = SupportedOccupancy(occupancy, height, cell, level, inference.support)
    carved = None
    if params.sight is not None:
        # the scanners looked through these queries: outside, and the network is not asked
        carved = occupancy = CarvedOccupancy(occupancy, params.sight, level)
    progress("occupancy", 0.2)

    def extraction_progress(stage: str, fraction: float) -> None:
        progress("occupancy", 0.2 + 0.8 * fraction)

    result = extract_coarse_to_fine(occupancy, config, extraction_progress)
    if len(result.mesh.faces) == 0:
        raise ReconstructionFailed("the occupancy network predicted no surface (empty mesh)")
    progress("occupancy", 1.0)
    mesh = clean_mesh(result.mesh)
    info = {
        "views": inference.views,
        "iso_level": level,
        "queries": network.queries,
        "anchor": anchor_report,
        "support": support_report,
    }
    method_report: dict = {"inference": info}
    if carved is not None:
        method_report["sight"] = carved.report()
    return MethodResult(mesh=mesh, report=method_report)


#: weights of the ablated networks, one directory per flag (``ablation-<flag>`` methods)
ABLATION_DIR = DEFAULT_CHECKPOINT_DIR / "ablations"


def reconstruct_ablation(
    cloud: PointCloud, params: NetworkOptions, progress: ProgressFn = no_progress, *, flag: str
) -> MethodResult:
    """``reconstruct_network`` with the ablated weights of ``flag`` (``ABLATION_DIR / flag``)."""
    return reconstruct_network(cloud, params, progress, checkpoint_dir=ABLATION_DIR / flag)


def weights_ready(checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR) -> bool:
    """True when the shipped weights pass the hash check (readiness probes)."""
    from models.checkpoints import verify_weights
    from models.errors import WeightsUnavailable

    try:
        verify_weights(checkpoint_dir)
    except WeightsUnavailable:
        return False
    return True


__all__ = [
    "ABLATION_DIR",
    "AveragedOccupancy",
    "InferenceConfig",
    "NetworkOccupancy",
    "clear_network_cache",
    "get_networks",
    "iso_level",
    "meshing_config",
    "network_field",
    "reconstruct_ablation",
    "reconstruct_network",
    "resample",
    "view_transforms",
    "weights_ready",
    "with_views",
]
