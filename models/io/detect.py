"""Format detection from content (magic bytes, header shape); the file extension is only a hint.

Order of evidence: binary magic numbers first (they cannot be confused), then text headers
(``ply``, PCD keywords, ``OFF``, ``solid`` ...), then the shape of the first text lines (PTX's
two integers + transform block, PTS's count line, numeric columns for XYZ). The extension only
breaks ties between text formats whose content is ambiguous (e.g. a bare 4-column table is XYZ
unless the name says ``.pts``), and names formats we recognise but do not read
(``unsupported_format``).
"""

from __future__ import annotations

import re
import struct

from models.errors import InvalidInput

#: every format ``read_cloud`` accepts
CLOUD_FORMATS = (
    "ply",
    "xyz",
    "pts",
    "ptx",
    "pcd",
    "e57",
    "las",
    "laz",
    "npy",
    "npz",
    "obj",
    "stl",
    "off",
    "glb",
)

#: extension -> format (a hint only)
EXTENSIONS: dict[str, str] = {
    "ply": "ply",
    "xyz": "xyz",
    "txt": "xyz",
    "csv": "xyz",
    "asc": "xyz",
    "pts": "pts",
    "ptx": "ptx",
    "pcd": "pcd",
    "e57": "e57",
    "las": "las",
    "laz": "laz",
    "npy": "npy",
    "npz": "npz",
    "obj": "obj",
    "stl": "stl",
    "off": "off",
    "glb": "glb",
}

#: formats we recognise (by extension or magic) but do not read
UNSUPPORTED: dict[str, str] = {
    "gltf": "glTF JSON (export as .glb)",
    "fbx": "Autodesk FBX",
    "3ds": "3D Studio",
    "dae": "COLLADA",
    "step": "STEP CAD",
    "stp": "STEP CAD",
    "iges": "IGES CAD",
    "igs": "IGES CAD",
    "ifc": "IFC",
    "dxf": "DXF",
    "rcp": "Autodesk ReCap project",
    "rcs": "Autodesk ReCap scan",
    "fls": "FARO scan",
    "zfs": "Z+F scan",
    "3mf": "3MF",
    "vtk": "VTK",
    "bin": "raw binary",
}

_NUMBER = rb"[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?|nan|NaN|inf|-inf)"
_INT_LINE = re.compile(rb"^\s*\d+\s*$")
_NUMS_LINE = re.compile(rb"^\s*" + _NUMBER + rb"(?:[\s,;]+" + _NUMBER + rb")*[\s,;]*$")
_PCD_KEYS = (b"VERSION", b"FIELDS", b"SIZE", b"TYPE", b"COUNT", b"WIDTH", b"HEIGHT", b"POINTS", b"DATA")


def extension_of(filename: str | None) -> str | None:
    """The lower-case extension of ``filename`` without the dot, or None when it has none."""
    if not filename or "." not in filename:
        return None
    return filename.rsplit(".", 1)[1].lower()


def _text_lines(head: bytes, n: int = 16) -> list[bytes]:
    lines = head.replace(b"\r\n", b"\n").replace(b"\r", b"\n").split(b"\n")
    # the last piece may be cut by the head limit; keep it only if the head is the whole file
    return [line for line in lines[: n + 1]][:n]


def _is_text(head: bytes) -> bool:
    if not head:
        return False
    sample = head[:2048]
    if b"\x00" in sample:
        return False
    printable = sum(32 <= b < 127 or b in (9, 10, 13) for b in sample)
    return printable / len(sample) > 0.97


def _is_binary_stl(head: bytes, size: int | None) -> bool:
    if len(head) < 84:
        return False
    (count,) = struct.unpack_from("<I", head, 80)
    return size is not None and size == 84 + 50 * count


def _laz_or_las(head: bytes) -> str:
    # point data format id at byte 104; LAZ sets bit 7 (or bit 6 in old writers)
    if len(head) > 104 and head[104] & 0xC0:
        return "laz"
    return "las"


def _npz_like(head: bytes) -> bool:
    # first local file header: name length at 26, name at 30
    if len(head) < 30:
        return False
    (name_len,) = struct.unpack_from("<H", head, 26)
    name = head[30 : 30 + name_len]
    return name.endswith(b".npy")


def _looks_ptx(lines: list[bytes]) -> bool:
    if len(lines) < 10:
        return False
    if not (_INT_LINE.match(lines[0]) and _INT_LINE.match(lines[1])):
        return False
    widths = [len(lines[i].split()) for i in range(2, 10)]
    return widths == [3, 3, 3, 3, 4, 4, 4, 4] and all(_NUMS_LINE.match(lines[i]) for i in range(2, 10))


def _looks_pts(lines: list[bytes]) -> bool:
    data = [line for line in lines[1:] if line.strip()]
    return (
        bool(lines)
        and _INT_LINE.match(lines[0]) is not None
        and bool(data)
        and all(_NUMS_LINE.match(line) and len(line.split()) in (3, 4, 6, 7) for line in data[:-1] or data)
    )


def _looks_table(lines: list[bytes]) -> bool:
    body = [line for line in lines if line.strip() and not line.lstrip().startswith((b"#", b"//", b"%"))]
    if not body:
        return False
    # a header row of names is allowed first; the rest must be numeric columns (the last line
    # may be cut by the head limit)
    numeric = [bool(_NUMS_LINE.match(line)) for line in body]
    if not numeric[0]:
        numeric = numeric[1:]
    checked = numeric[:-1] if len(numeric) > 1 else numeric
    return bool(checked) and all(checked)


def detect_format(head: bytes, filename: str | None = None, size: int | None = None) -> str:
    """Name the format of a file from its first bytes.

    head: the first bytes (4 KiB is plenty); filename: an optional hint; size: total size in
    bytes when known (lets binary STL be told apart from text starting with ``solid``).
    Returns one of ``CLOUD_FORMATS``; raises InvalidInput ``unsupported_format`` (recognised but
    not read) or ``unrecognised_format``.
    """
    ext = extension_of(filename)
    if head.startswith(b"ply\n") or head.startswith(b"ply\r\n"):
        return "ply"
    if head.startswith(b"LASF"):
        return _laz_or_las(head)
    if head.startswith(b"ASTM-E57"):
        return "e57"
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head.startswith(b"glTF"):
        return "glb"
    if head.startswith(b"PK\x03\x04"):
        if _npz_like(head) or ext == "npz":
            return "npz"
        raise InvalidInput("a ZIP archive that is not a NumPy .npz", code="unsupported_format")
    if head.startswith(b"Kaydara FBX Binary"):
        raise InvalidInput("Autodesk FBX is not supported", code="unsupported_format")
    if _is_binary_stl(head, size):
        return "stl"
    # PCD's text header may be followed by binary data, so look before the text test
    header_lines = [line.strip() for line in _text_lines(head, 12)]
    if (header_lines and header_lines[0].startswith(b"# .PCD")) or (
        any(line.split()[:1] == [b"FIELDS"] for line in header_lines)
        and any(line.split()[:1] and line.split()[0] in _PCD_KEYS[4:] for line in header_lines)
    ):
        return "pcd"
    if not _is_text(head):
        if ext in UNSUPPORTED:
            raise InvalidInput(f"{UNSUPPORTED[ext]} files are not supported", code="unsupported_format")
        raise InvalidInput("not a point-cloud or mesh format this reader knows", code="unrecognised_format")
    lines = _text_lines(head)
    first = lines[0].strip() if lines else b""
    if re.match(rb"^(ST)?C?N?4?n?OFF\b", first):
        return "off"
    if first.startswith(b"solid") and (b"facet" in head or b"endsolid" in head):
        return "stl"
    if first.startswith((b"ISO-10303-21", b"{\n", b"{")) and ext in UNSUPPORTED:
        raise InvalidInput(f"{UNSUPPORTED[ext]} files are not supported", code="unsupported_format")
    if first.startswith(b"ISO-10303-21"):
        raise InvalidInput("STEP CAD files are not supported", code="unsupported_format")
    if any(re.match(rb"^\s*(v|vn|vt|f|o|g|mtllib|usemtl)\s", line) for line in lines) and any(
        re.match(rb"^\s*v\s", line) for line in lines
    ):
        return "obj"
    if _looks_ptx(lines):
        return "ptx"
    # a lone integer line followed by 3/4/6/7-column rows is PTS whatever the name says
    if _looks_pts(lines):
        return "pts"
    if _looks_table(lines):
        return "xyz"
    if ext in UNSUPPORTED:
        raise InvalidInput(f"{UNSUPPORTED[ext]} files are not supported", code="unsupported_format")
    raise InvalidInput("not a point-cloud or mesh format this reader knows", code="unrecognised_format")
