"""Assemble a ``PointCloud`` from chunks of rows with bounded memory.

Every reader pushes its rows through one ``CloudBuilder`` in chunks. The builder

- drops rows whose x, y or z is not finite and counts them (``meta["dropped_non_finite"]``);
- recentres georeferenced coordinates: when the first finite chunk lies further than
  ``RECENTRE_ABOVE`` units from the origin, a rounded float64 ``offset`` is subtracted (in float64)
  before the cast to float32, so millimetres survive at state-plane magnitudes;
- subsamples to ``max_points`` while reading: each finite row gets a random key from
  ``numpy.random.default_rng(seed)`` and the ``max_points`` smallest keys are kept (a uniform
  sample without replacement, deterministic for a given file and seed, memory O(max_points));
  the kept rows stay in file order;
- converts colours to uint8 with one rule chosen on the first chunk (16-bit values are scaled
  down, 0..1 floats scaled up) so every chunk is treated alike.
"""

from __future__ import annotations

from typing import overload

import numpy as np

from models.errors import InvalidInput
from models.structures import METRES_PER_UNIT, PointCloud

#: coordinates beyond this magnitude (in file units) are recentred into ``PointCloud.offset``
RECENTRE_ABOVE = 1.0e4

#: unit spellings found in files and arguments -> keys of ``METRES_PER_UNIT``
UNIT_ALIASES: dict[str, str] = {
    "m": "m",
    "meter": "m",
    "meters": "m",
    "metre": "m",
    "metres": "m",
    "mm": "mm",
    "millimeter": "mm",
    "millimeters": "mm",
    "millimetre": "mm",
    "millimetres": "mm",
    "cm": "cm",
    "centimeter": "cm",
    "centimeters": "cm",
    "centimetre": "cm",
    "centimetres": "cm",
    "um": "um",
    "micron": "um",
    "microns": "um",
    "km": "km",
    "in": "in",
    "inch": "in",
    "inches": "in",
    "ft": "ft",
    "foot": "ft",
    "feet": "ft",
    "international foot": "ft",
    "us-ft": "us-ft",
    "us_ft": "us-ft",
    "usft": "us-ft",
    "us survey foot": "us-ft",
    "us-survey-foot": "us-ft",
    "foot_us": "us-ft",
    "unknown": "unknown",
}


def normalise_unit(name: str) -> str | None:
    """Map a unit spelling to a ``METRES_PER_UNIT`` key, or None when it is not one we know."""
    key = UNIT_ALIASES.get(name.strip().strip("\"'").lower())
    return key if key in METRES_PER_UNIT else None


def resolve_units(file_units: str | None, override: str | None) -> str:
    """The caller's ``units=`` wins, then what the file says, then metres."""
    if override is not None:
        key = normalise_unit(override)
        if key is None:
            raise InvalidInput(
                f"unknown unit {override!r}; valid: {', '.join(sorted(METRES_PER_UNIT))}",
                code="invalid_option",
                details={"valid": sorted(METRES_PER_UNIT)},
            )
        return key
    return file_units or "m"


def check_max_points(max_points: int | None) -> None:
    """Raises ``invalid_option`` unless ``max_points`` is None or a positive integer (numpy integers too)."""
    if max_points is not None and (not isinstance(max_points, int | np.integer) or max_points < 1):
        raise InvalidInput(
            f"max_points must be a positive integer, got {max_points!r}", code="invalid_option"
        )


class _ColourRule:
    """Chooses once, on the first chunk, how stored colours map to uint8."""

    def __init__(self) -> None:
        self.divisor: float | None = None
        self.multiplier: float = 1.0

    def __call__(self, colors: np.ndarray) -> np.ndarray:
        if colors.dtype == np.uint8:
            return colors
        if self.divisor is None:
            peak = float(np.nanmax(colors)) if colors.size else 0.0
            if np.issubdtype(colors.dtype, np.floating) and peak <= 1.0:
                self.divisor, self.multiplier = 1.0, 255.0
            elif peak > 255.0:
                self.divisor = 257.0  # 16-bit colour (65535 -> 255)
            else:
                self.divisor = 1.0  # 8-bit values stored in a wider type
        scaled = np.asarray(colors, dtype=np.float32) * self.multiplier / self.divisor
        return np.clip(np.rint(np.nan_to_num(scaled)), 0, 255).astype(np.uint8)


class CloudBuilder:
    """Collects chunks of rows; ``build`` returns the ``PointCloud``.

    offset: (3,) float64 to subtract, or None to decide on the first finite chunk
    max_points: keep at most this many rows (uniform random, seeded), or None for all
    """

    def __init__(self, *, max_points: int | None = None, seed: int = 0, offset: np.ndarray | None = None):
        check_max_points(max_points)
        self.max_points = None if max_points is None else int(max_points)
        self.rng = np.random.default_rng(seed)
        self.offset = None if offset is None else np.asarray(offset, dtype=np.float64)
        self.rows_read = 0
        self.dropped = 0
        self._chunks: dict[str, list[np.ndarray]] = {}
        self._keys: list[np.ndarray] = []
        self._order: list[np.ndarray] = []
        self._buffered = 0
        self._colour = _ColourRule()

    def _decide_offset(self, xyz: np.ndarray) -> None:
        if self.offset is not None or len(xyz) == 0:
            return
        if float(np.abs(xyz).max()) > RECENTRE_ABOVE:
            self.offset = np.round(xyz.astype(np.float64).mean(axis=0))
        else:
            self.offset = np.zeros(3)

    def add(
        self,
        xyz: np.ndarray,
        *,
        normals: np.ndarray | None = None,
        colors: np.ndarray | None = None,
        intensity: np.ndarray | None = None,
        scan_index: np.ndarray | None = None,
        local: bool = False,
        known_finite: bool = False,
    ) -> None:
        """Add rows. xyz: (n, 3) any float; normals (n, 3); colors (n, 3) any numeric; intensity (n,);
        scan_index (n,). Every call must pass the same set of attributes. ``local``: xyz already has
        the builder's (explicit) offset removed and is float32-ready; ``known_finite``: the caller
        guarantees finite coordinates (integer-coded formats), so the check is skipped.
        """
        n = len(xyz)
        self.rows_read += n
        if n == 0:
            return
        # min/max propagate NaN and inf: two SIMD reductions, no (n, 3) temporary, in the common case
        if known_finite or (np.isfinite(xyz.min()) and np.isfinite(xyz.max())):
            kept, pick = n, slice(None)
        else:
            finite = np.isfinite(xyz).all(axis=1)
            kept, pick = int(finite.sum()), finite
        self.dropped += n - kept
        if kept == 0:
            return
        if kept != n:
            xyz = xyz[pick]
        if local:
            points = np.asarray(xyz, dtype=np.float32)
        else:
            self._decide_offset(xyz)
            if self.offset is not None and self.offset.any():
                points = (xyz.astype(np.float64) - self.offset).astype(np.float32)
            else:
                points = np.asarray(xyz, dtype=np.float32)
        parts: dict[str, np.ndarray] = {"points": points}
        if normals is not None:
            parts["normals"] = np.asarray(normals[pick], dtype=np.float32)
        if colors is not None:
            parts["colors"] = self._colour(colors[pick])
        if intensity is not None:
            parts["intensity"] = np.asarray(intensity[pick], dtype=np.float32)
        if scan_index is not None:
            parts["scan_index"] = np.asarray(scan_index[pick], dtype=np.int32)
        if self.max_points is not None:
            self._keys.append(self.rng.random(kept))
            order = np.arange(self.rows_read - n, self.rows_read, dtype=np.int64)
            self._order.append(order[pick])
        for name, value in parts.items():
            # copy so that no view into a memory map outlives the read
            self._chunks.setdefault(name, []).append(np.array(value, copy=True) if _is_view(value) else value)
        self._buffered += kept
        # the kept set does not depend on when pruning happens (a row among the smallest keys of
        # the file is among the smallest of any part of it), so prune often: the buffer stays
        # within about twice the cap whatever the file's size
        if self.max_points is not None and self._buffered > self.max_points + max(
            self.max_points, PRUNE_SLACK_ROWS
        ):
            self._prune()

    def _prune(self) -> None:
        """Keep the ``max_points`` rows with the smallest keys among those buffered."""
        keys = np.concatenate(self._keys)
        order = np.concatenate(self._order)
        max_points = self.max_points
        assert max_points is not None  # only a subsampling builder buffers keys to prune
        keep: slice | np.ndarray = slice(None)
        if len(keys) > max_points:
            smallest = np.argpartition(keys, max_points - 1)[:max_points]
            keep = smallest[np.argsort(order[smallest], kind="stable")]
        self._keys = [keys[keep]]
        self._order = [order[keep]]
        for name, chunks in self._chunks.items():
            self._chunks[name] = [np.concatenate(chunks)[keep]]
        self._buffered = len(self._keys[0])

    def build(
        self,
        *,
        source_format: str,
        units: str,
        scanner_positions: np.ndarray | None = None,
        meta: dict | None = None,
        no_returns: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> PointCloud:
        """The finished cloud; raises ``no_points`` / ``all_non_finite`` when nothing is left.
        ``no_returns``: a gridded scan's no-return directions (K, 3) and their scan index (K,).
        """
        meta = dict(meta or {})
        if self.rows_read == 0:
            raise InvalidInput("the file holds no points", code="no_points")
        if self._buffered == 0:
            raise InvalidInput(
                f"all {self.rows_read} points have non-finite coordinates",
                code="all_non_finite",
                details={"rows": self.rows_read},
            )
        if self.max_points is None:
            finite_rows = self._buffered
        else:
            finite_rows = self.rows_read - self.dropped
            self._prune()
        arrays = {
            name: chunks[0] if len(chunks) == 1 else np.concatenate(chunks)
            for name, chunks in self._chunks.items()
        }
        self._chunks = {}
        meta["rows_read"] = self.rows_read
        meta["dropped_non_finite"] = self.dropped
        if self.max_points is not None and finite_rows > self.max_points:
            meta["subsampled_from"] = finite_rows
        normals = arrays.get("normals")
        if normals is not None and not np.isfinite(normals).all():
            # a unit-vector contract cannot hold; better no normals than wrong ones
            normals = None
            meta["normals_dropped"] = "non_finite"
        intensity = arrays.get("intensity")
        if intensity is not None and not np.isfinite(intensity).all():
            intensity = np.nan_to_num(intensity, nan=0.0, posinf=0.0, neginf=0.0)
        return PointCloud(
            points=np.ascontiguousarray(arrays["points"]),
            normals=normals,
            colors=arrays.get("colors"),
            intensity=intensity,
            units=units,
            offset=self.offset if self.offset is not None else np.zeros(3),
            scanner_positions=None
            if scanner_positions is None
            else (
                np.asarray(scanner_positions, dtype=np.float64)
                - (self.offset if self.offset is not None else 0)
            ).astype(np.float32),
            scan_index=arrays.get("scan_index"),
            source_format=source_format,
            meta=meta,
            no_return_directions=None if no_returns is None else np.asarray(no_returns[0], np.float32),
            no_return_scan_index=None if no_returns is None else np.asarray(no_returns[1], np.int32),
        )


def _is_view(a: np.ndarray) -> bool:
    return a.base is not None


#: rows per chunk when reading structured binary records
CHUNK_ROWS = 2_000_000
#: rows a subsampling builder buffers beyond its cap (at least) before it prunes back to the cap
PRUNE_SLACK_ROWS = 1_000_000


@overload
def _columns(rows: np.ndarray, names: tuple[str, ...], dtype) -> np.ndarray: ...
@overload
def _columns(rows: np.ndarray, names: tuple[str, ...] | None, dtype) -> np.ndarray | None: ...
def _columns(rows: np.ndarray, names: tuple[str, ...] | None, dtype) -> np.ndarray | None:
    """Stack the named fields of a structured chunk into a fresh (n, len(names)) array."""
    if names is None:
        return None
    fields = rows.dtype.fields
    assert fields is not None  # rows is a structured array
    first = fields[names[0]]
    step = first[0].itemsize
    if all(fields[n][0] == first[0] and fields[n][1] == first[1] + k * step
           for k, n in enumerate(names)):  # fmt: skip
        # evenly spaced fields of one type (x, y, z side by side): one strided view, one copy
        view = np.ndarray((len(rows), len(names)), dtype=first[0], buffer=rows,
                          offset=first[1], strides=(rows.dtype.itemsize, step))  # fmt: skip
        return np.array(view, dtype=dtype, copy=True)
    out = np.empty((len(rows), len(names)), dtype=dtype)
    for j, name in enumerate(names):
        out[:, j] = rows[name]
    return out


def add_structured(
    builder: CloudBuilder,
    rows: np.ndarray,
    *,
    xyz: tuple[str, str, str],
    normals: tuple[str, str, str] | None = None,
    colors: tuple[str, str, str] | None = None,
    intensity: str | None = None,
    scan_index: str | None = None,
    xyz_dtype=None,
    transform=None,
) -> None:
    """Feed a structured array (often a view into a memory map) to ``builder`` in chunks.

    rows: (N,) structured; the names pick fields. ``transform(xyz_chunk) -> xyz_chunk`` applies
    scale/offset or a pose before the builder sees the chunk. ``xyz_dtype`` None keeps float32
    fields in float32 (no widening copy) and reads everything else as float64.
    """
    if xyz_dtype is None:
        single = all(rows.dtype[name].kind == "f" and rows.dtype[name].itemsize <= 4 for name in xyz)
        xyz_dtype = np.float32 if single and transform is None else np.float64
    for start in range(0, len(rows), CHUNK_ROWS):
        chunk = rows[start : start + CHUNK_ROWS]
        points = _columns(chunk, xyz, xyz_dtype)
        if transform is not None:
            points = transform(points)
        color_values = None
        if colors is not None:
            color_dtype = chunk.dtype[colors[0]]
            color_values = _columns(chunk, colors, color_dtype.newbyteorder("="))
        builder.add(
            points,
            normals=_columns(chunk, normals, np.float32),
            colors=color_values,
            intensity=None if intensity is None else np.asarray(chunk[intensity], dtype=np.float32),
            scan_index=None if scan_index is None else np.asarray(chunk[scan_index], dtype=np.int32),
        )
