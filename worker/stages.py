"""Stage outputs kept between attempts, so a retried job resumes instead of starting over.

The pipeline (``models.pipeline.reconstruct``) is one call, so the only stage boundary the worker
owns is the load: the parsed cloud is saved as ``jobs/<id>/stages/cloud.npz`` after the first
attempt reads it, and a later attempt (after a killed worker or an expired lease) loads that
instead of parsing a multi-GB E57/LAZ again. Only parses slower than
``Settings.stage_cache_min_seconds`` are kept (a small file is cheaper to parse again than to
store twice). The file is written atomically and tagged with ``source`` (input SHA-256 + read
options), so a restart with other read options never reuses it; it is deleted when the job ends.
"""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np

from models.structures import PointCloud
from worker.artifacts import ArtifactStore

ARRAYS = ("points", "normals", "colors", "intensity", "offset", "scanner_positions", "scan_index")


def stages_prefix(job_id: str) -> str:
    return f"jobs/{job_id}/stages"


def cloud_key(job_id: str) -> str:
    return f"{stages_prefix(job_id)}/cloud.npz"


def save_cloud(store: ArtifactStore, key: str, cloud: PointCloud, source: str) -> None:
    arrays = {name: getattr(cloud, name) for name in ARRAYS if getattr(cloud, name) is not None}
    header = {
        "units": cloud.units,
        "source_format": cloud.source_format,
        "meta": cloud.meta,
        "source": source,
    }
    buffer = io.BytesIO()
    np.savez(buffer, header=np.frombuffer(json.dumps(header, default=str).encode(), dtype=np.uint8), **arrays)
    store.put_bytes(key, buffer.getvalue())


def load_cloud(store: ArtifactStore, key: str, source: str) -> PointCloud | None:
    """The saved cloud, or None when there is none (or it belongs to another input)."""
    if not store.exists(key):
        return None
    with np.load(store.local_path(key), allow_pickle=False) as data:
        header = json.loads(data["header"].tobytes())
        if header.get("source") != source:
            return None
        arrays = {name: data[name] for name in ARRAYS if name in data.files}
    fields = {f.name for f in dataclasses.fields(PointCloud)}
    extra = {k: header[k] for k in ("units", "source_format", "meta") if k in fields}
    return PointCloud(**arrays, **extra)
