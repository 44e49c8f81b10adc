"""Recognise an open 2.5-D scan (terrain, a floor, a wall) before a part method runs on it.

A learned prior of solid parts closes what it sees into a part; an aerial tile or a floor has no
inside to close, and the prior finds no surface at all. Such a scan is flat (its thinnest
principal direction is a small share of its longest) and larger than the parts and machines the
prior is for. A flat scan of a part-sized object (a plate, a sheet-metal part) is not one: it
stays with the part methods.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from models.structures import METRES_PER_UNIT

#: thinnest over longest principal standard deviation below which a scan is flat
FLAT_RATIO = 0.1
#: longest extent from which a flat scan is a surface of a site rather than a part
SITE_SIZE_M = 5.0
#: the method that reconstructs an open surface as a closed sheet that follows it
OPEN_SURFACE_METHOD = "implicit-hoppe"


def open_surface_reason(points: Float[np.ndarray, "N 3"], units: str) -> str | None:
    """Why ``points`` (N, 3) in ``units`` are an open 2.5-D surface, or None when they may be a
    part (including when the units are unknown: size cannot be judged).
    """
    p = np.asarray(points, dtype=np.float64)
    # runs before the input is validated: unusable points are the validation's to report
    p = p[np.isfinite(p).all(axis=1)]
    if units not in METRES_PER_UNIT or units == "unknown" or len(p) < 10:
        return None
    extent_m = float(np.ptp(p, axis=0).max()) * METRES_PER_UNIT[units]
    if extent_m < SITE_SIZE_M:
        return None
    sample = p[:: max(1, len(p) // 50_000)]
    std = np.sqrt(np.maximum(np.linalg.eigvalsh(np.cov((sample - sample.mean(axis=0)).T)), 0.0))
    ratio = float(std[0] / max(std[-1], 1e-300))
    if ratio >= FLAT_RATIO:
        return None
    return (
        f"an open 2.5-D surface (terrain, a floor or a wall): {extent_m:.3g} m across and flat "
        f"(thickness {100 * ratio:.1f} % of its spread), with no inside for a part method to close"
    )


__all__ = ["FLAT_RATIO", "OPEN_SURFACE_METHOD", "SITE_SIZE_M", "open_surface_reason"]
