"""Shared helpers for the I/O tests: small synthetic clouds."""

import numpy as np
import pytest

from models.structures import PointCloud


@pytest.fixture
def cloud() -> PointCloud:
    """200 points on a unit sphere with normals, colours, intensity and two scanner positions."""
    rng = np.random.default_rng(7)
    p = rng.normal(size=(200, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return PointCloud(
        points=p.astype(np.float32),
        normals=p.astype(np.float32),
        colors=rng.integers(0, 256, size=(200, 3), dtype=np.uint8),
        intensity=rng.random(200).astype(np.float32),
        units="mm",
        scanner_positions=np.array([[3, 0, 0], [-3, 0, 0]], dtype=np.float32),
        scan_index=(np.arange(200) % 2).astype(np.int32),
    )
