"""USD / USDZ writer (Pixar's ``usd-core``, ``pxr``).

The stage declares ``metersPerUnit = 1`` and the scan's up axis (``ExportOptions.up``): a Z-up
scan gets ``upAxis = Z``, a Y-up scan ``upAxis = Y``, both with points exactly in the scan's
frame; any other up direction (a Y-down camera frame, a tilted scan) gets ``upAxis = Y`` and a
rotation on ``/Root`` that stands it upright (``models.export.frame``). Points are in metres.
Layout::

    /Root            Xform, the default prim, kind "component"; customData = the metadata;
                     the up rotation when needed, then a float64 translate op when the mesh
                     is far from the origin (see units.py); with LODs a variant set "lod"
                     (lod0 selected, lod1, lod2, ...) that holds /Root/mesh per level
    /Root/Looks/surface   UsdPreviewSurface material (plain grey), bound to the mesh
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
from collections.abc import Sequence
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


def _write_stage(
    mesh: Mesh, path: Path, metadata: dict, frame: UpFrame, lower_levels: Sequence[Mesh] = ()
) -> None:
    from pxr import Gf, Kind, Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if frame.axis == "+z" else UsdGeom.Tokens.y)
    text = json.dumps(metadata, separators=(",", ":"), sort_keys=True)
    stage.GetRootLayer().customLayerData = {"c2r3d_json": text}
    root = UsdGeom.Xform.Define(stage, "/Root")
    stage.SetDefaultPrim(root.GetPrim())
    # a component: what asset browsers and scene assemblers treat as one placeable asset
    Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)
    root.GetPrim().SetCustomData({"c2r3d": _usd_value(metadata), "c2r3d_json": text})
    if frame.axis not in ("+z", "+y"):
        # USD composes row vectors (p' = p M), so the column-vector rotation goes in transposed
        root.AddTransformOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Matrix4d(frame.to_y_up.T.tolist()))
    origin = float32_origin(np.asarray(mesh.vertices, dtype=np.float64))
    if np.any(origin != 0.0):
        root.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*origin.tolist()))
    material = _default_material(stage)
    levels = [mesh, *lower_levels]
    if len(levels) == 1:
        _define_mesh(stage, mesh, origin, material)
    else:
        lod = root.GetPrim().GetVariantSets().AddVariantSet("lod")
        for number, level in enumerate(levels):
            lod.AddVariant(f"lod{number}")
            lod.SetVariantSelection(f"lod{number}")
            with lod.GetVariantEditContext():
                _define_mesh(stage, level, origin, material)
        lod.SetVariantSelection("lod0")
    stage.GetRootLayer().Save()


def _default_material(stage):
    """``/Root/Looks/surface``: a plain grey UsdPreviewSurface, so importers that need a bound
    material (render delegates, DT platforms) show the part instead of a fallback.
    """
    from pxr import Gf, Sdf, UsdGeom, UsdShade

    UsdGeom.Scope.Define(stage, "/Root/Looks")
    material = UsdShade.Material.Define(stage, "/Root/Looks/surface")
    shader = UsdShade.Shader.Define(stage, "/Root/Looks/surface/preview")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.7, 0.7, 0.72))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.6)
    shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.0)
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return material


def _define_mesh(stage, mesh: Mesh, origin: np.ndarray, material) -> None:
    """``/Root/mesh`` (in the current edit target: the layer, or one LOD variant)."""
    from pxr import Gf, Sdf, UsdGeom, UsdShade, Vt

    vertices = np.asarray(mesh.vertices, dtype=np.float64)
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
    UsdShade.MaterialBindingAPI.Apply(geom.GetPrim()).Bind(material)


def write_usd(
    mesh: Mesh, path: Path, metadata: dict, *, lower_levels=(), frame: UpFrame = DEFAULT_FRAME
) -> None:
    """A binary USD (``.usd``, crate format) at ``path``; ``mesh`` in metres, its coarser
    ``lower_levels`` as the variants ``lod1``, ``lod2``, ... of the ``lod`` variant set.
    """
    _write_stage(mesh, Path(path), metadata, frame, lower_levels)


def write_usdz(
    mesh: Mesh, path: Path, metadata: dict, *, lower_levels=(), frame: UpFrame = DEFAULT_FRAME
) -> None:
    """A USDZ package at ``path`` holding one crate layer; ``mesh`` in metres (LOD variants as
    ``write_usd``).
    """
    from pxr import UsdUtils

    with tempfile.TemporaryDirectory(prefix="c2r3d-usd-") as tmp:
        layer = Path(tmp) / "mesh.usdc"
        _write_stage(mesh, layer, metadata, frame, lower_levels)
        packaged = Path(tmp) / "mesh.usdz"
        if not UsdUtils.CreateNewUsdzPackage(str(layer), str(packaged)):
            raise OSError(f"usd-core could not package {layer}")
        shutil.move(str(packaged), str(path))
