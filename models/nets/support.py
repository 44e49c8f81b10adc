"""Support-plane prior: a part scanned standing on a table or floor has nothing below its base.

Scanners around a standing part never see its underside, and the occupancy network closes it
where it guesses, often with a bulge below the part's true base. Where the scan says the part
stood on a plane, the learned field is intersected with the half-space above it:

    occ'(x) = min(occ(x), sigmoid((x_z - height) / cell + logit(level)))

which crosses the iso-level exactly at ``height`` and leaves the field untouched a few cells
above it; queries more than ``skip_cells`` below the plane skip the network.

The prior applies (``support_plane``) only where the scan shows the part stood: the cloud has
scanner positions and oriented normals (a registered, levelled scan set: the virtual scanner's
and E57 poses, z up), every scanner stands above the base, the observed points within
``rim_cells`` grid cells of the base (its rim) span at least ``min_rim_span`` of the cloud's x and
y extents, and the scanners saw the rim well (median cosine of the incidence angle at least
``min_rim_incidence``): a wall in plain view that ends at one height ends there because something
held it. Where the lowest points were seen at grazing incidence the surface turns away from the
scanners and may go on below them (a pipe lying on its side), so it is left alone; so is a cloud
without poses (a single depth camera's frame is not levelled). Known limits: a part whose base
was hidden (on a plinth, in clutter) is cut at its lowest observed points; tiled reconstruction
(``models.scene.providers``) applies neither this prior nor anchoring yet.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from jaxtyping import Float


@dataclass(frozen=True)
class SupportConfig:
    """When the scan counts as standing on a plane, and where the plane is."""

    base_quantile: float = 0.001
    """the base height is this quantile of the observed z (a stray point below the part does not
    move it)"""
    rim_cells: float = 1.0
    """observed points less than this many grid cells above the base form its rim"""
    min_rim_span: float = 0.5
    """the rim's x and y extents, each as a share of the cloud's, must reach this"""
    min_rim_incidence: float = 0.34
    """the median cosine of the incidence angle at the rim must reach this (cos 70 degrees; the
    virtual scanner keeps every return below 50-60 degrees and none beyond 80-85)"""
    skip_cells: float = 3.0
    """queries this many grid cells below the plane are outside without asking the network"""


def _incidence_cosines(points, normals, scanners, scan_index) -> np.ndarray:
    """(R,) cosine between each point's normal and the direction to its own scanner (the best of
    all scanners when the view of each point is unknown).
    """
    to_scanners = scanners[None, :, :] - points[:, None, :]  # (R, S, 3)
    to_scanners /= np.maximum(np.linalg.norm(to_scanners, axis=2, keepdims=True), 1e-12)
    cosines = np.einsum("rsc,rc->rs", to_scanners, normals)
    if scan_index is not None and len(scanners) > int(np.max(scan_index)):
        return cosines[np.arange(len(points)), scan_index]
    return cosines.max(axis=1)


def support_plane(
    points: Float[np.ndarray, "N 3"],
    normals: Float[np.ndarray, "N 3"] | None,
    scanner_positions: Float[np.ndarray, "S 3"] | None,
    cell: float,
    config: SupportConfig = SupportConfig(),
    scan_index: np.ndarray | None = None,
) -> tuple[float | None, dict]:
    """The height of the plane the scanned part stood on (z, points' frame) or None, and a report
    {"applied", "height", "rim_span", "rim_incidence"} (rim_span: the smaller of the rim's x and y
    shares; rim_incidence: the median cosine). ``normals``: outward unit normals; ``scan_index``
    (N,): each point's scanner, or None.
    """
    report: dict = {"applied": False, "height": None, "rim_span": None, "rim_incidence": None}
    p = np.asarray(points, dtype=np.float64)
    if scanner_positions is None or len(scanner_positions) == 0 or normals is None or len(p) < 16:
        return None, report
    scanners = np.asarray(scanner_positions, np.float64)
    z = p[:, 2]
    height = float(np.quantile(z, config.base_quantile))
    if not (scanners[:, 2] > height).all():
        return None, report
    on_rim = (z >= height) & (z < height + config.rim_cells * cell)
    rim = p[on_rim]
    extent = np.ptp(p[:, :2], axis=0)
    if len(rim) < 2 or not (extent > 0).all():
        return None, report
    span = float((np.ptp(rim[:, :2], axis=0) / extent).min())
    views = None if scan_index is None else np.asarray(scan_index).reshape(-1)[on_rim]
    rim_normals = np.asarray(normals, np.float64)[on_rim]
    incidence = float(np.median(_incidence_cosines(rim, rim_normals, scanners, views)))
    report.update(rim_span=span, rim_incidence=incidence)
    if span < config.min_rim_span or incidence < config.min_rim_incidence:
        return None, report
    report.update(applied=True, height=height)
    return height, report


class SupportedOccupancy:
    """``field`` intersected with the half-space above ``height`` (module docstring): callable
    (M, 3) float32 -> (M,) float32 in [0, 1].
    """

    def __init__(
        self,
        field: Callable[[np.ndarray], np.ndarray],
        height: float,
        cell: float,
        level: float,
        config: SupportConfig = SupportConfig(),
    ):
        self.field = field
        self.height, self.cell = float(height), float(cell)
        self.shift = float(np.log(level / (1.0 - level)))
        self.skip_below = self.height - config.skip_cells * self.cell

    def __call__(self, query: Float[np.ndarray, "M 3"]) -> np.ndarray:
        """(M,) float32 occupancy in [0, 1] at queries (M, 3): the field's value, capped by a sigmoid in z
        that is the iso-level at ``z = height``, tends to 1 above it and to 0 below.

        Queries more than ``skip_cells`` cells below the plane are 0 without asking the field, which
        spares a network the decoding of the empty space under the support.
        """
        q = np.ascontiguousarray(query, dtype=np.float32)
        out = np.zeros(len(q), np.float32)
        ask = q[:, 2] >= self.skip_below
        if ask.any():
            above = 1.0 / (
                1.0 + np.exp(np.clip(-((q[ask, 2] - self.height) / self.cell + self.shift), -60, 60))
            )
            out[ask] = np.minimum(np.asarray(self.field(q[ask]), np.float32), above.astype(np.float32))
        return out


__all__ = ["SupportConfig", "SupportedOccupancy", "support_plane"]
