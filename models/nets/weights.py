"""Where the shipped weights live and whether they are intact, without importing torch.

The readiness check of a process that only validates and queues (the API) asks this module;
loading a network (``models.checkpoints``, ``models.nets.grid_method``) checks the same hash again
and then whether the tensors fit the architecture.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from models.errors import WeightsUnavailable

#: the directory of the weights that ship with the package
DEFAULT_CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "weights"
GRID_FILE = "grid_prior.pt"
GRID_RECORD = "grid_prior.json"
GRID_HINT = "train with `python -m models.train.grid_prior` and export with `export`"
#: the weights folder of each release of the grid prior (``grid-prior``: current, ``grid-prior-solid``: solid)
GRID_RELEASES: dict[str, Path] = {
    "current": DEFAULT_CHECKPOINT_DIR,
    "solid": DEFAULT_CHECKPOINT_DIR / "grid_prior_solid",
}


def sha256_file(path: Path) -> str:
    """The hex SHA-256 digest of the file at ``path``, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def grid_prior_record(checkpoint_dir: Path | None = None, release: str = "current") -> dict:
    """The grid prior's record (config, SHA-256, provenance) once its weights file matches it;
    ``WeightsUnavailable`` saying what is wrong otherwise. ``checkpoint_dir`` (default: the folder
    of ``GRID_RELEASES[release]``) holds ``grid_prior.pt`` and its record.
    """
    checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir is not None else GRID_RELEASES[release]
    record_path, path = checkpoint_dir / GRID_RECORD, checkpoint_dir / GRID_FILE
    if not record_path.is_file() or not path.is_file():
        raise WeightsUnavailable(f"grid prior weights missing in {checkpoint_dir} ({GRID_HINT})")
    try:
        record = json.loads(record_path.read_text())
        record["config"]
    except (ValueError, KeyError, TypeError) as exc:
        raise WeightsUnavailable(f"{record_path} is unreadable: {exc}") from exc
    if sha256_file(path) != record.get("sha256"):
        raise WeightsUnavailable(f"{path} does not match the SHA-256 in {record_path} ({GRID_HINT})")
    return record
