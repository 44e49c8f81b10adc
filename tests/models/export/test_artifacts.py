"""Every format read back by an independent reader (trimesh for GLB/PLY/OBJ/STL, pxr for USD)."""

import json
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from models.errors import InvalidInput, UnknownComponent
from models.export import ExportOptions, export, export_artifacts, media_type
from models.export.frame import UpFrame
from models.export.gltf import read_glb_json
from models.structures import Mesh
from tests.conformance import assert_conforming, gltf_problems, usd_problems
from tests.models.postprocess.shapes import mc_bracket

META = {
    "source": "station-3/scan-0042.e57",
    "method": "poisson",
    "model_version": "c2r3d-0.1.0+abc123",
    "metrics": {"chamfer_l1": 0.0123, "watertight": True, "iou": None},
}


def glb_in_scan_frame(path):
    """A GLB's vertices (float64, root rotation undone through its ``extras.up``) and its trimesh."""
    metadata = trimesh.load(path).metadata
    mesh = trimesh.load(path, force="mesh", process=False)
    return UpFrame.from_dict(metadata["up"]).points_to_scan_frame(mesh.vertices), mesh


@pytest.fixture(scope="module")
def scan_mesh() -> Mesh:
    """A mm-unit mesh away from the origin, with per-vertex provenance and distance to the scan."""
    m = mc_bracket(48)
    v = m.vertices + np.array([1200.0, -350.0, 80.0])
    provenance = (v[:, 2] > 80.0).astype(np.uint8)
    distance = np.abs(v[:, 0] - 1200.0) * 0.01  # mm
    return replace(m, vertices=v, vertex_attributes={"provenance": provenance, "distance_to_scan": distance})


@pytest.fixture(scope="module")
def exported(scan_mesh, tmp_path_factory):
    out = tmp_path_factory.mktemp("artifacts")
    options = ExportOptions(formats=("glb", "ply", "obj", "stl", "usdz", "usd"))
    return export(scan_mesh, out, options, META)


def test_export_every_file_passes_the_format_validators(exported):
    assert_conforming(exported.artifacts.values())


def test_validators_fail_a_glb_and_a_usd_that_break_their_specs(exported, tmp_path):
    broken = tmp_path / "broken.glb"
    data = bytearray(exported.artifacts["mesh.glb"].read_bytes())
    data[8:12] = (len(data) + 4).to_bytes(4, "little")  # header length disagrees with the file
    broken.write_bytes(bytes(data))
    assert gltf_problems([broken])[str(broken)]
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "no_metadata.usda"))
    UsdGeom.Mesh.Define(stage, "/mesh")
    stage.GetRootLayer().Save()
    assert usd_problems(tmp_path / "no_metadata.usda")  # no upAxis, metersPerUnit or default prim
    broken.unlink()


def test_export_names_one_artifact_per_format(exported):
    assert set(exported.artifacts) == {
        "mesh.glb",
        "mesh.ply",
        "mesh.obj",
        "mesh.stl",
        "mesh.usdz",
        "mesh.usd",
    }
    assert all(p.is_file() and p.stat().st_size > 0 for p in exported.artifacts.values())
    assert exported.report["bytes"]["mesh.glb"] == exported.artifacts["mesh.glb"].stat().st_size
    assert not [p for p in exported.artifacts["mesh.glb"].parent.iterdir() if p.name.startswith(".tmp")]


def test_export_glb_is_in_metres_scaled_exactly_with_extras(exported, scan_mesh):
    scene = trimesh.load(exported.artifacts["mesh.glb"])
    assert scene.metadata["units"] == "m" and scene.metadata["original_units"] == "mm"
    assert scene.metadata["scale_to_metres"] == 1.0
    for key in ("source", "method", "model_version", "metrics"):
        assert scene.metadata[key] == META[key]
    vertices, mesh = glb_in_scan_frame(exported.artifacts["mesh.glb"])
    expected = (scan_mesh.vertices * 1e-3).astype(np.float32)
    assert np.array_equal(vertices.astype(np.float32), expected)
    assert np.array_equal(mesh.faces, scan_mesh.faces)
    assert mesh.is_watertight


def test_export_glb_stores_the_metrics_once(exported):
    document = read_glb_json(exported.artifacts["mesh.glb"])
    assert document["scenes"][0]["extras"]["metrics"] == META["metrics"]
    assert json.dumps(document).count('"model_version"') == 1
    assert "extras" not in document and "extras" not in document["asset"]


def test_export_glb_reads_back_through_models_io_in_metres(exported, scan_mesh):
    from models.io import read_glb_metadata, read_mesh

    mesh = read_mesh(exported.artifacts["mesh.glb"])
    assert mesh.units == "m" and len(mesh.faces) == len(scan_mesh.faces)
    assert np.allclose(mesh.vertices, scan_mesh.vertices * 1e-3, rtol=1e-6)
    assert read_glb_metadata(exported.artifacts["mesh.glb"].read_bytes())["original_units"] == "mm"


def test_export_glb_carries_vertex_attributes_in_metres(exported, scan_mesh):
    mesh = trimesh.load(exported.artifacts["mesh.glb"], force="mesh", process=False)
    got = np.asarray(mesh.vertex_attributes["_DISTANCE_TO_SCAN"]).reshape(-1)
    assert np.allclose(got, scan_mesh.vertex_attributes["distance_to_scan"] * 1e-3, rtol=1e-6)
    provenance = np.asarray(mesh.vertex_attributes["_PROVENANCE"]).reshape(-1)
    assert np.array_equal(provenance, scan_mesh.vertex_attributes["provenance"])


def _ply_comments(path) -> list[str]:
    head = path.read_bytes()[:65536]
    header = head[: head.index(b"end_header")].decode("ascii")
    return [line[len("comment ") :] for line in header.splitlines() if line.startswith("comment ")]


def test_export_ply_keeps_scan_units_and_vertex_attributes(exported, scan_mesh):
    path = exported.artifacts["mesh.ply"]
    mesh = trimesh.load(path, process=False)
    assert np.array_equal(np.asarray(mesh.vertices), scan_mesh.vertices)  # float64, mm, scan frame
    raw = mesh.metadata["_ply_raw"]["vertex"]["data"]
    assert np.array_equal(raw["provenance"], scan_mesh.vertex_attributes["provenance"])
    assert np.allclose(raw["distance_to_scan"], scan_mesh.vertex_attributes["distance_to_scan"], rtol=1e-6)
    comments = _ply_comments(path)
    assert "units mm" in comments
    meta = json.loads(next(c for c in comments if c.startswith("c2r3d-metadata "))[len("c2r3d-metadata ") :])
    assert meta["units"] == "mm" and meta["scale_to_metres"] == 1e-3 and meta["metrics"] == META["metrics"]


def test_export_obj_keeps_scan_units_and_metadata_comment(exported, scan_mesh):
    path = exported.artifacts["mesh.obj"]
    mesh = trimesh.load(path, process=False)
    assert len(mesh.faces) == len(scan_mesh.faces)
    assert np.allclose(np.sort(mesh.vertices, axis=0), np.sort(scan_mesh.vertices, axis=0), atol=1e-8)
    lines = path.read_text().splitlines()
    assert "# units: mm" in lines
    meta = json.loads(next(x for x in lines if x.startswith("# c2r3d-metadata "))[len("# c2r3d-metadata ") :])
    assert meta["source"] == META["source"]


def test_export_stl_is_binary_in_scan_units(exported, scan_mesh):
    path = exported.artifacts["mesh.stl"]
    assert path.read_bytes()[:80].startswith(b"c2r3d units=mm lod=0")
    mesh = trimesh.load(path)
    assert len(mesh.faces) == len(scan_mesh.faces) and mesh.is_watertight
    assert np.allclose(mesh.bounds, [scan_mesh.vertices.min(0), scan_mesh.vertices.max(0)], atol=1e-3)
    assert mesh.volume > 0  # outward facet order survived


@pytest.mark.parametrize("name", ["mesh.usdz", "mesh.usd"])
def test_export_usd_is_in_metres_scaled_exactly_with_custom_data(exported, scan_mesh, name):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(exported.artifacts[name]))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    root = stage.GetDefaultPrim()
    data = root.GetCustomData()
    assert data["c2r3d"]["units"] == "m" and data["c2r3d"]["original_units"] == "mm"
    assert data["c2r3d"]["method"] == "poisson" and data["c2r3d"]["metrics"]["chamfer_l1"] == 0.0123
    assert json.loads(data["c2r3d_json"])["metrics"] == META["metrics"]
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/mesh"))
    world = UsdGeom.Xformable(mesh.GetPrim()).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
    assert np.array_equal(np.asarray(world), np.eye(4))  # near the origin: no translate op needed
    points = np.asarray(mesh.GetPointsAttr().Get())
    assert np.array_equal(points, (scan_mesh.vertices * 1e-3).astype(np.float32))
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
    assert np.array_equal(indices, scan_mesh.faces)
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    dist = UsdGeom.PrimvarsAPI(mesh.GetPrim()).GetPrimvar("distance_to_scan")
    assert dist.GetInterpolation() == UsdGeom.Tokens.vertex
    assert np.allclose(
        np.asarray(dist.Get()), scan_mesh.vertex_attributes["distance_to_scan"] * 1e-3, rtol=1e-6
    )


def test_export_lod_writes_levels_and_msft_lod_nodes(scan_mesh, tmp_path):
    from models.export.gltf import read_glb_json

    result = export(scan_mesh, tmp_path, ExportOptions(formats=("glb", "stl"), faces=4000, lod=True), META)
    assert set(result.artifacts) == {f"mesh{s}.{e}" for s in ("", "_lod1", "_lod2") for e in ("glb", "stl")}
    faces = [
        len(trimesh.load(result.artifacts[f"mesh{s}.glb"], force="mesh").faces)
        for s in ("", "_lod1", "_lod2")
    ]
    assert abs(faces[0] - 4000) <= 400 and abs(faces[1] - 1000) <= 100 and abs(faces[2] - 200) <= 20
    gltf = read_glb_json(result.artifacts["mesh.glb"])
    assert gltf["nodes"][0]["children"] == [1]
    assert gltf["nodes"][1]["extensions"]["MSFT_lod"]["ids"] == [2, 3]
    assert gltf["scenes"][0]["nodes"] == [0]  # viewers without MSFT_lod show LOD 0 only
    assert "MSFT_lod" in gltf["extensionsUsed"] and "extensionsRequired" not in gltf
    lod2 = trimesh.load(result.artifacts["mesh_lod2.glb"])
    assert lod2.metadata["lod"]["level"] == 2 and lod2.metadata["postprocess"]["watertight"] is True
    assert trimesh.load(result.artifacts["mesh_lod2.stl"]).is_watertight
    assert result.report["watertight"] is True


def test_export_center_moves_bbox_centre_to_origin_and_records_offset(scan_mesh, tmp_path):
    result = export(scan_mesh, tmp_path, ExportOptions(formats=("glb", "ply"), center=True), META)
    glb = trimesh.load(result.artifacts["mesh.glb"], force="mesh", process=False)
    assert np.allclose(glb.bounds.mean(axis=0), 0.0, atol=1e-7)
    offset = np.asarray(trimesh.load(result.artifacts["mesh.glb"]).metadata["center_offset"])
    ply = trimesh.load(result.artifacts["mesh.ply"], process=False)
    assert np.allclose(np.asarray(ply.vertices) + offset, scan_mesh.vertices, atol=1e-9)
    assert np.allclose(offset, [1200.0, -350.0, 80.0 + 4.0], atol=1.0)


def test_export_far_from_origin_keeps_precision_with_a_float64_origin(tmp_path):
    # georeferenced: 1 m part at UTM-like coordinates, where float32 steps are 0.25-0.5 m
    m = mc_bracket(32)
    m = replace(m, vertices=m.vertices * 1e-3 + np.array([512_345.0, 4_123_456.0, 210.0]), units="m")
    result = export(m, tmp_path, ExportOptions(formats=("glb", "usdz")), {})
    vertices, _ = glb_in_scan_frame(result.artifacts["mesh.glb"])
    assert np.abs(vertices - m.vertices).max() < 1e-5
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(result.artifacts["mesh.usdz"]))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/mesh"))
    world = np.asarray(UsdGeom.Xformable(mesh.GetPrim()).ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
    points = np.asarray(mesh.GetPointsAttr().Get(), dtype=np.float64)
    in_world = points @ world[:3, :3] + world[3, :3]  # USD matrices are row-vector convention
    assert np.abs(in_world - m.vertices).max() < 1e-5


def test_export_feet_scan_comes_out_in_metres(tmp_path):
    m = replace(mc_bracket(32), units="ft")
    path = export_artifacts(m, tmp_path, formats=("glb",), metadata={})["mesh.glb"]
    scene = trimesh.load(path)
    assert scene.metadata["original_units"] == "ft"
    vertices, _ = glb_in_scan_frame(path)
    assert np.array_equal(vertices.astype(np.float32), (m.vertices * 0.3048).astype(np.float32))


def test_export_artifacts_keyword_form_smooths_and_budgets(tmp_path):
    m = mc_bracket(48)
    paths = export_artifacts(m, tmp_path, formats=("ply",), faces=2000, smooth=3, metadata={"source": "x"})
    assert list(paths) == ["mesh.ply"]
    mesh = trimesh.load(paths["mesh.ply"], process=False)
    assert len(mesh.faces) <= 2200 and mesh.is_watertight


def test_export_unknown_format_lists_valid(tmp_path):
    with pytest.raises(UnknownComponent) as err:
        export(mc_bracket(24), tmp_path, ExportOptions(formats=("fbx",)), {})
    assert "usdz" in err.value.details["valid"]


@pytest.mark.parametrize(
    "options",
    [
        {"formats": ()},
        {"faces": 2},
        {"smooth": -1},
        {"smooth": 101},
        {"faces": 100.5},
        {"formats": ("glb", "glb")},
    ],
)
def test_export_bad_options_raise_invalid_option(tmp_path, options):
    with pytest.raises(InvalidInput) as err:
        export(mc_bracket(24), tmp_path, ExportOptions(**options), {})
    assert err.value.code == "invalid_option"


def test_export_refuses_metadata_that_claims_reserved_keys(tmp_path):
    with pytest.raises(InvalidInput) as err:
        export(mc_bracket(24), tmp_path, ExportOptions(), {"units": "m"})
    assert err.value.details["reserved"] == ["units"]


def test_export_empty_mesh_raises_empty_mesh(tmp_path):
    empty = Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), units="mm")
    with pytest.raises(InvalidInput) as err:
        export(empty, tmp_path, ExportOptions(), {})
    assert err.value.code == "empty_mesh"


def test_export_caller_generator_key_is_kept(tmp_path):
    paths = export_artifacts(
        mc_bracket(24), tmp_path, formats=("glb",), metadata={"generator": "c2r3d-worker"}
    )
    assert trimesh.load(paths["mesh.glb"]).metadata["generator"] == "c2r3d-worker"


def test_media_type_by_artifact_extension():
    assert media_type("mesh_lod2.usdz") == "model/vnd.usdz+zip"
    assert media_type("mesh.glb") == "model/gltf-binary"
    with pytest.raises(UnknownComponent):
        media_type("mesh.fbx")


@pytest.mark.parametrize(
    "up,usd_axis",
    [((0.0, 0.0, 1.0), "Z"), ((0.0, 1.0, 0.0), "Y"), ((0.0, -1.0, 0.0), "Y"), ((1.0, 0.0, 0.0), "Y")],
)
def test_export_glb_and_usd_stand_the_scan_up_on_the_viewers_up(tmp_path, up, usd_axis):
    from pxr import Usd, UsdGeom

    # a column 4x taller along the scan's up than across
    column = trimesh.creation.box(extents=np.where(np.abs(up) > 0, 0.4, 0.1))
    mesh = Mesh(vertices=column.vertices, faces=column.faces.astype(np.int64), units="m")
    frame = UpFrame(up, "option")
    result = export(mesh, tmp_path, ExportOptions(formats=("glb", "usd"), up=frame), {})
    glb = trimesh.load(result.artifacts["mesh.glb"])
    assert np.allclose(glb.extents, [0.1, 0.4, 0.1])  # glTF: +Y is up
    assert read_glb_json(result.artifacts["mesh.glb"])["nodes"][0]["extras"]["up"]["up"] == list(up)
    vertices, _ = glb_in_scan_frame(result.artifacts["mesh.glb"])
    assert np.allclose(vertices.min(axis=0), column.bounds[0]) and np.allclose(
        vertices.max(axis=0), column.bounds[1]
    )
    stage = Usd.Stage.Open(str(result.artifacts["mesh.usd"]))
    assert UsdGeom.GetStageUpAxis(stage) == usd_axis
    box = UsdGeom.BBoxCache(Usd.TimeCode.Default(), ["default"]).ComputeWorldBound(stage.GetPseudoRoot())
    size = np.asarray(box.ComputeAlignedRange().GetSize())
    assert np.isclose(size["XYZ".index(usd_axis)], 0.4) and np.isclose(size.sum(), 0.6)


def test_glb_names_its_node_after_the_asset_and_carries_a_material_and_the_version(tmp_path):
    from models.versions import c2r3d_version

    paths = export_artifacts(
        mc_bracket(24), tmp_path, formats=("glb",), lod=True, metadata={"source": "bracket_scan.e57"}
    )
    gltf = read_glb_json(paths["mesh.glb"])
    names = [n["name"] for n in gltf["nodes"]]
    assert names[:3] == ["scan_frame", "bracket_scan", "bracket_scan_lod1"]
    assert gltf["asset"]["generator"] == f"c2r3d {c2r3d_version()}"
    assert gltf["materials"][0]["pbrMetallicRoughness"]["metallicFactor"] == 0.0
    assert all(p["material"] == 0 for m in gltf["meshes"] for p in m["primitives"])
    assert_conforming([paths["mesh.glb"]])


def test_export_usd_is_a_component_with_a_bound_material_and_its_lods_as_variants(scan_mesh, tmp_path):
    from pxr import Usd, UsdGeom, UsdShade

    result = export(scan_mesh, tmp_path, ExportOptions(formats=("usd", "usdz"), lod=True), META)
    assert_conforming([result.artifacts["mesh.usd"], result.artifacts["mesh.usdz"]])
    stage = Usd.Stage.Open(str(result.artifacts["mesh.usd"]))
    root = stage.GetDefaultPrim()
    assert Usd.ModelAPI(root).GetKind() == "component"
    lod = root.GetVariantSets().GetVariantSet("lod")
    assert lod.GetVariantNames() == ["lod0", "lod1", "lod2"] and lod.GetVariantSelection() == "lod0"
    faces = {}
    for name in lod.GetVariantNames():
        lod.SetVariantSelection(name)
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/mesh"))
        faces[name] = len(mesh.GetFaceVertexCountsAttr().Get())
        bound, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
        assert bound.GetPath() == "/Root/Looks/surface"
    assert faces["lod0"] == len(scan_mesh.faces) and faces["lod0"] > faces["lod1"] > faces["lod2"]
