"""Mesh formats through trimesh: OBJ, STL, OFF, GLB readers; GLB and OBJ writers.

Reading: ``trimesh.load(..., force="mesh")`` (a GLB loads as a Scene; ``force`` concatenates its
geometry with node transforms applied). STL stores three unshared vertices per triangle, so STL
is loaded with ``process=True`` (vertices merged); other formats keep the file's vertex order
(``process=False``). Every trimesh/parser error becomes ``corrupt_file``.

Units: OBJ/STL/OFF carry none (metres unless ``units=``); GLB is metres by the glTF spec unless
the file's metadata ``units`` (which ``write_mesh_glb`` writes) says otherwise.

GLB writing: ``metadata`` goes into the default scene's ``extras`` (stored once), with ``units``
added; ``read_glb_metadata`` reads it back from the JSON chunk.
"""

from __future__ import annotations

import io
import json
import struct

import numpy as np

from models.errors import InvalidInput
from models.export.frame import UpFrame
from models.io.builder import CloudBuilder, normalise_unit, resolve_units
from models.io.source import Source, check_size
from models.structures import Mesh, PointCloud

_TRIMESH_TYPES = {"obj": "obj", "stl": "stl", "off": "off", "glb": "glb"}


def _load(source: Source, fmt: str, max_bytes: int | None = None):
    import trimesh

    if fmt == "glb":
        check_glb_geometry(source.buffer, max_bytes)
    try:
        loaded = trimesh.load(
            io.BytesIO(bytes(source.buffer)),
            file_type=_TRIMESH_TYPES[fmt],
            force="mesh",
            process=fmt == "stl",
        )
    except InvalidInput:
        raise
    except Exception as exc:  # trimesh raises anything from ValueError to struct.error
        raise InvalidInput(
            f"{fmt.upper()}: cannot parse ({type(exc).__name__}: {exc})", code="corrupt_file"
        ) from exc
    return loaded


def _glb_json(buffer) -> dict:
    """The JSON chunk of a GLB; ``corrupt_file`` / ``truncated_file`` when it is not readable."""
    data = bytes(buffer[:20])
    if len(data) < 20 or data[:4] != b"glTF":
        raise InvalidInput("not a GLB file", code="corrupt_file")
    (length,) = struct.unpack_from("<I", data, 12)
    if length > len(buffer) - 20:
        raise InvalidInput("GLB: JSON chunk runs past the end", code="truncated_file")
    try:
        tree = json.loads(bytes(buffer[20 : 20 + length]))
    except ValueError as exc:
        raise InvalidInput(f"GLB: bad JSON chunk ({exc})", code="corrupt_file") from exc
    if not isinstance(tree, dict):
        raise InvalidInput("GLB: the JSON chunk is not an object", code="corrupt_file")
    return tree


def read_glb_metadata(buffer) -> dict:
    """The default scene's ``extras`` of a GLB, or its top-level ``extras`` where files written
    before the metadata moved keep it (empty when absent); ``corrupt_file`` if not a GLB.
    """
    tree = _glb_json(buffer)
    scenes = tree.get("scenes") or []
    index = tree.get("scene", 0)
    scene = scenes[index] if isinstance(index, int) and 0 <= index < len(scenes) else {}
    for extras in (scene.get("extras") if isinstance(scene, dict) else None, tree.get("extras")):
        if isinstance(extras, dict) and extras:
            return extras
    return {}


#: glTF accessor component type -> bytes, and element type -> components
_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
#: compression extensions trimesh cannot decode: a typed refusal instead of an empty mesh
_UNDECODABLE = frozenset({"KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression"})


def check_glb_geometry(buffer, max_bytes: int | None) -> None:
    """Refuse a GLB whose accessors declare more decoded data than ``max_bytes`` (an accessor
    without a buffer view is ``count`` zeros: a few bytes of JSON can declare gigabytes), or
    that needs a compression extension we cannot decode.
    """
    tree = _glb_json(buffer)
    required = set(tree.get("extensionsRequired") or ()) & _UNDECODABLE
    if required:
        raise InvalidInput(
            f"GLB: compressed with {', '.join(sorted(required))}, which this reader cannot decode",
            code="unsupported_format",
            details={"extensions": sorted(required)},
        )
    total = 0
    for accessor in tree.get("accessors") or ():
        try:
            count = int(accessor.get("count", 0))
            element = _COMPONENT_BYTES[accessor.get("componentType")] * _TYPE_COMPONENTS[accessor.get("type")]
        except (AttributeError, KeyError, TypeError, ValueError):
            raise InvalidInput("GLB: an accessor is malformed", code="corrupt_file") from None
        if count < 0:
            raise InvalidInput("GLB: an accessor has a negative count", code="corrupt_file")
        total += count * element
    check_size(total, max_bytes, "decoded GLB geometry")


def _glb_frame(source: Source, fmt: str) -> tuple[str | None, UpFrame | None]:
    """A GLB's declared units and, for one that c2r3d wrote, the up frame whose root rotation
    trimesh applied (undone by the readers, so the mesh comes back in the scan's frame).
    """
    if fmt != "glb":
        return None, None
    extras = read_glb_metadata(source.buffer)
    units = normalise_unit(str(extras.get("units", "m"))) or "m"
    up = extras.get("up")
    try:
        frame = UpFrame.from_dict(up) if isinstance(up, dict) else None
    except (InvalidInput, KeyError, TypeError, ValueError):
        frame = None
    return units, frame


def read_mesh_trimesh(source: Source, fmt: str, *, units=None, max_bytes=None) -> Mesh:
    """An OBJ, STL, OFF or GLB triangle mesh read through trimesh; ``units`` wins over the file's own.

    A GLB written by c2r3d comes back in the scan's frame (its up-frame root rotation undone);
    ``max_bytes`` caps a GLB's declared decoded geometry. Raises ``no_points``, ``no_faces`` or
    ``corrupt_file``.
    """
    mesh = _load(source, fmt, max_bytes)
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(vertices) == 0:
        raise InvalidInput(f"{fmt.upper()}: no vertices", code="no_points")
    if faces.ndim != 2 or len(faces) == 0:
        raise InvalidInput(f"{fmt.upper()}: no faces (use read_cloud for point clouds)", code="no_faces")
    if not np.isfinite(vertices).all():
        raise InvalidInput(f"{fmt.upper()}: non-finite vertex coordinates", code="corrupt_file")
    file_units, frame = _glb_frame(source, fmt)
    if frame is not None:
        vertices = frame.points_to_scan_frame(vertices)
    return Mesh(vertices=vertices, faces=faces, units=resolve_units(file_units, units))


def read_mesh_vertices(
    source: Source, fmt: str, *, max_points=None, units=None, seed=0, max_bytes=None
) -> PointCloud:
    """The vertices of a mesh file as a cloud (vertex colours kept when the file has them);
    ``max_bytes`` caps a GLB's declared decoded geometry (``check_glb_geometry``).
    """
    if fmt == "obj":
        return _obj_vertices(source, max_points=max_points, units=units, seed=seed)
    mesh = _load(source, fmt, max_bytes)
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if len(vertices) == 0:
        raise InvalidInput(f"{fmt.upper()}: no vertices", code="no_points")
    file_units, frame = _glb_frame(source, fmt)
    meta: dict = {"faces": int(len(getattr(mesh, "faces", [])))}
    if frame is not None:
        vertices = frame.points_to_scan_frame(vertices)
        meta["up"] = list(frame.up)
    builder = CloudBuilder(max_points=max_points, seed=seed)
    builder.add(vertices)
    return builder.build(source_format=fmt, units=resolve_units(file_units, units), meta=meta)


def _obj_vertices(source: Source, *, max_points, units, seed) -> PointCloud:
    """``v x y z [r g b]`` lines only (works for vertex-only OBJ clouds, which trimesh drops)."""
    text = bytes(source.buffer).decode("latin-1")
    rows = [line[2:] for line in text.splitlines() if line.startswith(("v ", "v\t"))]
    if not rows:
        raise InvalidInput("OBJ: no vertices", code="no_points")
    width = len(rows[0].split())
    try:
        values = np.loadtxt(rows, dtype=np.float64, ndmin=2, comments=None, usecols=range(min(width, 6)))
    except ValueError as exc:
        raise InvalidInput(f"OBJ: bad vertex line ({exc})", code="corrupt_file") from exc
    if values.shape[1] < 3:
        raise InvalidInput("OBJ: vertex lines need x y z", code="corrupt_file")
    builder = CloudBuilder(max_points=max_points, seed=seed)
    builder.add(values[:, :3], colors=values[:, 3:6] if values.shape[1] == 6 else None)
    return builder.build(source_format="obj", units=resolve_units(None, units), meta={})


def write_mesh_glb(mesh: Mesh, stream, metadata: dict | None = None) -> None:
    """GLB 2.0; ``metadata`` (JSON-serialisable) lands in the top-level glTF ``extras``."""
    import trimesh

    extras = {"units": mesh.units, **(metadata or {})}
    try:
        json.dumps(extras)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"GLB metadata must be JSON-serialisable ({exc})", code="invalid_option") from exc
    tm = trimesh.Trimesh(
        vertices=mesh.vertices,
        faces=mesh.faces,
        vertex_normals=mesh.vertex_normals,
        process=False,
    )
    for name, values in mesh.vertex_attributes.items():
        values = np.asarray(values)
        if values.shape == (len(mesh.vertices),):
            tm.vertex_attributes[name] = values.astype(np.float32)

    def add_extras(tree: dict) -> None:
        tree["scenes"][tree.get("scene", 0)]["extras"] = extras

    data = trimesh.exchange.gltf.export_glb(
        trimesh.Scene(tm), include_normals=mesh.vertex_normals is not None, tree_postprocessor=add_extras
    )
    stream.write(data)


def write_mesh_obj(mesh: Mesh, stream) -> None:
    """Wavefront OBJ: ``v`` with 12 significant digits (georeferenced precision), 1-based ``f``."""
    stream.write(f"# generated by c2r3d\n# units {mesh.units}\n".encode())
    buffer = io.StringIO()
    np.savetxt(buffer, mesh.vertices, fmt="v %.12g %.12g %.12g")
    if mesh.vertex_normals is not None:
        np.savetxt(buffer, mesh.vertex_normals, fmt="vn %.7g %.7g %.7g")
        faces = mesh.faces + 1
        np.savetxt(buffer, np.repeat(faces, 2, axis=1), fmt="f %d//%d %d//%d %d//%d")
    else:
        np.savetxt(buffer, mesh.faces + 1, fmt="f %d %d %d")
    stream.write(buffer.getvalue().encode())
