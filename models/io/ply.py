"""PLY: ascii and binary (little and big endian) clouds and meshes; binary writers.

Binary element blocks are viewed in place with numpy structured dtypes (``np.frombuffer`` on the
memory map), so a 10-million-point file is parsed without a Python loop. Face lists are read in
one vectorised step when every face has the same vertex count (the usual all-triangle case) and
fall back to a per-face loop otherwise. Element counts are checked against the bytes actually
present before anything is allocated (plyfile does not do this).

Units: a ``comment units <name>`` (or ``comment unit``/``comment units:``) line names them; the
writers emit one. ``comment offset x y z`` restores ``PointCloud.offset`` and
``comment scanner <i> x y z`` restores scanner positions written by ``write_cloud_ply``.
"""

from __future__ import annotations

import io
import itertools
import re
from dataclasses import dataclass, field

import numpy as np

from models.errors import InvalidInput
from models.io.builder import CloudBuilder, add_structured, normalise_unit, resolve_units
from models.io.source import Source
from models.structures import Mesh, PointCloud

#: PLY scalar type names -> numpy type codes (without byte order)
PLY_TYPES: dict[str, str] = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
#: numpy kind+size -> PLY type name, for the writers
PLY_NAMES: dict[str, str] = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
                             "u4": "uint", "f4": "float", "f8": "double"}  # fmt: skip

_ENDIAN = {"ascii": "<", "binary_little_endian": "<", "binary_big_endian": ">"}
_HEADER_LIMIT = 1 << 20
#: ascii rows parsed per np.loadtxt call
ASCII_CHUNK = 500_000

NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
INTENSITY_NAMES = ("intensity", "scalar_intensity", "reflectance", "scalar_Intensity")

#: an element's rows: a structured array, or one dict per row when its lists are ragged
_Rows = np.ndarray | list


@dataclass
class PlyProperty:
    """One property of a PLY element: its name, numpy type code, and for a list its count type."""

    name: str
    dtype: str
    #: for list properties, the count type; None for scalars
    count_dtype: str | None = None


@dataclass
class PlyElement:
    """One element of a PLY header: its name, row count and properties in file order."""

    name: str
    count: int
    properties: list[PlyProperty] = field(default_factory=list)

    @property
    def has_lists(self) -> bool:
        """Whether any property is a list (rows then have no fixed size)."""
        return any(p.count_dtype is not None for p in self.properties)

    def row_dtype(self, endian: str) -> np.dtype:
        """Packed structured dtype of one row (scalar properties only)."""
        return np.dtype([(p.name, endian + p.dtype) for p in self.properties])


@dataclass
class PlyHeader:
    """A parsed PLY header: the data format (``ascii``, ``binary_little_endian`` or
    ``binary_big_endian``), the elements, the comment lines, and the byte offset where data begins.
    """

    fmt: str
    elements: list[PlyElement]
    comments: list[str]
    data_start: int

    @property
    def endian(self) -> str:
        """The numpy byte-order prefix of the data format (``<`` or ``>``)."""
        return _ENDIAN[self.fmt]

    def element(self, name: str) -> PlyElement | None:
        """The element called ``name``, or None when the file has none."""
        return next((e for e in self.elements if e.name == name), None)

    def units(self) -> str | None:
        """The units a ``comment units <name>`` line declares, normalised; None without one."""
        for comment in self.comments:
            m = re.match(r"^\s*units?\s*[:=]?\s*(\S+)", comment, re.I)
            if m and normalise_unit(m.group(1)):
                return normalise_unit(m.group(1))
        return None

    def offset(self) -> np.ndarray | None:
        """The (3,) float64 offset of a ``comment offset x y z`` line (``write_cloud_ply`` writes it);
        None without a readable one.
        """
        for comment in self.comments:
            m = re.match(r"^\s*offset\s+(\S+)\s+(\S+)\s+(\S+)\s*$", comment)
            if m:
                try:
                    return np.array([float(v) for v in m.groups()], dtype=np.float64)
                except ValueError:
                    return None
        return None

    def scanners(self) -> np.ndarray | None:
        """(S, 3) float64 scanner positions from the ``comment scanner <i> x y z`` lines, in the order
        of ``i`` (true coordinates, offset included); None without any.
        """
        found = {}
        for comment in self.comments:
            m = re.match(r"^\s*scanner\s+(\d+)\s+(\S+)\s+(\S+)\s+(\S+)\s*$", comment)
            if m:
                try:
                    found[int(m.group(1))] = [float(v) for v in m.groups()[1:]]
                except ValueError:
                    continue
        if not found:
            return None
        return np.array([found[i] for i in sorted(found)], dtype=np.float64)


def _bad(message: str, code: str = "corrupt_file", **details) -> InvalidInput:
    return InvalidInput(f"PLY: {message}", code=code, details=details)


def parse_header(buffer) -> PlyHeader:
    """Parse the header; counts are checked against the file size before any allocation."""
    head = bytes(buffer[:_HEADER_LIMIT])
    end = re.search(rb"end_header[ \t]*\r?\n", head)
    if end is None:
        if len(buffer) < _HEADER_LIMIT:
            raise _bad("the file ends inside the header (no end_header)", "truncated_file")
        raise _bad("no end_header in the first MiB")
    lines = head[: end.start()].decode("latin-1").splitlines()
    if not lines or lines[0].strip() != "ply":
        raise _bad("missing 'ply' magic line", "unrecognised_format")
    fmt = None
    elements: list[PlyElement] = []
    comments: list[str] = []
    for number, raw in enumerate(lines[1:], start=2):
        words = raw.split()
        if not words:
            continue
        keyword = words[0]
        if keyword == "format":
            if len(words) < 2 or words[1] not in _ENDIAN:
                raise _bad(f"unknown format line {raw!r}", "unsupported_format")
            fmt = words[1]
        elif keyword in ("comment", "obj_info"):
            comments.append(raw.split(None, 1)[1] if len(words) > 1 else "")
        elif keyword == "element":
            if len(words) != 3:
                raise _bad(f"line {number}: bad element line {raw!r}")
            try:
                count = int(words[2])
            except ValueError as exc:
                raise _bad(f"line {number}: element count {words[2]!r} is not an integer") from exc
            if count < 0:
                raise _bad(f"element {words[1]} has a negative count {count}", "header_mismatch")
            elements.append(PlyElement(words[1], count))
        elif keyword == "property":
            if not elements:
                raise _bad(f"line {number}: property before any element")
            if len(words) == 5 and words[1] == "list":
                if words[2] not in PLY_TYPES or words[3] not in PLY_TYPES:
                    raise _bad(f"line {number}: unknown list types in {raw!r}")
                elements[-1].properties.append(
                    PlyProperty(words[4], PLY_TYPES[words[3]], PLY_TYPES[words[2]])
                )
            elif len(words) == 3 and words[1] in PLY_TYPES:
                elements[-1].properties.append(PlyProperty(words[2], PLY_TYPES[words[1]]))
            else:
                raise _bad(f"line {number}: bad property line {raw!r}")
        else:
            raise _bad(f"line {number}: unknown header keyword {keyword!r}")
    if fmt is None:
        raise _bad("no format line")
    header = PlyHeader(fmt, elements, comments, end.end())
    _check_counts(header, len(buffer))
    return header


def _check_counts(header: PlyHeader, size: int) -> None:
    """Reject counts that cannot fit in the bytes that follow the header (no allocation yet)."""
    available = size - header.data_start
    minimum = 0
    for element in header.elements:
        if header.fmt == "ascii":
            row = 2  # at least one digit and a newline
        else:
            row = sum(np.dtype(p.count_dtype or p.dtype).itemsize for p in element.properties)
        minimum += element.count * max(row, 1)
        if minimum > available:
            raise _bad(
                f"header promises {element.count} {element.name} rows but only {available} bytes follow",
                _short_code(header, element, available),
                element=element.name,
                count=element.count,
            )


def _short_code(header: PlyHeader, element: PlyElement, available: int) -> str:
    """A block cut inside a row is a truncated file; whole rows missing is a lying header."""
    if header.fmt == "ascii" or element.has_lists:
        return "truncated_file"
    before = 0
    for other in header.elements:
        if other is element:
            break
        if other.has_lists:
            return "truncated_file"
        before += other.count * other.row_dtype("<").itemsize
    row = element.row_dtype("<").itemsize
    return "header_mismatch" if (available - before) % row == 0 else "truncated_file"


# ----------------------------------------------------------------------------- binary blocks


def _list_block(buffer, offset: int, element: PlyElement, endian: str) -> tuple[np.ndarray | None, int]:
    """Parse an element with list properties. Returns (structured rows or None, bytes used).

    Vectorised when every list in the block has the length of the first row (checked);
    otherwise rows are walked one by one and lists returned as an object array.
    """
    if element.count == 0:
        return np.zeros(0, dtype=[("_", "u1")]), 0
    # guess uniform lengths from the first row
    fields: list[tuple[str, str | np.dtype] | tuple[str, str, tuple[int]]] = []
    pos, lengths = offset, []
    for p in element.properties:
        if p.count_dtype is None:
            fields.append((p.name, endian + p.dtype))
            pos += np.dtype(p.dtype).itemsize
        else:
            cdt = np.dtype(endian + p.count_dtype)
            if pos + cdt.itemsize > len(buffer):
                raise _bad(f"the file ends inside element {element.name}", "truncated_file")
            n = int(np.frombuffer(buffer, cdt, 1, pos)[0])
            if n < 0:
                raise _bad(f"negative list length in {element.name}")
            lengths.append(n)
            fields.append((p.name + "__count", cdt))
            fields.append((p.name, endian + p.dtype, (n,)) if n != 1 else (p.name, endian + p.dtype))
            pos += cdt.itemsize + n * np.dtype(p.dtype).itemsize
    dtype = np.dtype(fields)
    nbytes = dtype.itemsize * element.count
    if offset + nbytes <= len(buffer):
        rows = np.frombuffer(buffer, dtype, element.count, offset)
        uniform = all(
            (rows[p.name + "__count"] == n).all()
            for p, n in zip([p for p in element.properties if p.count_dtype], lengths)
        )
        if uniform:
            return rows, nbytes
    return None, _walk_list_block(buffer, offset, element, endian)[1]


def _walk_list_block(buffer, offset: int, element: PlyElement, endian: str) -> tuple[list, int]:
    """Row-by-row parse for ragged lists (e.g. mixed quads and triangles)."""
    rows, pos, size = [], offset, len(buffer)
    for _ in range(element.count):
        row = {}
        for p in element.properties:
            if p.count_dtype is None:
                dt = np.dtype(endian + p.dtype)
                if pos + dt.itemsize > size:
                    raise _bad(f"the file ends inside element {element.name}", "truncated_file")
                row[p.name] = np.frombuffer(buffer, dt, 1, pos)[0]
                pos += dt.itemsize
            else:
                cdt = np.dtype(endian + p.count_dtype)
                if pos + cdt.itemsize > size:
                    raise _bad(f"the file ends inside element {element.name}", "truncated_file")
                n = int(np.frombuffer(buffer, cdt, 1, pos)[0])
                pos += cdt.itemsize
                dt = np.dtype(endian + p.dtype)
                if n < 0 or pos + n * dt.itemsize > size:
                    raise _bad(f"the file ends inside element {element.name}", "truncated_file")
                row[p.name] = np.frombuffer(buffer, dt, n, pos)
                pos += n * dt.itemsize
        rows.append(row)
    return rows, pos - offset


def _skip_binary(buffer, offset: int, element: PlyElement, endian: str) -> int:
    if not element.has_lists:
        return element.count * element.row_dtype(endian).itemsize
    return _list_block(buffer, offset, element, endian)[1]


def _binary_elements(buffer, header: PlyHeader, wanted: set[str]) -> dict[str, _Rows]:
    """Structured views of the wanted elements (lists: rows, or list of dicts when ragged)."""
    out: dict[str, _Rows] = {}
    offset = header.data_start
    endian = header.endian
    for element in header.elements:
        if element.name in wanted:
            if element.has_lists:
                rows, used = _list_block(buffer, offset, element, endian)
                out[element.name] = (
                    rows if rows is not None else _walk_list_block(buffer, offset, element, endian)[0]
                )
            else:
                dtype = element.row_dtype(endian)
                used = element.count * dtype.itemsize
                if offset + used > len(buffer):
                    raise _bad(f"element {element.name} runs past the end of the file", "truncated_file")
                out[element.name] = np.frombuffer(buffer, dtype, element.count, offset)
        else:
            used = _skip_binary(buffer, offset, element, endian)
        offset += used
        if not wanted - set(out):
            break
    return out


# ----------------------------------------------------------------------------- ascii blocks


def _ascii_elements(source: Source, header: PlyHeader, wanted: set[str]) -> dict[str, _Rows]:
    """Parse ascii elements from a text stream over the file: scalar rows in chunks of
    ``ASCII_CHUNK`` lines through ``np.loadtxt`` into one preallocated structured array.
    """
    out: dict[str, _Rows] = {}
    ends_cleanly = bytes(source.buffer[-1:]) in (b"\n", b"\r")
    with source.stream() as raw:
        raw.seek(header.data_start)
        text = io.TextIOWrapper(raw, encoding="latin-1")
        lines = (line for line in text if line.strip())
        for element in header.elements:
            if not wanted - set(out):
                break

            def missing(got: int, element=element) -> InvalidInput:
                return _bad(
                    f"header promises {element.count} {element.name} rows, the file has {got}",
                    "header_mismatch" if ends_cleanly else "truncated_file",
                )

            if element.name not in wanted:
                got = sum(1 for _ in itertools.islice(lines, element.count))
                if got < element.count:
                    raise missing(got)
                continue
            if element.has_lists:
                chunk = list(itertools.islice(lines, element.count))
                if len(chunk) < element.count:
                    raise missing(len(chunk))
                out[element.name] = _ascii_lists(chunk, element)
                continue
            ncols = len(element.properties)
            rows = np.empty(element.count, dtype=element.row_dtype("="))
            done = 0
            while done < element.count:
                chunk = list(itertools.islice(lines, min(ASCII_CHUNK, element.count - done)))
                if not chunk:
                    raise missing(done)
                try:
                    values = np.loadtxt(chunk, dtype=np.float64, ndmin=2, comments=None)
                except ValueError as exc:
                    if len(chunk) < min(ASCII_CHUNK, element.count - done) or not ends_cleanly:
                        raise missing(done + len(chunk)) from exc
                    raise _bad(f"bad number in element {element.name}: {exc}") from exc
                if values.shape[1] != ncols:
                    raise _bad(
                        f"{element.name} rows have {values.shape[1]} values, the header declares {ncols}"
                    )
                block = rows[done : done + len(values)]
                for j, p in enumerate(element.properties):
                    block[p.name] = values[:, j]
                done += len(values)
            out[element.name] = rows
    return out


def _ascii_lists(chunk: list[str], element: PlyElement) -> list[dict]:
    rows = []
    for line in chunk:
        words = line.split()
        row: dict[str, float | np.ndarray] = {}
        pos = 0
        try:
            for p in element.properties:
                if p.count_dtype is None:
                    row[p.name] = float(words[pos])
                    pos += 1
                else:
                    n = int(words[pos])
                    values = np.array(words[pos + 1 : pos + 1 + n], dtype=np.float64)
                    if len(values) != n:
                        raise ValueError("short list")
                    row[p.name] = values
                    pos += 1 + n
        except (ValueError, IndexError) as exc:
            raise _bad(f"bad {element.name} row {line.strip()[:60]!r}") from exc
        rows.append(row)
    return rows


def _elements(source: Source, header: PlyHeader, wanted: set[str]) -> dict[str, _Rows]:
    if header.fmt == "ascii":
        return _ascii_elements(source, header, wanted)
    return _binary_elements(source.buffer, header, wanted)


def _first(names_options, available: set[str]):
    for names in names_options:
        if all(n in available for n in names):
            return names
    return None


# ----------------------------------------------------------------------------- readers


def read_ply_cloud(source: Source, *, max_points=None, units=None, seed=0) -> PointCloud:
    """PLY vertices as a cloud. Normals (nx/ny/nz), colours (red/green/blue) and intensity are kept."""
    header = parse_header(source.buffer)
    vertex = header.element("vertex")
    if vertex is None:
        raise _bad("no vertex element", "no_points")
    names = {p.name for p in vertex.properties if p.count_dtype is None}
    if not {"x", "y", "z"} <= names:
        raise _bad("vertex element lacks x, y, z")
    if vertex.count == 0:
        raise InvalidInput("PLY: the vertex element is empty", code="no_points")
    if vertex.has_lists and header.fmt != "ascii":
        raise _bad("list properties on the vertex element are not supported", "unsupported_format")
    _check_trailing(source, header)
    rows = _elements(source, header, {"vertex"})["vertex"]
    if isinstance(rows, list):
        raise _bad("list properties on the vertex element are not supported", "unsupported_format")
    builder = CloudBuilder(max_points=max_points, seed=seed, offset=None)
    intensity = next((n for n in INTENSITY_NAMES if n in names), None)
    add_structured(
        builder,
        rows,
        xyz=("x", "y", "z"),
        normals=_first(NORMAL_NAMES, names),
        colors=_first(COLOR_NAMES, names),
        intensity=intensity,
        scan_index="scan_index" if "scan_index" in names else None,
    )
    del rows
    cloud = builder.build(
        source_format="ply",
        units=resolve_units(header.units(), units),
        meta={"ply_format": header.fmt, "elements": {e.name: e.count for e in header.elements},
              "comments": header.comments[:20]},
    )  # fmt: skip
    return _restore_written_extras(cloud, header)


def _restore_written_extras(cloud: PointCloud, header: PlyHeader) -> PointCloud:
    """Apply the offset / scanner comments that ``write_cloud_ply`` emits."""
    from dataclasses import replace

    offset = header.offset()
    scanners = header.scanners()
    if offset is None and scanners is None:
        return cloud
    changes = {}
    if offset is not None:
        total = cloud.offset + offset
        changes["offset"] = total
    if scanners is not None:
        base = changes.get("offset", cloud.offset)
        # the scanner comments are written in true coordinates
        changes["scanner_positions"] = (scanners - base).astype(np.float32)
        if cloud.scan_index is not None and cloud.scan_index.max(initial=0) >= len(scanners):
            changes["scan_index"] = None
    return replace(cloud, **changes)


def _check_trailing(source: Source, header: PlyHeader) -> None:
    """A single fixed-size element followed by whole extra rows means the count understates."""
    if header.fmt == "ascii" or len(header.elements) != 1 or header.elements[0].has_lists:
        return
    element = header.elements[0]
    row = element.row_dtype("<").itemsize
    extra = source.size - header.data_start - element.count * row
    if extra >= row and extra % row == 0:
        raise _bad(
            f"header says {element.count} {element.name} rows but the file holds {element.count + extra // row}",
            "header_mismatch",
        )


def read_ply_mesh(source: Source, *, units=None) -> Mesh:
    """PLY triangle mesh. Polygons are fan-triangulated; extra scalar vertex properties become
    ``vertex_attributes``.
    """
    header = parse_header(source.buffer)
    vertex = header.element("vertex")
    face = header.element("face")
    if vertex is None or vertex.count == 0:
        raise InvalidInput("PLY: no vertices", code="no_points")
    if face is None or face.count == 0:
        raise InvalidInput("PLY: the file has no faces (use read_cloud for point clouds)", code="no_faces")
    found = _elements(source, header, {"vertex", "face"})
    rows = found["vertex"]
    if isinstance(rows, list):
        raise _bad("list properties on the vertex element are not supported", "unsupported_format")
    fields = rows.dtype.names
    assert fields is not None  # scalar vertex rows are a structured array
    vertices = np.empty((len(rows), 3), dtype=np.float64)
    for j, name in enumerate(("x", "y", "z")):
        if name not in fields:
            raise _bad("vertex element lacks x, y, z")
        vertices[:, j] = rows[name]
    if not np.isfinite(vertices).all():
        raise InvalidInput("PLY: non-finite vertex coordinates in a mesh", code="all_non_finite"
                           if not np.isfinite(vertices).any() else "corrupt_file")  # fmt: skip
    names = set(fields)
    normal_names = _first(NORMAL_NAMES, names)
    normals = None
    if normal_names:
        normals = np.stack([rows[n] for n in normal_names], axis=1).astype(np.float32)
    skip = {"x", "y", "z", *(normal_names or ())}
    attributes = {
        n: np.array(rows[n]).astype(rows.dtype[n].newbyteorder("=")) for n in fields if n not in skip
    }
    faces = _faces(found["face"], face, len(vertices))
    return Mesh(
        vertices=vertices,
        faces=faces,
        vertex_normals=normals,
        vertex_attributes=attributes,
        units=resolve_units(header.units(), units),
    )


def _faces(rows, element: PlyElement, n_vertices: int) -> np.ndarray:
    """(F, 3) int64 from a face element (uniform structured rows or ragged dict rows)."""
    prop = next((p for p in element.properties if p.count_dtype is not None), None)
    if prop is None:
        raise _bad("face element has no index list")
    if isinstance(rows, np.ndarray):
        idx = np.asarray(rows[prop.name], dtype=np.int64)
        if idx.ndim == 1:
            idx = idx[:, None]
        polygons = [idx]
    else:
        polygons = [np.asarray(r[prop.name], dtype=np.int64) for r in rows]
    tris = []
    if isinstance(rows, np.ndarray):
        k = idx.shape[1]
        if k < 3:
            raise _bad("faces with fewer than 3 vertices")
        for j in range(1, k - 1):
            tris.append(idx[:, [0, j, j + 1]])
    else:
        for poly in polygons:
            for j in range(1, len(poly) - 1):
                tris.append(poly[[0, j, j + 1]][None])
    faces = np.concatenate(tris) if tris else np.zeros((0, 3), dtype=np.int64)
    if len(faces) and (faces.min() < 0 or faces.max() >= n_vertices):
        raise _bad("face indices out of range", "corrupt_file")
    return faces


# ----------------------------------------------------------------------------- writers


def _header(fmt: str, comments: list[str], elements: list[tuple[str, int, list[str]]]) -> bytes:
    lines = ["ply", f"format {fmt} 1.0", *[f"comment {c}" for c in comments]]
    for name, count, props in elements:
        lines.append(f"element {name} {count}")
        lines.extend(props)
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def cloud_vertex_block(cloud: PointCloud) -> np.ndarray:
    """The structured vertex rows ``write_cloud_ply`` stores."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if cloud.normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if cloud.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    if cloud.intensity is not None:
        fields += [("intensity", "<f4")]
    if cloud.scan_index is not None:
        fields += [("scan_index", "<i4")]
    rows = np.empty(len(cloud), dtype=fields)
    for j, name in enumerate("xyz"):
        rows[name] = cloud.points[:, j]
    if cloud.normals is not None:
        for j, name in enumerate(("nx", "ny", "nz")):
            rows[name] = cloud.normals[:, j]
    if cloud.colors is not None:
        for j, name in enumerate(("red", "green", "blue")):
            rows[name] = cloud.colors[:, j]
    if cloud.intensity is not None:
        rows["intensity"] = cloud.intensity
    if cloud.scan_index is not None:
        rows["scan_index"] = cloud.scan_index
    return rows


def _props(dtype: np.dtype) -> list[str]:
    names = dtype.names
    assert names is not None  # a structured row dtype
    return [f"property {PLY_NAMES[dtype[n].str[1:]]} {n}" for n in names]


def write_cloud_ply(cloud: PointCloud, stream) -> None:
    """Binary little-endian PLY; units, offset and scanner positions go into comments."""
    rows = cloud_vertex_block(cloud)
    comments = [f"units {cloud.units}", "generated by c2r3d"]
    if np.any(cloud.offset):
        comments.append("offset " + " ".join(repr(float(v)) for v in cloud.offset))
    if cloud.scanner_positions is not None:
        true_positions = cloud.scanner_positions.astype(np.float64) + cloud.offset
        for i, p in enumerate(true_positions):
            comments.append(f"scanner {i} " + " ".join(repr(float(v)) for v in p))
    stream.write(_header("binary_little_endian", comments, [("vertex", len(rows), _props(rows.dtype))]))
    stream.write(rows.tobytes())


def write_mesh_ply(mesh: Mesh, stream, comments: list[str] | None = None) -> None:
    """Binary little-endian PLY mesh: double x/y/z, optional float normals, every (V,) entry of
    ``vertex_attributes`` as a vertex property of its own dtype, triangle faces.
    """
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if mesh.vertex_normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    attrs = {}
    for name, values in mesh.vertex_attributes.items():
        values = np.asarray(values)
        if values.shape != (len(mesh.vertices),) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            raise InvalidInput(f"vertex attribute {name!r} must be a (V,) array with a plain name",
                               code="invalid_option")  # fmt: skip
        code = values.dtype.str[1:]
        if code not in PLY_NAMES:
            code = "f8" if values.dtype.kind == "f" else ("u1" if values.dtype.kind == "b" else "i4")
        attrs[name] = values
        fields.append((name, "<" + code))
    rows = np.empty(len(mesh.vertices), dtype=fields)
    for j, name in enumerate("xyz"):
        rows[name] = mesh.vertices[:, j]
    if mesh.vertex_normals is not None:
        for j, name in enumerate(("nx", "ny", "nz")):
            rows[name] = mesh.vertex_normals[:, j]
    for name, values in attrs.items():
        rows[name] = values
    faces = np.empty(len(mesh.faces), dtype=[("n", "u1"), ("vertex_indices", "<i4", (3,))])
    faces["n"] = 3
    faces["vertex_indices"] = mesh.faces
    stream.write(
        _header(
            "binary_little_endian",
            [f"units {mesh.units}", "generated by c2r3d", *(comments or [])],
            [
                ("vertex", len(rows), _props(rows.dtype)),
                ("face", len(faces), ["property list uchar int vertex_indices"]),
            ],
        )
    )
    stream.write(rows.tobytes())
    stream.write(faces.tobytes())
