"""Scan anchoring: the scan's own field where the scanner saw the surface, the network's elsewhere.

The light CPU-trained occupancy network places an observed wall a voxel or two off and rounds
small observed detail (gear teeth, flange bolt holes) away; where the scanner saw the surface,
a classical field of the oriented scan points is exact up to the scan's noise. The completion
and occupancy networks are needed where the scanner saw nothing. So the learned methods query

    occ(x) = w(x) h(x) + (1 - w(x)) f(x),   w(x) = clip((far - d(x)) / (far - near), 0, 1)

with f the network's occupancy, d(x) the distance from x to the nearest observed point, and h
the smoothed Hoppe field of the observed points (``models.baselines.implicit.HoppeOccupancy``)
shifted so that it crosses the network's iso-level exactly at its own surface
(``h = sigmoid(-sdf / width + logit(level))``). Near a seen wall (d < ``near`` grid cells) the
surface is the scan's; beyond ``far`` cells it is the network's; between them the two blend, so
the mesh has no seam. Queries with w = 1 skip the network, so an anchored mesh also decodes fewer
queries.

Mode ``auto`` anchors only scans whose noise estimate (``models.preprocess.view_noise_estimate``:
in point spacings, measured per scanner view) is below ``AnchorConfig.max_noise``: the Hoppe
field of a scan with ranging noise is unreliable, and there the network alone is better
(docs/benchmarks.md). ``on`` anchors every scan,
``off`` none (the network's field as the paper defines it). Known limit: tiled reconstruction
(``models.scene.providers``) does not anchor its tiles yet.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

from models.baselines.implicit import HoppeOccupancy
from models.methods import check_anchor
from models.preprocess import view_noise_estimate


@dataclass(frozen=True)
class AnchorConfig:
    """Where the scan's field takes over from the network's."""

    near: float = 2.0
    """distance to the nearest observed point, in grid cells, below which the scan's field alone
    decides"""
    far: float = 4.0
    """grid cells beyond which the network alone decides (linear blend in between)"""
    max_noise: float = 0.4
    """``auto`` anchors scans whose noise estimate (per view) is below this, in point spacings:
    between the scanner presets without extra ranging noise and most ``noisy`` scans"""

    def __post_init__(self) -> None:
        if not 0 <= self.near < self.far:
            raise ValueError(f"anchor needs 0 <= near < far, got {self.near}, {self.far}")


class AnchoredOccupancy:
    """The blend of the module docstring: callable (M, 3) float32 -> (M,) float32 in [0, 1]."""

    def __init__(
        self,
        field: Callable[[np.ndarray], np.ndarray],
        points: Float[np.ndarray, "N 3"],
        normals: Float[np.ndarray, "N 3"],
        near: float,
        far: float,
        level: float,
    ):
        """field: the network's occupancy; points, normals: the observed scan with outward unit
        normals, same frame; near, far: in that frame's units; level: the field's iso-level.
        """
        self.field = field
        self.scan = HoppeOccupancy(points, normals)
        self.index = self.scan.index
        self.near, self.far = float(near), float(far)
        self.shift = float(np.log(level / (1.0 - level)))
        self.queries = 0
        """queries the network's field was asked for"""

    def weight(self, query: Float[np.ndarray, "M 3"]) -> np.ndarray:
        """(M,) float32: the scan field's share at each query."""
        d = self.index.query(np.ascontiguousarray(query, dtype=np.float32), 1).dists.reshape(-1)
        return np.clip((self.far - d) / (self.far - self.near), 0.0, 1.0).astype(np.float32)

    def __call__(self, query: Float[np.ndarray, "M 3"]) -> np.ndarray:
        """(M,) float32 occupancy in [0, 1] at queries (M, 3) in the field's frame: the scan's own field
        within ``near`` of an observed point, the network's beyond ``far``, linearly blended between.

        The scan's signed distance goes through a sigmoid shifted so that its zero crossing lands on
        the network's iso-level, so both fields put their surface at the same level before blending.
        """
        q = np.ascontiguousarray(query, dtype=np.float32)
        w = self.weight(q)
        out = np.zeros(len(q), np.float32)
        needs_network = w < 1.0
        if needs_network.any():
            out[needs_network] = np.asarray(self.field(q[needs_network]), np.float32)
            self.queries += int(needs_network.sum())
        seen = w > 0.0
        if seen.any():
            sdf = self.scan.signed_distance(q[seen])
            h = 1.0 / (1.0 + np.exp(np.clip(sdf / self.scan.width - self.shift, -60.0, 60.0)))
            out[seen] = w[seen] * h + (1.0 - w[seen]) * out[seen]
        return out


def should_anchor(
    mode: str, points: Float[np.ndarray, "N 3"], normals, config: AnchorConfig, scan_index=None
) -> tuple[bool, dict]:
    """Whether ``mode`` anchors this scan, and a report {"mode", "anchored", "noise_estimate",
    "max_noise"} (the estimate only where ``auto`` needed it). ``scan_index`` (N,) int, the view
    of each point, or None: ``auto`` measures the noise per view (``view_noise_estimate``).
    """
    check_anchor(mode)
    report: dict = {"mode": mode, "anchored": False, "noise_estimate": None, "max_noise": config.max_noise}
    if mode == "off" or normals is None or len(points) < 4:
        return False, report
    if mode == "auto":
        report["noise_estimate"] = view_noise_estimate(points, scan_index)
        if report["noise_estimate"] >= config.max_noise:
            return False, report
    report["anchored"] = True
    return True, report


def anchored_field(
    field: Callable[[np.ndarray], np.ndarray],
    points: Float[np.ndarray, "N 3"],
    normals: Float[np.ndarray, "N 3"],
    cell: float,
    level: float,
    config: AnchorConfig = AnchorConfig(),
) -> AnchoredOccupancy:
    """``field`` anchored to the observed ``points`` (outward ``normals``); ``cell``: the grid's
    cell size in the points' frame (``near`` and ``far`` are in cells).
    """
    return AnchoredOccupancy(field, points, normals, config.near * cell, config.far * cell, level)


__all__ = ["AnchorConfig", "AnchoredOccupancy", "anchored_field", "should_anchor"]
