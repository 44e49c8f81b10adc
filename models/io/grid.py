"""The directions a gridded scan fired into and got nothing back from.

A gridded scan (a PTX section, an E57 scan with row and column indices, an organised PCD) has one
cell per direction the scanner fired; a cell without a return (PTX ``0 0 0``, an E57 cell without
a valid point, a PCD ``NaN``) says where the beam went and met nothing it could measure. The
files store no direction for those cells, so it is recovered from the grid: the returns fix how
the cell indices map onto directions, and the empty cells are mapped the same way.

- ``spherical_directions``: a terrestrial scanner steps azimuth and elevation in equal angles, so
  both are affine in (row, column) (a panoramic sweep's azimuth is unwrapped along its axis).
- ``pinhole_directions``: a depth camera's rays are ``M @ (u, v, 1)`` for one 3x3 matrix ``M``
  (intrinsics and rotation together), fitted by the direct linear transform.

Both refuse (return None) when the returns do not follow the model to within a fraction of one
cell, so a file whose indices are not a sweep gives no directions rather than wrong ones.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

#: the most no-return directions kept per scan; a larger grid keeps every k-th row and column
MAX_NO_RETURNS_PER_SCAN = 2_000_000
#: ... and per file (a file's scan count is untrusted); later scans are thinned to fit
MAX_NO_RETURNS_PER_FILE = 8_000_000
#: fit residual allowed, in cells: the model must place returns within this of their own cell
MAX_RESIDUAL_CELLS = 0.35
#: a grid declaring more cells than this is not taken as a sweep (a header's bounds are untrusted)
MAX_GRID_CELLS = 10**10
#: returns used for the fit
FIT_SAMPLE = 50_000


def grid_strides(rows: int, cols: int, cap: int = MAX_NO_RETURNS_PER_SCAN) -> tuple[int, int]:
    """(row stride, column stride): keep every k-th row and column of a ``rows x cols`` grid so
    that at most about ``cap`` cells are looked at (a bin of the range image spans a few cells,
    so thinning loses little); a grid narrow in one axis is thinned along the other.
    """
    rows, cols = max(int(rows), 1), max(int(cols), 1)
    stride = max(1, int(np.ceil(np.sqrt(rows * cols / cap))))
    if rows < stride:  # one row kept: thin the columns alone
        return rows, max(1, -(-cols // cap))
    if cols < stride:
        return max(1, -(-rows // cap)), cols
    return stride, stride


def spherical_directions(
    cells: Int[np.ndarray, "N 2"],
    directions: Float[np.ndarray, "N 3"],
    empty: Int[np.ndarray, "K 2"],
) -> np.ndarray | None:
    """Unit directions (K, 3) float32 of the ``empty`` (row, column) cells, from the returns'
    cells (N, 2) and directions (N, 3) in the scanner's own frame (z up, the sweep's axes);
    None when azimuth and elevation are not affine in the indices.
    """
    if len(empty) == 0:
        return np.zeros((0, 3), np.float32)
    sample = _fit_sample(cells, directions)
    if sample is None:
        return None
    cells, d = sample
    azimuth = np.arctan2(d[:, 1], d[:, 0])
    elevation = np.arcsin(np.clip(d[:, 2], -1.0, 1.0))
    design = np.column_stack([np.ones(len(cells)), cells])
    el_coef = np.linalg.lstsq(design, elevation, rcond=None)[0]
    az_model = _azimuth_model(cells, azimuth)
    if az_model is None:
        return None
    az_fit = az_model(cells)
    steps = [s for s in (np.hypot(*el_coef[1:]), np.hypot(*az_model.coef[1:])) if s > 0]
    if not steps:
        return None
    cell = min(steps)
    az_err = np.abs(np.angle(np.exp(1j * (azimuth - az_fit)))) * np.cos(elevation)
    el_err = np.abs(elevation - design @ el_coef)
    if np.median(np.maximum(az_err, el_err)) > MAX_RESIDUAL_CELLS * cell:
        return None
    e = np.asarray(empty, np.float64)
    az = az_model(e)
    # cells far outside the returns are extrapolated: never past the poles
    el = np.clip(np.column_stack([np.ones(len(e)), e]) @ el_coef, -np.pi / 2, np.pi / 2)
    out = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    return out.astype(np.float32)


def _azimuth_model(cells: np.ndarray, azimuth: np.ndarray):
    """Azimuth as an affine function of (row, column), unwrapped along the axis it steps with;
    None when neither index orders it.
    """
    centre = np.angle(np.exp(1j * azimuth).mean())
    relative = np.angle(np.exp(1j * (azimuth - centre)))
    if np.ptp(relative) < 1.5 * np.pi:
        coef = np.linalg.lstsq(np.column_stack([np.ones(len(cells)), cells]), relative, rcond=None)[0]
        return _Affine(coef, centre)
    # a panorama: the azimuth axis is the index whose cells agree on the azimuth
    best = None
    for axis in (0, 1):
        index = cells[:, axis].astype(np.int64)
        keys, inverse = np.unique(index, return_inverse=True)
        phasor = np.zeros(len(keys), complex)
        np.add.at(phasor, inverse, np.exp(1j * azimuth))
        counts = np.bincount(inverse, minlength=len(keys))
        agreement = float((np.abs(phasor) / counts).mean())
        if best is None or agreement > best[0]:
            best = (agreement, axis, keys, np.unwrap(np.angle(phasor)))
    assert best is not None  # the loop over both axes always sets it
    agreement, axis, keys, means = best
    if agreement < 0.99 or len(keys) < 2:
        return None
    slope, intercept = np.polyfit(keys.astype(np.float64), means, 1)
    coef = np.zeros(3)
    coef[0], coef[1 + axis] = intercept, slope
    return _Affine(coef, 0.0)


class _Affine:
    def __init__(self, coef: np.ndarray, offset: float):
        self.coef, self.offset = coef, offset

    def __call__(self, cells: np.ndarray) -> np.ndarray:
        return self.offset + np.column_stack([np.ones(len(cells)), cells]) @ self.coef


def pinhole_directions(
    pixels: Int[np.ndarray, "N 2"],
    directions: Float[np.ndarray, "N 3"],
    empty: Int[np.ndarray, "K 2"],
) -> np.ndarray | None:
    """Unit directions (K, 3) float32 of the ``empty`` (u, v) pixels of a pinhole camera, from
    the returns' pixels (N, 2) and their directions (N, 3) from the camera centre, in the cloud's
    frame; None when no single ``M`` with ``d ~ M @ (u, v, 1)`` explains the returns.
    """
    if len(empty) == 0:
        return np.zeros((0, 3), np.float32)
    sample = _fit_sample(pixels, directions)
    if sample is None:
        return None
    pixels, d = sample
    # normalised pixel coordinates keep the linear system well conditioned
    centre, spread = pixels.mean(axis=0), max(float(pixels.std()), 1.0)
    h = np.column_stack([(pixels - centre) / spread, np.ones(len(pixels))])
    # d x (M h) = 0: two independent rows per return, linear in the nine entries of M
    zeros = np.zeros_like(h)
    rows_a = np.hstack([zeros, -d[:, 2:3] * h, d[:, 1:2] * h])
    rows_b = np.hstack([d[:, 2:3] * h, zeros, -d[:, 0:1] * h])
    _, _, vt = np.linalg.svd(np.vstack([rows_a, rows_b]), full_matrices=False)
    m = vt[-1].reshape(3, 3)
    fitted = h @ m.T
    fitted /= np.maximum(np.linalg.norm(fitted, axis=1, keepdims=True), 1e-30)
    if np.median(fitted @ d.mean(axis=0)) < 0:
        m, fitted = -m, -fitted
    error = np.arccos(np.clip(np.einsum("ij,ij->i", fitted, d), -1.0, 1.0))
    # the angle one pixel spans at the image centre
    mid = np.array([[0.0, 0.0, 1.0], [1.0 / spread, 0.0, 1.0]]) @ m.T
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    cell = float(np.arccos(np.clip(mid[0] @ mid[1], -1.0, 1.0)))
    if not cell > 0 or np.median(error) > MAX_RESIDUAL_CELLS * cell:
        return None
    e = np.column_stack([(np.asarray(empty, np.float64) - centre) / spread, np.ones(len(empty))])
    out = e @ m.T
    return (out / np.linalg.norm(out, axis=1, keepdims=True)).astype(np.float32)


def _fit_sample(cells: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The returns a fit uses: (cells (n, 2) float64, unit directions (n, 3) float64) of the
    finite, non-zero ones, at most ``FIT_SAMPLE``; None when fewer than 16 are left.
    """
    cells, directions = np.asarray(cells, np.float64), np.asarray(directions, np.float64)
    ok = np.isfinite(directions).all(axis=1) & (np.abs(directions).sum(axis=1) > 0)
    cells, directions = cells[ok], directions[ok]
    if len(cells) > FIT_SAMPLE:
        pick = np.random.default_rng(0).choice(len(cells), FIT_SAMPLE, replace=False)
        cells, directions = cells[pick], directions[pick]
    if len(cells) < 16:
        return None
    return cells, directions / np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-30)


class NoReturnCollector:
    """Gathers one scan's cells chunk by chunk (a reader streams them) and, at the end of each
    scan, the no-return directions in the cloud's frame; every scan's go into one pair of arrays.

    model: ``"spherical"`` (a scanner's sweep, directions given in its own frame and turned into
    the cloud's by ``rotation``) or ``"pinhole"`` (a camera, directions in the cloud's frame).
    A scan whose grid cannot be fitted, or whose recovery fails, is listed in ``refused``; it
    never makes the file unreadable (the returns are what the reader owes the caller).
    """

    def __init__(self, model: str, seed: int = 0):
        if model not in ("spherical", "pinhole"):
            raise ValueError(f"unknown grid model {model!r}")
        self.model = model
        self.directions: list[np.ndarray] = []
        self.scan_index: list[np.ndarray] = []
        self.refused: list[int] = []
        self._kept = 0
        self._rng = np.random.default_rng(seed)
        self._start_scan((1, 1))

    def _start_scan(self, strides: tuple[int, int]) -> None:
        self.strides = strides
        self._cells: list[np.ndarray] = []
        self._dirs: list[np.ndarray] = []
        self._empty: list[np.ndarray] = []

    def start_scan(self, rows: int, cols: int) -> None:
        """Begins a ``rows x cols`` scan, thinned to the strides of ``grid_strides``."""
        self._start_scan(grid_strides(rows, cols))

    def on_lattice(self, cells: np.ndarray) -> np.ndarray:
        """(n,) bool: the cells (n, 2) this scan's strides keep."""
        return (cells[:, 0] % self.strides[0] == 0) & (cells[:, 1] % self.strides[1] == 0)

    def add(self, cells: np.ndarray, directions: np.ndarray, hit: np.ndarray) -> None:
        """Cells (n, 2) int (row, column) or (v, u); directions (n, 3) of the returns (rows where
        ``hit`` is False are ignored); hit (n,) bool. Only a sample of the returns is kept: the
        fit needs ``FIT_SAMPLE`` of them.
        """
        keep = self.on_lattice(cells)
        returns = np.flatnonzero(keep & hit)
        if len(returns) > FIT_SAMPLE:
            returns = np.sort(self._rng.choice(returns, FIT_SAMPLE, replace=False))
        self._cells.append(cells[returns])
        self._dirs.append(np.asarray(directions[returns], np.float64))
        self._empty.append(cells[keep & ~hit])

    def end_scan(self, scan: int, rotation: np.ndarray | None = None) -> None:
        """Fit the scan's grid and keep its no-return directions (``rotation`` (3, 3), row
        vectors: ``d_cloud = d_scanner @ rotation``; a scale in it is divided out).
        """
        empty = np.concatenate(self._empty) if self._empty else np.zeros((0, 2), np.int64)
        room = MAX_NO_RETURNS_PER_FILE - self._kept
        if len(empty) and room > 0:
            fit = spherical_directions if self.model == "spherical" else pinhole_directions
            found = fit(np.concatenate(self._cells), np.concatenate(self._dirs), empty)
            if found is None:
                self.refused.append(scan)
            else:
                if rotation is not None:
                    turned = found.astype(np.float64) @ np.asarray(rotation, np.float64)
                    found = (
                        turned / np.maximum(np.linalg.norm(turned, axis=1, keepdims=True), 1e-30)
                    ).astype(np.float32)
                if len(found) > room:
                    found = found[:: -(-len(found) // room)]
                self.directions.append(found)
                self.scan_index.append(np.full(len(found), scan, np.int32))
                self._kept += len(found)
        self._start_scan((1, 1))

    def refuse(self, scan: int) -> None:
        """The scan's grid could not be read: no directions from it."""
        self.refused.append(scan)
        self._start_scan((1, 1))

    def result(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(directions (K, 3), scan index (K,)), or None when no scan had a usable grid."""
        if not self.directions:
            return None
        return np.concatenate(self.directions), np.concatenate(self.scan_index)

    def meta(self) -> dict:
        """The reader's meta entries: how many no-return directions were kept, the grid model, and the
        scans whose grid was refused (only when there are some).
        """
        meta = {"no_return_directions": self._kept, "no_return_model": self.model}
        if self.refused:
            meta["no_return_grid_refused"] = self.refused
        return meta
