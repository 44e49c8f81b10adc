"""Text clouds: XYZ/TXT/CSV tables, Leica PTS and Leica PTX.

All three are read line-lazily (a text stream over the file, never the whole file in memory)
and parsed in chunks of ``TEXT_CHUNK_LINES`` lines by ``np.loadtxt``'s C parser.

XYZ/TXT/CSV. The delimiter is sniffed from the first data lines (``,`` then ``;`` then tab,
else whitespace; ``;`` with decimal commas is accepted). A first row of names is a header; so is
a last comment line (``# x y z ...``, ``//X Y Z``) whose word count matches the columns. Named
columns map by name (x/y/z, nx/ny/nz or normal_x..., r/g/b or red/green/blue, intensity/i).
Without names the column count decides: 3 = xyz; 4 = xyz + intensity; 6 = xyz + a triple;
7 = xyz + intensity + a triple (the PTS order); 9 = xyz + two triples. A triple is normals when its
rows have unit length, colours when it holds integers in 0..255 (or 0..65535), otherwise ignored
(named in ``meta["ignored_columns"]``).

PTS. Sections of ``<count>`` followed by that many rows ``x y z [intensity] [r g b]``.

PTX. Sections (one per scan) of: columns, rows, scanner position (3), scanner axes (3 x 3),
a 4 x 4 row-major transform whose last row is the translation, then columns x rows lines
``x y z intensity [r g b]`` in the scanner's own frame. Each point is mapped by
``p @ M[:3, :3] + M[3, :3]``; rows ``0 0 0`` are "no return" and dropped
(``meta["dropped_no_return"]``); ``scanner_positions`` holds each section's registered position
and ``scan_index`` the section of each point.
"""

from __future__ import annotations

import io
import itertools
import re
from collections.abc import Iterator
from typing import Any

import numpy as np

from models.errors import InvalidInput
from models.io.builder import CloudBuilder, normalise_unit, resolve_units
from models.io.grid import NoReturnCollector
from models.io.source import Source
from models.structures import PointCloud

TEXT_CHUNK_LINES = 500_000
_COMMENT = ("#", "//", "%", ";")

_NAME_MAP = {
    "x": "x", "y": "y", "z": "z",
    "nx": "nx", "ny": "ny", "nz": "nz",
    "normal_x": "nx", "normal_y": "ny", "normal_z": "nz", "normalx": "nx", "normaly": "ny", "normalz": "nz",
    "r": "r", "g": "g", "b": "b", "red": "r", "green": "g", "blue": "b",
    "i": "i", "intensity": "i", "scalar_intensity": "i", "reflectance": "i",
}  # fmt: skip

#: column roles of a table: "xyz", "normals", "colors" index triples, "intensity" one index,
#: "ignored" the columns no role uses
_Layout = dict[str, Any]


def _text_stream(source: Source) -> io.TextIOBase:
    return io.TextIOWrapper(source.stream(), encoding="latin-1", newline=None)


def _is_number(token: str) -> bool:
    try:
        float(token.replace(",", ".") if "," in token and "." not in token else token)
    except ValueError:
        return False
    return True


def _split(line: str, delimiter: str | None) -> list[str]:
    return [t for t in (line.split(delimiter) if delimiter else line.split()) if t.strip() != ""]


def _parse_rows(
    lines: list[str], delimiter: str | None, decimal_comma: bool, ncols: int, last: bool
) -> np.ndarray:
    """(n, ncols) float64 from text lines; typed errors for ragged or non-numeric rows."""
    if decimal_comma:
        lines = [line.replace(",", ".") for line in lines]
    try:
        values = np.loadtxt(lines, dtype=np.float64, delimiter=delimiter, ndmin=2, comments=None)
    except ValueError as exc:
        raise _locate_bad_row(lines, delimiter, ncols, last) from exc
    if values.shape[1] != ncols:
        raise _locate_bad_row(lines, delimiter, ncols, last)
    return values


def _locate_bad_row(lines: list[str], delimiter: str | None, ncols: int, last: bool) -> InvalidInput:
    for k, line in enumerate(lines):
        tokens = _split(line, delimiter)
        if len(tokens) != ncols or not all(_is_number(t) for t in tokens):
            if last and k == len(lines) - 1 and len(tokens) < ncols and not line.endswith("\n"):
                return InvalidInput("the file ends in the middle of a row", code="truncated_file")
            return InvalidInput(
                f"row {line.strip()[:80]!r} does not have {ncols} numeric columns",
                code="corrupt_file",
            )
    return InvalidInput("unparseable numeric rows", code="corrupt_file")


def _chunks(lines: Iterator[str], size: int = TEXT_CHUNK_LINES) -> Iterator[tuple[list[str], bool]]:
    """Yield (lines, is_last) chunks."""
    chunk = list(itertools.islice(lines, size))
    while chunk:
        following = list(itertools.islice(lines, size))
        yield chunk, not following
        chunk = following


def _classify_triple(values: np.ndarray) -> str | None:
    finite = values[np.isfinite(values).all(axis=1)]
    if len(finite) == 0:
        return None
    norms = np.linalg.norm(finite, axis=1)
    if np.mean(np.abs(norms - 1.0) < 1e-2) > 0.95:
        return "normals"
    integral = np.all(finite == np.round(finite))
    if integral and finite.min() >= 0 and finite.max() <= 65535:
        return "colors"
    if finite.min() >= 0 and finite.max() <= 1.0:
        return "colors"
    return None


def _layout_by_count(first: np.ndarray) -> _Layout:
    """Column roles for an unnamed table, decided on the first chunk."""
    ncols = first.shape[1]
    layout: _Layout = {"xyz": (0, 1, 2)}
    triples: list[int] = []
    if ncols == 4:
        layout["intensity"] = 3
    elif ncols == 6:
        triples = [3]
    elif ncols == 7:
        layout["intensity"] = 3
        triples = [4]
    elif ncols == 9:
        triples = [3, 6]
    ignored = set(range(3, ncols)) - ({3} if "intensity" in layout else set())
    for start in triples:
        kind = _classify_triple(first[:, start : start + 3])
        if kind and kind not in layout:
            layout[kind] = (start, start + 1, start + 2)
            ignored -= {start, start + 1, start + 2}
    layout["ignored"] = sorted(ignored)
    return layout


def _layout_by_names(names: list[str]) -> _Layout:
    roles = [_NAME_MAP.get(n.strip().strip('"').lower()) for n in names]
    index = {r: k for k, r in enumerate(roles) if r}
    if not {"x", "y", "z"} <= set(index):
        raise InvalidInput(f"header {names} has no x, y, z columns", code="corrupt_file")
    layout: _Layout = {"xyz": (index["x"], index["y"], index["z"])}
    if {"nx", "ny", "nz"} <= set(index):
        layout["normals"] = (index["nx"], index["ny"], index["nz"])
    if {"r", "g", "b"} <= set(index):
        layout["colors"] = (index["r"], index["g"], index["b"])
    if "i" in index:
        layout["intensity"] = index["i"]
    used = {k for v in layout.values() for k in (v if isinstance(v, tuple) else (v,))}
    layout["ignored"] = [n for k, n in enumerate(names) if k not in used]
    return layout


def _add(
    builder: CloudBuilder, values: np.ndarray, layout: _Layout, scan: int | None = None, transform=None
) -> None:
    xyz = values[:, list(layout["xyz"])]
    if transform is not None:
        xyz = transform(xyz)
    builder.add(
        xyz,
        normals=values[:, list(layout["normals"])] if "normals" in layout else None,
        colors=values[:, list(layout["colors"])] if "colors" in layout else None,
        intensity=values[:, layout["intensity"]] if "intensity" in layout else None,
        scan_index=None if scan is None else np.full(len(values), scan, dtype=np.int32),
    )


# ----------------------------------------------------------------------------- XYZ / CSV


def read_xyz(source: Source, *, max_points=None, units=None, seed=0) -> PointCloud:
    """A delimited numeric table (see the module docstring for the column rules)."""
    with _text_stream(source) as stream:
        comments: list[str] = []
        lines = iter(stream)
        first_data = None
        for line in lines:
            stripped = line.strip()
            if not stripped:
                continue
            if stripped.startswith(_COMMENT) and not _is_number(stripped.split()[0]):
                comments.append(stripped.lstrip("#/%; ").strip())
                continue
            first_data = line
            break
        if first_data is None:
            raise InvalidInput("the file holds no rows", code="no_points")
        sample = [first_data, *itertools.islice((ln for ln in lines if ln.strip()), 20)]
        body = sample[1:] or sample
        delimiter = next((d for d in (";", ",", "\t") if all(d in ln for ln in body)), None)
        decimal_comma = delimiter == ";" and any("," in ln for ln in body)
        tokens = _split(first_data, delimiter)
        names = None
        if not all(_is_number(t) for t in tokens):
            names = [t.strip() for t in tokens]
            sample = sample[1:]
        else:
            ncols_guess = len(tokens)
            for comment in reversed(comments):
                words = re.split(r"[\s,;]+", comment.strip())
                if len(words) == ncols_guess and all(re.fullmatch(r"[A-Za-z_][\w]*", w) for w in words):
                    names = words
                    break
        rest = (ln for ln in lines if ln.strip() and not ln.lstrip().startswith(_COMMENT))
        all_lines = itertools.chain(sample, rest)
        builder = CloudBuilder(max_points=max_points, seed=seed)
        layout: _Layout | None = None
        ncols = len(names) if names else len(tokens)
        if ncols < 3:
            raise InvalidInput(f"rows have {ncols} columns, at least x y z are needed", code="corrupt_file")
        for chunk, last in _chunks(all_lines):
            values = _parse_rows(chunk, delimiter, decimal_comma, ncols, last)
            if layout is None:
                layout = _layout_by_names(names) if names else _layout_by_count(values)
            _add(builder, values, layout)
    file_units = None
    for comment in comments:
        words = comment.split()
        if len(words) == 2 and words[0].lower() in ("units", "unit"):
            file_units = normalise_unit(words[1])
    meta = {"delimiter": delimiter or "whitespace", "columns": names or ncols}
    if layout and layout.get("ignored"):
        meta["ignored_columns"] = layout["ignored"]
    return builder.build(source_format="xyz", units=resolve_units(file_units, units), meta=meta)


def write_cloud_xyz(cloud: PointCloud, stream) -> None:
    """Space-separated text with a ``# x y z ...`` header line; offset added back in float64."""
    names = ["x", "y", "z"]
    columns = [cloud.points.astype(np.float64) + cloud.offset]
    formats = ["%.9g"] * 3 if not np.any(cloud.offset) else ["%.12g"] * 3
    if cloud.normals is not None:
        names += ["nx", "ny", "nz"]
        columns.append(cloud.normals)
        formats += ["%.7g"] * 3
    if cloud.colors is not None:
        names += ["r", "g", "b"]
        columns.append(cloud.colors)
        formats += ["%d"] * 3
    if cloud.intensity is not None:
        names.append("intensity")
        columns.append(cloud.intensity[:, None])
        formats.append("%.7g")
    stream.write(f"# {' '.join(names)}\n# units {cloud.units}\n".encode())
    table = np.hstack([np.asarray(c, dtype=np.float64) for c in columns])
    for start in range(0, len(table), 1_000_000):
        buffer = io.StringIO()
        np.savetxt(buffer, table[start : start + 1_000_000], fmt=formats)
        stream.write(buffer.getvalue().encode())


# ----------------------------------------------------------------------------- PTS


def _single_int(line: str) -> int | None:
    s = line.strip()
    return int(s) if re.fullmatch(r"[-+]?\d+", s) else None


def read_pts(source: Source, *, max_points=None, units=None, seed=0) -> PointCloud:
    """Leica PTS: one or more ``count`` sections of ``x y z [i] [r g b]`` rows."""
    budget = source.size
    builder = CloudBuilder(max_points=max_points, seed=seed)
    sections = 0
    with _text_stream(source) as stream:
        lines = (ln for ln in stream if ln.strip())
        for line in lines:
            count = _single_int(line)
            if count is None:
                if sections == 0:
                    raise InvalidInput("PTS: the first line must be the point count", code="corrupt_file")
                raise InvalidInput("PTS: more rows than the section's count says", code="header_mismatch")
            if count < 0 or count * 6 > budget:
                raise InvalidInput(f"PTS: count {count} cannot fit in the file", code="header_mismatch")
            sections += 1
            layout: _Layout | None
            remaining, layout, ncols = count, None, None
            while remaining:
                chunk = list(itertools.islice(lines, min(remaining, TEXT_CHUNK_LINES)))
                if not chunk:
                    break
                if ncols is None:
                    ncols = len(chunk[0].split())
                    if ncols not in (3, 4, 6, 7):
                        raise InvalidInput(
                            f"PTS: rows of {ncols} values (expected 3, 4, 6 or 7)", code="corrupt_file"
                        )
                    layouts: dict[int, _Layout] = {3: {"xyz": (0, 1, 2)}, 4: {"xyz": (0, 1, 2), "intensity": 3},
                                                   6: {"xyz": (0, 1, 2), "colors": (3, 4, 5)},
                                                   7: {"xyz": (0, 1, 2), "intensity": 3, "colors": (4, 5, 6)}}  # fmt: skip
                    layout = layouts[ncols]
                values = _parse_rows(chunk, None, False, ncols, len(chunk) < min(remaining, TEXT_CHUNK_LINES))
                assert layout is not None  # chosen with ncols on the section's first chunk
                _add(builder, values, layout)
                remaining -= len(chunk)
            if remaining:
                raise InvalidInput(
                    f"PTS: the section promises {count} rows, {count - remaining} are present",
                    code=_end_code(source),
                )
    if sections == 0:
        raise InvalidInput("PTS: empty file", code="no_points")
    return builder.build(source_format="pts", units=resolve_units(None, units), meta={"sections": sections})


def _end_code(source: Source) -> str:
    """Missing rows at a clean line end: the header lied; mid-line: the file was cut."""
    return "header_mismatch" if bytes(source.buffer[-1:]) in (b"\n", b"\r") else "truncated_file"


# ----------------------------------------------------------------------------- PTX


def _ptx_header(lines: Iterator[str], first: str) -> tuple[int, int, np.ndarray, np.ndarray]:
    """(columns, rows, scanner position (3,), transform (4, 4)) of one PTX section."""
    try:
        cols = int(first.strip())
        rows = int(next(lines).strip())
        block = [next(lines) for _ in range(8)]
    except (StopIteration, ValueError) as exc:
        raise InvalidInput("PTX: incomplete or malformed scan header", code="truncated_file"
                           if isinstance(exc, StopIteration) else "corrupt_file") from exc  # fmt: skip
    try:
        position = np.array(block[0].split(), dtype=np.float64)
        matrix = np.array([ln.split() for ln in block[4:8]], dtype=np.float64)
    except ValueError as exc:
        raise InvalidInput("PTX: malformed scan header numbers", code="corrupt_file") from exc
    if position.shape != (3,) or matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise InvalidInput("PTX: scan header must hold a position and a 4x4 transform", code="corrupt_file")
    return cols, rows, position, matrix


def read_ptx(source: Source, *, max_points=None, units=None, seed=0) -> PointCloud:
    """Leica PTX: every scan's transform applied; scanner positions and scan_index filled."""
    builder = CloudBuilder(max_points=max_points, seed=seed)
    positions: list[np.ndarray] = []
    no_return = 0
    grid = NoReturnCollector("spherical")
    with _text_stream(source) as stream:
        lines = (ln for ln in stream if ln.strip())
        for first in lines:
            cols, rows, position, matrix = _ptx_header(lines, first)
            count = cols * rows
            if cols < 0 or rows < 0 or count * 8 > source.size:
                raise InvalidInput(
                    f"PTX: a {cols} x {rows} scan cannot fit in the file", code="header_mismatch"
                )
            scan = len(positions)
            positions.append(position)
            rotation, translation = matrix[:3, :3], matrix[3, :3]
            # the sweep's centre in the section's own coordinates: the origin for a scanner's
            # export, the scanner's position for one written already registered
            try:
                centre = (position - translation) @ np.linalg.inv(rotation)
            except np.linalg.LinAlgError:
                centre = None

            def transform(p, r=rotation, t=translation):
                return p @ r + t

            layout: _Layout | None
            remaining, layout, ncols = count, None, None
            grid.start_scan(rows, cols)
            while remaining:
                chunk = list(itertools.islice(lines, min(remaining, TEXT_CHUNK_LINES)))
                if not chunk:
                    break
                if ncols is None:
                    ncols = len(chunk[0].split())
                    if ncols not in (3, 4, 7):
                        raise InvalidInput(
                            f"PTX: rows of {ncols} values (expected 3, 4 or 7)", code="corrupt_file"
                        )
                    layouts: dict[int, _Layout] = {3: {"xyz": (0, 1, 2)}, 4: {"xyz": (0, 1, 2), "intensity": 3},
                                                   7: {"xyz": (0, 1, 2), "intensity": 3, "colors": (4, 5, 6)}}  # fmt: skip
                    layout = layouts[ncols]
                values = _parse_rows(chunk, None, False, ncols, len(chunk) < min(remaining, TEXT_CHUNK_LINES))
                hit = ~(values[:, :3] == 0).all(axis=1)
                no_return += int((~hit).sum())
                # column-major: a PTX scan is written one vertical sweep line after another
                cell = np.arange(count - remaining, count - remaining + len(values))
                if centre is not None:
                    grid.add(np.stack([cell % rows, cell // rows], axis=1), values[:, :3] - centre, hit)
                # count no-returns in rows_read too, so the builder's meta stays a row count
                assert layout is not None  # chosen with ncols on the scan's first chunk
                _add(builder, values[hit], layout, scan=scan, transform=transform)
                remaining -= len(chunk)
            if remaining:
                raise InvalidInput(
                    f"PTX: scan {scan} promises {count} points, {count - remaining} are present",
                    code=_end_code(source),
                )
            if centre is None:
                grid.refuse(scan)
            else:
                try:
                    grid.end_scan(scan, rotation)
                except (ValueError, FloatingPointError, np.linalg.LinAlgError):
                    grid.refuse(scan)
    if not positions:
        raise InvalidInput("PTX: empty file", code="no_points")
    if builder.rows_read == 0 and no_return:
        raise InvalidInput("PTX: every point is a no-return (0 0 0)", code="no_points")
    return builder.build(
        source_format="ptx",
        units=resolve_units(None, units),
        scanner_positions=np.array(positions),
        meta={"scans": len(positions), "dropped_no_return": no_return, **grid.meta()},
        no_returns=grid.result(),
    )
