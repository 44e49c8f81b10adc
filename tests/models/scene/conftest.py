"""Synthetic scenes for the scene tests: parts from ``models.data`` on a floor, two tripods."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest
import trimesh

from models.data.parts import make_part
from models.data.scanner import SCANNER_PRESETS, ScanResult, scan_mesh_detailed


@dataclass(frozen=True)
class SyntheticScene:
    parts: list[trimesh.Trimesh]
    """each part in mm, resting on z = 0, in the scene frame"""
    families: list[str]
    scan: ScanResult
    """the scan with per-point truth (is_floor, face_index into the concatenated parts)"""
    part_of_face: np.ndarray
    """(F,) part index of every face of the concatenated scene mesh"""


def build_scene(
    families: list[str], spacing: float = 120.0, seed: int = 1, max_rays: int = 60_000
) -> SyntheticScene:
    """Parts in a row along x with ``spacing`` mm gaps, scanned from the front and the back
    (two tripod positions, 1.4 m away, 0.9 m up) with the floor in view.
    """
    parts, x = [], 0.0
    for i, family in enumerate(families):
        m = make_part(family, i)
        m.apply_translation([x - m.bounds[0, 0], -m.bounds[:, 1].mean(), 0.0])
        x = m.bounds[1, 0] + spacing
        parts.append(m)
    scene = trimesh.util.concatenate(parts)
    part_of_face = np.concatenate([np.full(len(p.faces), k) for k, p in enumerate(parts)])
    cx = float(scene.bounds[:, 0].mean())
    tripods = np.array([[cx, -1400.0, 900.0], [cx + 200.0, 1400.0, 900.0]])
    config = replace(
        SCANNER_PRESETS["tripod-2-views"],
        floor=True,
        floor_size=0.6,
        max_rays=max_rays,
        min_rays=max_rays // 2,
    )
    scan = scan_mesh_detailed(scene, config, seed=seed, units="mm", scanner_positions=tripods)
    return SyntheticScene(parts, list(families), scan, part_of_face)


@pytest.fixture(scope="session")
def three_part_scene() -> SyntheticScene:
    return build_scene(["flange", "bearing_block", "shaft"])


@pytest.fixture(autouse=True)
def _outputs_conform(conforming_outputs):
    """Every file these tests export is checked by the format validators."""
    yield
