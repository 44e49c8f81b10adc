"""Shipped network weights: writing them with a SHA-256 record, loading them hash-checked.

Layout of a checkpoint directory (``models/weights/`` in the repository):

- ``occupancy.pt``: the occupancy network's ``state_dict`` (tensors only, loadable with
  ``torch.load(..., weights_only=True)``);
- ``occupancy.json``: ``{"file": "occupancy.pt", "sha256": ..., "network": "c2r3d-occupancy",
  "net_config": {...}, ...}`` plus provenance (steps, wall time, validation IoU).

Loading checks the hash before unpickling anything and raises ``WeightsUnavailable`` (code
``weights_unavailable``) with a message that says what is wrong and how to fix it, for a missing
file, a hash mismatch, an unreadable record or weights that do not fit the architecture.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from models.errors import UnknownComponent, WeightsUnavailable
from models.nets.config import NetConfig
from models.nets.occupancy import OccupancyNetwork, build_network
from models.nets.weights import DEFAULT_CHECKPOINT_DIR, sha256_file

OCCUPANCY_FILE = "occupancy.pt"
OCCUPANCY_RECORD = "occupancy.json"


def save_weights(
    model: nn.Module,
    config: NetConfig,
    checkpoint_dir: Path,
    *,
    network: str = "c2r3d-occupancy",
    provenance: dict | None = None,
) -> dict:
    """Write ``occupancy.pt`` (float32 state dict) and its hash record; returns the record."""
    checkpoint_dir = Path(checkpoint_dir)
    checkpoint_dir.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    path = checkpoint_dir / OCCUPANCY_FILE
    torch.save(state, path)
    record = {
        "file": OCCUPANCY_FILE,
        "sha256": sha256_file(path),
        "bytes": path.stat().st_size,
        "network": network,
        "net_config": config.to_dict(),
        **(provenance or {}),
    }
    (checkpoint_dir / OCCUPANCY_RECORD).write_text(json.dumps(record, indent=2) + "\n")
    return record


@dataclass(frozen=True)
class LoadedNetworks:
    """Networks ready for inference (``eval()``, no gradients).

    occupancy: the occupancy network; config: its NetConfig; record: the JSON hash record
    """

    occupancy: OccupancyNetwork
    config: NetConfig
    record: dict


def _unavailable(msg: str, checkpoint_dir: Path, **details) -> WeightsUnavailable:
    return WeightsUnavailable(
        f"{msg} (checkpoint directory {checkpoint_dir}); the shipped weights live in models/weights/ "
        "(git-tracked): restore them with `git checkout -- models/weights` or retrain with "
        "`python -m models.train.occupancy` and export them (docs/training.md)",
        details={"checkpoint_dir": str(checkpoint_dir), **details},
    )


def read_record(checkpoint_dir: Path) -> dict:
    """The hash record, checked for presence and shape (WeightsUnavailable otherwise)."""
    checkpoint_dir = Path(checkpoint_dir)
    rec_path = checkpoint_dir / OCCUPANCY_RECORD
    if not rec_path.is_file():
        raise _unavailable(f"no weights record {OCCUPANCY_RECORD}", checkpoint_dir)
    try:
        record = json.loads(rec_path.read_text())
        _ = record["file"], record["sha256"], record["net_config"]
    except (ValueError, KeyError, TypeError) as e:
        raise _unavailable(f"unreadable weights record {OCCUPANCY_RECORD}: {e}", checkpoint_dir) from None
    return record


def verify_weights(checkpoint_dir: Path) -> dict:
    """Check that the weights file exists and matches its recorded SHA-256; returns the record."""
    checkpoint_dir = Path(checkpoint_dir)
    record = read_record(checkpoint_dir)
    path = checkpoint_dir / Path(record["file"]).name
    if not path.is_file():
        raise _unavailable(f"weights file {path.name} is missing", checkpoint_dir)
    digest = sha256_file(path)
    if digest != record["sha256"]:
        raise _unavailable(
            f"weights file {path.name} is corrupt: SHA-256 {digest[:12]}... does not match the "
            f"recorded {record['sha256'][:12]}...",
            checkpoint_dir,
            expected=record["sha256"],
            actual=digest,
        )
    return record


def load_networks(
    checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR, device: str | torch.device = "cpu"
) -> LoadedNetworks:
    """Hash-check and load the occupancy network from ``checkpoint_dir`` onto ``device``.

    Raises WeightsUnavailable when the weights are missing, corrupt or do not fit.
    """
    checkpoint_dir = Path(checkpoint_dir)
    record = verify_weights(checkpoint_dir)
    try:
        config = NetConfig.from_dict(record["net_config"])
        model = build_network(record.get("network", "c2r3d-occupancy"), config)
    except (TypeError, ValueError, UnknownComponent) as e:
        raise _unavailable(f"weights record does not describe a known network: {e}", checkpoint_dir) from None
    path = checkpoint_dir / Path(record["file"]).name
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        model.load_state_dict(state, strict=True)
    except (RuntimeError, ValueError, EOFError, OSError) as e:
        raise _unavailable(f"weights do not fit the architecture: {str(e)[:300]}", checkpoint_dir) from None
    model.to(device).eval().requires_grad_(False)
    return LoadedNetworks(model, config, record)


__all__ = [
    "DEFAULT_CHECKPOINT_DIR",
    "LoadedNetworks",
    "load_networks",
    "read_record",
    "save_weights",
    "sha256_file",
    "verify_weights",
]
