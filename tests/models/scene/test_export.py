import numpy as np
import trimesh

from models.export import ExportOptions
from models.export.frame import UpFrame
from models.export.gltf import read_glb_json
from models.io import read_glb_metadata
from models.scene.cluster import SceneObject
from models.scene.export import export_scene, floor_mesh, write_scene_glb
from models.scene.run import ObjectResult
from models.structures import Mesh


def _box(centre, size, units="mm") -> Mesh:
    b = trimesh.creation.box(size)
    b.apply_translation(centre)
    return Mesh.from_trimesh(b, units=units)


def _object(i: int, mesh: Mesh) -> ObjectResult:
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    record = SceneObject(i, f"object_{i:02d}", 100 - i, tuple(lo), tuple(hi), tuple((lo + hi) / 2))
    metrics = {
        "method": "grid-prior",
        "units": mesh.units,
        "mesh": {"watertight": True},
        "timings": {"total": 1},
    }
    return ObjectResult(record=record, mesh=mesh, metrics=metrics)


def test_scene_glb_has_one_named_node_per_object_in_metres(tmp_path):
    path = tmp_path / "scene.glb"
    write_scene_glb(
        [("object_00", _box((0, 0, 0), (100, 50, 20))), ("object_01", _box((500, 0, 0), (10, 10, 10)))],
        path,
        {"source": "t"},
    )
    gltf = read_glb_json(path)
    assert [n["name"] for n in gltf["nodes"]] == ["scan_frame", "object_00", "object_01"]
    assert gltf["scenes"][0]["nodes"] == [0] and gltf["nodes"][0]["children"] == [1, 2]
    scene = trimesh.load(path)
    # Z-up scan frame (the default) under a root that puts +Z on glTF's +Y: y_gltf = z, z_gltf = -y
    assert np.allclose(scene.bounds, [[-0.05, -0.01, -0.025], [0.505, 0.01, 0.025]], atol=1e-6)


def test_scene_glb_far_away_objects_keep_their_true_position(tmp_path):
    path = tmp_path / "scene.glb"
    far = (636600.0, 849200.0, 460.0)
    write_scene_glb([("object_00", _box(far, (30, 30, 30), units="ft"))], path, {})
    gltf = read_glb_json(path)
    assert "translation" in gltf["nodes"][1]
    scene = trimesh.load(path)
    centre = UpFrame.from_dict(scene.metadata["up"]).points_to_scan_frame(scene.bounds.mean(axis=0)[None])
    assert np.allclose(centre[0], np.asarray(far) * 0.3048, atol=1e-3)


def test_export_scene_writes_objects_folders_and_scene(tmp_path):
    objects = [_object(0, _box((0, 0, 0), (100, 50, 20))), _object(1, _box((300, 0, 0), (20, 20, 20)))]
    result = export_scene(objects, tmp_path, ExportOptions(formats=("glb", "ply")), {"source": "scan.ply"})
    assert set(result.artifacts) == {
        "objects/00/mesh.glb", "objects/00/mesh.ply", "objects/01/mesh.glb", "objects/01/mesh.ply", "scene.glb",
    }  # fmt: skip
    ply = trimesh.load(result.artifacts["objects/01/mesh.ply"])
    assert np.allclose(ply.bounds.mean(axis=0), [300, 0, 0])  # PLY keeps the scan's units (mm)
    extras = read_glb_metadata(result.artifacts["objects/00/mesh.glb"])
    assert extras["object"]["name"] == "object_00" and extras["source"] == "scan.ply"


def test_scene_nodes_carry_each_objects_record_and_metrics(tmp_path):
    objects = [_object(0, _box((0, 0, 0), (100, 50, 20))), _object(1, _box((300, 0, 0), (20, 20, 20)))]
    result = export_scene(objects, tmp_path, ExportOptions(formats=("glb",)), {"source": "scan.ply"})
    nodes = {n["name"]: n for n in read_glb_json(result.artifacts["scene.glb"])["nodes"]}
    extras = nodes["object_01"]["extras"]
    assert extras["object"]["point_count"] == 99 and extras["metrics"]["method"] == "grid-prior"
    assert extras["metrics"]["mesh"] == {"watertight": True} and "timings" not in extras["metrics"]


def test_scene_floor_node_lies_on_the_removed_plane_under_the_objects(tmp_path):
    objects = [_object(0, _box((0, 0, 10), (100, 50, 20))), _object(1, _box((300, 0, 10), (20, 20, 20)))]
    metrics = {
        "offset": [0.0, 0.0, 0.0],
        "scene": {
            "clean": {"planes": [{"normal": [0.0, 0.0, 1.0], "d": 0.0, "kind": "floor", "removed": 9}]}
        },
    }
    floor = floor_mesh(metrics, objects)
    assert np.allclose(floor.vertices[:, 2], 0.0)
    lo, hi = floor.vertices.min(axis=0), floor.vertices.max(axis=0)
    assert lo[0] < -50 and hi[0] > 310 and lo[1] < -25 and hi[1] > 25
    tri = floor.vertices[floor.faces[0]]
    assert np.cross(tri[1] - tri[0], tri[2] - tri[0])[2] > 0  # faces up
    result = export_scene(objects, tmp_path, ExportOptions(formats=("glb",)), {}, floor=floor)
    gltf = read_glb_json(result.artifacts["scene.glb"])
    assert [n["name"] for n in gltf["nodes"]] == ["scan_frame", "object_00", "object_01", "floor"]
    assert floor_mesh({"scene": {"clean": {"planes": []}}}, objects) is None


def test_every_object_of_a_scene_glb_carries_normals_and_the_file_validates(tmp_path):
    from dataclasses import replace

    from tests.conformance import assert_conforming

    bare = [replace(_box((0, 0, 0), (100, 50, 20)), vertex_normals=None), _box((500, 0, 0), (10, 10, 10))]
    path = tmp_path / "scene.glb"
    write_scene_glb([(f"object_{i:02d}", m) for i, m in enumerate(bare)], path, {"source": "t"})
    gltf = read_glb_json(path)
    assert all("NORMAL" in p["attributes"] for mesh in gltf["meshes"] for p in mesh["primitives"])
    assert_conforming([path])
