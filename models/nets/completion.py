"""The completion network (stage 1 of C2R3D): partial cloud -> coarse -> fine complete cloud.

A light PCN-style design (Yuan et al., 2018) with displacement seeds, chosen because it trains on
a 2-core CPU in under an hour (see models/weights/COMPLETION_CARD.md):

1. **Encoder** (PointNet, two stages as in PCN): shared MLP 3 -> c1 -> c2 per point, max-pool to
   a global feature, concatenated back onto every point, shared MLP -> c3 -> latent, max-pool.
2. **Coarse decoder (displacement seeds)**: the first ``n_coarse`` input points (the caller
   passes the partial in farthest-point order, so they are an FPS subset) each get a shared MLP
   over [their first-stage feature, the latent, their position] that predicts a displacement:
   coarse = seeds + displacement. Unlike PCN's free MLP this starts (last layer near zero) from
   the partial itself, so an undertrained network degrades to "no completion" instead of a blob,
   and training only has to learn where to move seeds into the unseen parts.
3. **Fine decoder** (folding): every coarse point is repeated ``fold`` times, each copy gets a
   2-D grid code, the latent (projected once per cloud) and its coarse position; a small shared
   MLP predicts an offset. fine = coarse repeated + offset, (B, n_coarse * fold, 3).

Layout is channels-last ``(B, N, 3)`` at the boundary; the ``Conv1d`` layers transpose once
inside. The network predicts only points; unit normals of the completed cloud are estimated
afterwards with ``models.preprocess.estimate_normals`` (see ``models.completion.complete``).

Weights: ``completion.pt`` (float32 state dict) and ``completion.json`` (SHA-256, config,
provenance) in a checkpoint directory; ``load_completion`` checks the hash before unpickling and
raises ``WeightsUnavailable`` when missing, corrupt or not matching the architecture.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import cast

import torch
from jaxtyping import Float
from torch import Tensor, nn

from models.errors import WeightsUnavailable

COMPLETION_FILE = "completion.pt"
COMPLETION_RECORD = "completion.json"


@dataclass(frozen=True)
class CompletionConfig:
    """Hyper-parameters of the completion network."""

    input_points: int = 2048
    """points of the partial input (FPS-resampled by the caller)"""
    c1: int = 64
    """first shared-MLP width of the encoder"""
    c2: int = 128
    """width of the first-stage point features (also the first global feature)"""
    c3: int = 256
    """hidden width of the second encoder stage"""
    latent: int = 256
    """global feature (latent code) size (PCN uses 1024; 256 keeps a CPU step cheap)"""
    hidden: int = 256
    """width of the coarse (seed displacement) MLP"""
    n_coarse: int = 512
    """coarse output points = seeds (the first n_coarse input points; <= input_points)"""
    fold: int = 4
    """fine points per coarse point (a sqrt(fold) x sqrt(fold) grid); fine = n_coarse * fold"""
    fold_width: int = 64
    """width of the folding MLP"""
    grid_scale: float = 0.05
    """half-size of the folding grid in unit-sphere units"""

    @property
    def n_fine(self) -> int:
        """Points of the fine output: ``n_coarse * fold``."""
        return self.n_coarse * self.fold

    def to_dict(self) -> dict:
        """The fields as a JSON-ready dict (the form stored next to the weights)."""
        return asdict(self)


def _shared_mlp(widths: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(widths)):
        layers.append(nn.Conv1d(a, b, 1))
        if i < len(widths) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class CompletionNetwork(nn.Module):
    """partial (B, N, 3) unit sphere, FPS order -> (coarse (B, n_coarse, 3), fine (B, n_fine, 3)) same frame."""

    grid: Tensor
    """(fold, 2) folding grid codes, a non-persistent buffer"""

    def __init__(self, config: CompletionConfig = CompletionConfig()):
        super().__init__()
        c = config
        side = int(round(c.fold**0.5))
        if side * side != c.fold:
            raise ValueError(f"fold must be a square, got {c.fold}")
        self.config = c
        self.first = _shared_mlp([3, c.c1, c.c2])
        self.second = _shared_mlp([2 * c.c2, c.c3, c.latent])
        self.coarse = _shared_mlp([c.c2 + c.latent + 3, c.hidden, c.hidden // 2, 3])
        self.project = nn.Linear(c.latent, c.fold_width)
        self.folding = _shared_mlp([c.fold_width + 2 + 3, c.fold_width, c.fold_width, 3])
        lin = torch.linspace(-c.grid_scale, c.grid_scale, side)
        grid = torch.stack(torch.meshgrid(lin, lin, indexing="ij"), dim=-1).reshape(-1, 2)
        self.register_buffer("grid", grid, persistent=False)
        # start from "no completion": seeds stay put, folds stay tight
        # _shared_mlp always ends with a Conv1d layer
        for last in (cast(nn.Conv1d, self.coarse[-1]), cast(nn.Conv1d, self.folding[-1])):
            nn.init.normal_(last.weight, std=1e-3)
            assert last.bias is not None  # Conv1d layers are built with a bias
            nn.init.zeros_(last.bias)

    def encode(self, partial: Float[Tensor, "B N 3"]) -> tuple[Float[Tensor, "B C N"], Float[Tensor, "B L"]]:
        """(first-stage point features (B, c2, N), latent code (B, latent)) of a batch of clouds."""
        if partial.ndim != 3 or partial.shape[-1] != 3:
            raise ValueError(f"partial must be (B, N, 3), got {tuple(partial.shape)}")
        if partial.shape[1] < self.config.n_coarse:
            raise ValueError(f"partial needs >= {self.config.n_coarse} points, got {partial.shape[1]}")
        x = partial.transpose(1, 2)  # (B, 3, N) for Conv1d
        f = self.first(x)
        g = f.max(dim=2, keepdim=True).values
        h = self.second(torch.cat([f, g.expand_as(f)], dim=1))
        return f, h.max(dim=2).values

    def decode(
        self, partial: Float[Tensor, "B N 3"], features: Float[Tensor, "B C N"], latent: Float[Tensor, "B L"]
    ) -> tuple[Float[Tensor, "B S 3"], Float[Tensor, "B F 3"]]:
        """-> coarse (B, n_coarse, 3) = seeds + displacement, fine (B, n_coarse * fold, 3)."""
        c = self.config
        b = latent.shape[0]
        seeds = partial[:, : c.n_coarse]  # (B, S, 3), an FPS subset by the caller's ordering
        code = latent[:, :, None].expand(-1, -1, c.n_coarse)
        feat = torch.cat([features[:, :, : c.n_coarse], code, seeds.transpose(1, 2)], dim=1)
        coarse = seeds + self.coarse(feat).transpose(1, 2)
        rep = coarse.repeat_interleave(c.fold, dim=1)  # (B, F, 3), each coarse point fold times
        grid = self.grid.repeat(c.n_coarse, 1)[None].expand(b, -1, -1)  # (B, F, 2)
        proj = self.project(latent)[:, None, :].expand(-1, rep.shape[1], -1)  # (B, F, W)
        fold_in = torch.cat([proj, grid, rep], dim=2).transpose(1, 2)  # (B, W + 5, F)
        fine = rep + self.folding(fold_in).transpose(1, 2)
        return coarse, fine

    def forward(
        self, partial: Float[Tensor, "B N 3"]
    ) -> tuple[Float[Tensor, "B S 3"], Float[Tensor, "B F 3"]]:
        """Partial (B, N, 3) in farthest-point order -> (coarse (B, n_coarse, 3), fine (B, n_fine, 3))."""
        features, latent = self.encode(partial)
        return self.decode(partial, features, latent)


def count_parameters(model: nn.Module) -> int:
    """Scalar parameters in ``model`` (trainable or not)."""
    return sum(p.numel() for p in model.parameters())


def save_completion(model: CompletionNetwork, checkpoint_dir: Path, provenance: dict | None = None) -> dict:
    """Write ``completion.pt`` (float32 state dict) and its hash record ``completion.json``."""
    from models.checkpoints import sha256_file

    checkpoint_dir = Path(checkpoint_dir)
    checkpoint_dir.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu").float().contiguous() for k, v in model.state_dict().items()}
    path = checkpoint_dir / COMPLETION_FILE
    torch.save(state, path)
    record = {
        "file": COMPLETION_FILE,
        "sha256": sha256_file(path),
        "bytes": path.stat().st_size,
        "network": "c2r3d-completion",
        "config": model.config.to_dict(),
        **(provenance or {}),
    }
    (checkpoint_dir / COMPLETION_RECORD).write_text(json.dumps(record, indent=2) + "\n")
    return record


def load_completion(checkpoint_dir: Path, device: str = "cpu") -> tuple[CompletionNetwork, dict]:
    """The hash-checked completion network in ``eval()`` mode and its record.

    Raises ``WeightsUnavailable`` for a missing or unreadable record, a missing file, a hash
    mismatch, or a state dict that does not fit the recorded config.
    """
    from models.checkpoints import sha256_file

    checkpoint_dir = Path(checkpoint_dir)
    record_path = checkpoint_dir / COMPLETION_RECORD
    fix = "train with `python -m models.train.completion` and export with --export-dir models/weights"
    if not record_path.is_file():
        raise WeightsUnavailable(f"no completion weights record {record_path}; {fix}")
    try:
        record = json.loads(record_path.read_text())
        config = CompletionConfig(**record["config"])
    except (ValueError, KeyError, TypeError) as e:
        raise WeightsUnavailable(f"unreadable completion record {record_path}: {e}") from e
    path = checkpoint_dir / record.get("file", COMPLETION_FILE)
    if not path.is_file():
        raise WeightsUnavailable(f"completion weights {path} are missing; {fix}")
    if sha256_file(path) != record.get("sha256"):
        raise WeightsUnavailable(f"completion weights {path} do not match their SHA-256 record (corrupt?)")
    model = CompletionNetwork(config)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        model.load_state_dict(state)
    except (RuntimeError, ValueError, KeyError) as e:
        raise WeightsUnavailable(f"completion weights {path} do not fit the network: {e}") from e
    return model.to(device).eval(), record


__all__ = [
    "COMPLETION_FILE",
    "COMPLETION_RECORD",
    "CompletionConfig",
    "CompletionNetwork",
    "count_parameters",
    "load_completion",
    "save_completion",
]
