"""``grid-prior``: the grid prior (``models.nets.grid_prior``) as a registered method.

Weights ship as ``models/weights/grid_prior.pt`` (a float32 ``state_dict``) with
``grid_prior.json`` (SHA-256, config, provenance); loading checks the hash first and raises
``WeightsUnavailable`` with what is wrong.
"""

from __future__ import annotations

import json
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from models.baselines.implicit import meshing_config
from models.errors import ReconstructionFailed, WeightsUnavailable
from models.meshing import (
    MeshingConfig,
    Occupancy,
    clean_mesh,
    drop_enclosed_cavities,
    extract_coarse_to_fine,
)
from models.methods import GridPriorOptions, MethodResult, ProgressFn, no_progress
from models.nets.grid_prior import (
    QUERY_TERMS,
    GridPriorConfig,
    GridPriorNet,
    LocalTerms,
    grid_inputs,
    query_terms,
)
from models.nets.weights import (
    DEFAULT_CHECKPOINT_DIR,
    GRID_FILE,
    GRID_RECORD,
    GRID_RELEASES,
    grid_prior_record,
    sha256_file,
)
from models.structures import PointCloud


def save_grid_weights(net: GridPriorNet, checkpoint_dir: Path, provenance: dict) -> dict:
    """Write the float32 state dict and its record; returns the record."""
    checkpoint_dir = Path(checkpoint_dir)
    checkpoint_dir.mkdir(parents=True, exist_ok=True)
    path = checkpoint_dir / GRID_FILE
    torch.save({k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}, path)
    record = {
        "file": GRID_FILE,
        "sha256": sha256_file(path),
        "bytes": path.stat().st_size,
        "network": "grid-prior",
        "config": net.config.to_dict(),
        **provenance,
    }
    (checkpoint_dir / GRID_RECORD).write_text(json.dumps(record, indent=2) + "\n")
    return record


@lru_cache(maxsize=4)
def load_grid_prior(checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR) -> GridPriorNet:
    """The shipped network in eval mode; ``WeightsUnavailable`` when missing, altered or unfit."""
    checkpoint_dir = Path(checkpoint_dir)
    record = grid_prior_record(checkpoint_dir)
    path = checkpoint_dir / GRID_FILE
    try:
        config = GridPriorConfig.from_dict(record["config"])
    except (ValueError, KeyError, TypeError) as exc:
        raise WeightsUnavailable(f"{checkpoint_dir / GRID_RECORD} is unreadable: {exc}") from exc
    net = GridPriorNet(config)
    try:
        net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    except (RuntimeError, ValueError) as exc:
        raise WeightsUnavailable(f"{path} does not fit the grid prior's architecture: {exc}") from exc
    return net.eval()


def release_unseen_bias(checkpoint_dir: Path) -> float:
    """The unseen bias a release's record was calibrated with (``calibration.unseen_bias``; 0 when
    the record has none, as the first release's).
    """
    record = json.loads((Path(checkpoint_dir) / GRID_RECORD).read_text())
    return float(record.get("calibration", {}).get("unseen_bias", 0.0))


class GridPriorField:
    """The network's occupancy of one scan: callable (M, 3) unit sphere -> (M,) float32 in [0, 1].

    points: (N, 3) float32 unit sphere; normals: (N, 3) outward; sight: optional SightLines;
    unseen_bias: logit taken off queries far from every point (``unseen_ramp``).
    The feature grid is computed once here; each call decodes only its queries.
    """

    def __init__(
        self, net: GridPriorNet, points: np.ndarray, normals: np.ndarray, sight=None, unseen_bias: float = 0.0
    ):
        self.net, self.config, self.unseen_bias = net, net.config, float(unseen_bias)
        self.terms = LocalTerms(points, normals, self.config.hoppe_k, self.config.hoppe_bandwidth)
        grid = grid_inputs(points, normals, sight, self.config, self.terms)
        with torch.no_grad():
            self.features = net.encode(torch.from_numpy(grid)[None])
        self.queries = 0

    def logits(self, query: np.ndarray) -> np.ndarray:
        """(M,) float32 occupancy logits of query points (M, 3) in the unit sphere; counts them
        in ``queries``.
        """
        q = np.ascontiguousarray(query, dtype=np.float32)
        t = query_terms(self.terms, q, self.config)
        with torch.no_grad():
            out = self.net.decode(self.features, torch.from_numpy(q)[None], torch.from_numpy(t)[None])
        self.queries += len(q)
        logits = out[0].numpy()
        if self.unseen_bias:
            logits = logits - self.unseen_bias * unseen_ramp(t[:, QUERY_TERMS.index("distance")])
        return logits.astype(np.float32, copy=False)

    def __call__(self, query: np.ndarray) -> np.ndarray:
        """(M,) float32 occupancy probabilities (the logits' sigmoid)."""
        return (1.0 / (1.0 + np.exp(-np.clip(self.logits(query), -60, 60)))).astype(np.float32)


def unseen_ramp(distance_cells: np.ndarray) -> np.ndarray:
    """(M,) nearest-point distances in grid cells -> (M,) weights of the unseen bias: 0 within
    one cell of the scan, where the points decide the surface, rising to 1 at three cells, where
    only the prior does.
    """
    return np.clip((np.asarray(distance_cells, np.float32) - 1.0) / 2.0, 0.0, 1.0)


def grid_meshing_config(resolution: int) -> MeshingConfig:
    """``implicit-hoppe``'s coarse-to-fine levels, decoded in larger chunks (one network pass each)."""
    return replace(meshing_config(resolution), chunk_size=131_072)


def reconstruct_grid_prior(
    cloud: PointCloud,
    params: GridPriorOptions,
    progress: ProgressFn = no_progress,
    checkpoint_dir: Path | None = None,
    release: str = "current",
) -> MethodResult:
    """Cloud in the unit sphere with outward normals -> watertight mesh in the same frame; with
    ``params.sight`` the scanners' free space is outside. ``checkpoint_dir`` (default: the
    weights of ``GRID_RELEASES[release]``) holds ``grid_prior.pt`` and its record.
    """
    folder = Path(checkpoint_dir) if checkpoint_dir is not None else GRID_RELEASES[release]
    net = load_grid_prior(folder)
    bias = params.unseen_bias if params.unseen_bias is not None else release_unseen_bias(folder)
    progress("encode", 0.0)
    field = GridPriorField(net, cloud.points, cloud.require_normals(), params.sight, unseen_bias=bias)
    occupancy: Occupancy = field
    carved = None
    if params.sight is not None:
        from models.preprocess.sight import CarvedOccupancy

        carved = occupancy = CarvedOccupancy(field, params.sight)
    config = replace(grid_meshing_config(params.resolution), closing_cells=params.close_gaps)
    result = extract_coarse_to_fine(occupancy, config, lambda s, f: progress("decode", f))
    if len(result.mesh.faces) == 0:
        raise ReconstructionFailed("the grid prior's field has no surface")
    mesh = clean_mesh(result.mesh)
    if release == "solid":  # a solid prior's enclosed voids are guesses; the default stays as it shipped
        mesh = drop_enclosed_cavities(mesh)
    info = {
        "network": "grid-prior",
        "release": release if checkpoint_dir is None else str(checkpoint_dir),
        "queries": field.queries,
        "unseen_bias": bias,
        "close_gaps": params.close_gaps,
    }
    report: dict = {"inference": info}
    if carved is not None:
        report["sight"] = carved.report()
    return MethodResult(mesh=mesh, report=report)
