"""Which artifact store a process uses: the local one, or S3 when the settings name a bucket.

Apart from both stores so that neither imports the other (``worker.artifacts_s3`` builds on
``worker.artifacts``' helpers).
"""

from __future__ import annotations

from pathlib import Path

from worker.artifacts import ArtifactStore, LocalArtifactStore
from worker.settings import get_settings


def get_store(root: Path, settings=None) -> ArtifactStore:
    """The store in use: ``LocalArtifactStore(root)`` unless the settings (``settings`` or, when
    None, the process's ``get_settings()``) name ``artifact_url=s3://bucket/prefix``; then an
    ``S3ArtifactStore`` that keeps its download cache and upload staging under ``root``.
    (Callers pass ``settings.resolved_artifact_root``; the settings fallback keeps that call.)
    """
    settings = settings if settings is not None else get_settings()
    url = settings.artifact_url
    if not url or not url.startswith("s3://"):
        return LocalArtifactStore(root)
    from worker.artifacts_s3 import S3ArtifactStore, parse_s3_url  # boto3 only where S3 is used

    bucket, prefix = parse_s3_url(url)
    return S3ArtifactStore(
        bucket, prefix, cache_dir=Path(root), endpoint_url=settings.s3_endpoint_url, region=settings.s3_region
    )
