"""USD / USDZ writer (Pixar's ``usd-core``, ``pxr``).

The stage declares ``metersPerUnit = 1`` and the scan's up axis (``ExportOptions.up``): a Z-up
scan gets ``upAxis = Z``, a Y-up scan ``upAxis = Y``, both with points exactly in the scan's
frame; any other up direction (a Y-down camera frame, a tilted scan) gets ``upAxis = Y`` and a
rotation on ``/Root`` that stands it upright (``models.export.frame``). Points are in metres.
Layout::

    /Root            Xform, the default prim; customData = the metadata; the up rotation
                     when needed, then a float64 translate op when the mesh is far from the
                     origin (see units.py)
    /Root/mesh       Mesh, subdivisionScheme "none" (a scanned part is not a subdivision
                     cage), normals, one ``primvars:<name>`` per vertex attribute

The metadata is stored twice: ``customData["c2r3d"]`` holds it converted to USD types (lists
become JSON strings, None values are dropped, as VtDictionary has no null), and
``customData["c2r3d_json"]`` holds the exact JSON; the layer's ``customLayerData`` holds the
same JSON so tools that read only layer metadata see it too.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from models.export.frame import DEFAULT_FRAME, UpFrame
from models.export.units import float32_origin
from models.structures import Mesh


def _usd_value(value):
    if isinstance(value, dict):
        return {str(k): _usd_value(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return json.dumps(value, separators=(",", ":"))
    return value


def _write_stage(mesh: Mesh, path: Path, metadata: dict, frame: UpFrame) -> None:
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if frame.axis == "+z" else UsdGeom.Tokens.y)
    text = json.dumps(metadata, separators=(",", ":"), sort_keys=True)
    stage.GetRootLayer().customLayerData = {"c2r3d_json": text}
    root = UsdGeom.Xform.Define(stage, "/Root")
    stage.SetDefaultPrim(root.GetPrim())
    root.GetPrim().SetCustomData({"c2r3d": _usd_value(metadata), "c2r3d_json": text})
    if frame.axis not in ("+z", "+y"):
        # USD composes row vectors (p' = p M), so the column-vector rotation goes in transposed
        root.AddTransformOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Matrix4d(frame.to_y_up.T.tolist()))
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    origin = float32_origin(vertices)
    if np.any(origin != 0.0):
        root.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*origin.tolist()))
    local = (vertices - origin).astype(np.float32)
    geom = UsdGeom.Mesh.Define(stage, "/Root/mesh")
    geom.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(local))
    geom.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(mesh.faces), 3, dtype=np.int32)))
    geom.CreateFaceVertexIndicesAttr(
        Vt.IntArray.FromNumpy(np.asarray(mesh.faces, dtype=np.int32).reshape(-1))
    )
    geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    geom.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    if len(local):
        geom.CreateExtentAttr(
            Vt.Vec3fArray([Gf.Vec3f(*local.min(axis=0).tolist()), Gf.Vec3f(*local.max(axis=0).tolist())])
        )
    if mesh.vertex_normals is not None:
        geom.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(mesh.vertex_normals, dtype=np.float32)))
        geom.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    primvars = UsdGeom.PrimvarsAPI(geom)
    for name, values in sorted(mesh.vertex_attributes.items()):
        values = np.asarray(values)
        if values.shape != (len(vertices),):
            continue
        primvar = primvars.CreatePrimvar(name, Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
        primvar.Set(Vt.FloatArray.FromNumpy(values.astype(np.float32)))
    stage.GetRootLayer().Save()


def write_usd(
    mesh: Mesh, path: Path, metadata: dict, *, lower_levels=(), frame: UpFrame = DEFAULT_FRAME
) -> None:
    """A binary USD (``.usd``, crate format) at ``path``; ``mesh`` in metres."""
    _write_stage(mesh, Path(path), metadata, frame)


def write_usdz(
    mesh: Mesh, path: Path, metadata: dict, *, lower_levels=(), frame: UpFrame = DEFAULT_FRAME
) -> None:
    """A USDZ package at ``path`` holding one crate layer; ``mesh`` in metres."""
    from pxr import UsdUtils

    with tempfile.TemporaryDirectory(prefix="c2r3d-usd-") as tmp:
        layer = Path(tmp) / "mesh.usdc"
        _write_stage(mesh, layer, metadata, frame)
        packaged = Path(tmp) / "mesh.usdz"
        if not UsdUtils.CreateNewUsdzPackage(str(layer), str(packaged)):
            raise OSError(f"usd-core could not package {layer}")
        shutil.move(str(packaged), str(path))
