from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from models.errors import InvalidInput
from models.io import read_cloud
from models.metrics import compare_meshes
from models.pipeline import ReconstructOptions
from models.reconstruct import reconstruct
from models.scene.cleanup import SceneCleanConfig, clean_scene
from models.scene.cluster import ClusterConfig, segment_objects
from models.scene.config import SceneConfig
from models.scene.region import Ball, Box
from models.structures import Mesh

FLOOR = SceneCleanConfig(remove_floor=True)


def test_synthetic_scene_separates_every_part_and_drops_the_floor(three_part_scene):
    scan = three_part_scene.scan
    # carry each point's original index through clean-up in the intensity channel
    cloud = replace(scan.cloud, intensity=np.arange(len(scan.cloud), dtype=np.float32))
    cleaned, report = clean_scene(cloud, FLOOR)
    objects, index, _ = segment_objects(cleaned)
    assert report.planes[0].kind == "floor"
    assert len(objects) == len(three_part_scene.parts)
    original = cleaned.intensity.astype(np.int64)
    in_object = index >= 0
    assert scan.is_floor[original[in_object]].mean() < 0.01  # the floor is gone
    faces = scan.face_index[original]
    for obj in objects:
        mine = (index == obj.index) & (faces >= 0)
        parts = three_part_scene.part_of_face[faces[mine]]
        assert np.bincount(parts).max() / len(parts) > 0.99  # each object is one part


def test_synthetic_scene_mode_all_meshes_overlap_their_parts(three_part_scene):
    options = ReconstructOptions(
        method="implicit-hoppe", resolution=64, scene=SceneConfig(mode="all", clean=FLOOR)
    )
    result = reconstruct(three_part_scene.scan.cloud, options)
    assert len(result.objects) == 3 and result.metrics["scene"]["cluster"]["objects"] == 3
    assert len(result.metrics["objects"]) == 3 and result.metrics["mesh"]["components"] >= 3
    for obj in result.objects:
        centre = np.asarray(obj.record.centroid)
        k = int(
            np.argmin(
                [np.linalg.norm(p.bounds.mean(axis=0)[:2] - centre[:2]) for p in three_part_scene.parts]
            )
        )
        part = Mesh.from_trimesh(three_part_scene.parts[k], units="mm")
        m = compare_meshes(obj.mesh, part, n_samples=20000, iou_points=20000)
        assert m["iou"] > 0.45, (three_part_scene.families[k], m["iou"])
        assert obj.metrics["mesh"]["watertight"]


def test_mode_largest_returns_the_biggest_object_only(three_part_scene):
    options = ReconstructOptions(method="ball-pivoting", scene=SceneConfig(mode="largest", clean=FLOOR))
    result = reconstruct(three_part_scene.scan.cloud, options)
    scene = result.metrics["scene"]
    assert result.objects == () and scene["selected"]["name"] == "object_00"
    lo, hi = result.mesh.vertices.min(axis=0), result.mesh.vertices.max(axis=0)
    assert np.all(lo >= np.asarray(scene["selected"]["bbox_min"]) - 5)
    assert np.all(hi <= np.asarray(scene["selected"]["bbox_max"]) + 5)


def test_crop_keeps_one_part_of_the_scene(three_part_scene):
    part = three_part_scene.parts[2]
    lo, hi = part.bounds
    options = ReconstructOptions(method="ball-pivoting", crop=Box.from_corners(tuple(lo - 5), tuple(hi + 5)))
    result = reconstruct(three_part_scene.scan.cloud, options)
    region = result.metrics["scene"]["region"]
    assert region["kept_points"] < 0.2 * region["input_points"]
    assert np.all(result.mesh.vertices.min(axis=0) >= lo - 6)


def test_no_object_left_is_a_typed_error(three_part_scene):
    options = ReconstructOptions(
        scene=SceneConfig(mode="all", clean=FLOOR, cluster=ClusterConfig(min_object_points=10**7))
    )
    with pytest.raises(InvalidInput) as err:
        reconstruct(three_part_scene.scan.cloud, options)
    assert err.value.code == "no_objects"


def test_pcl_tabletop_finds_the_mug(samples_dir):
    cloud = read_cloud(samples_dir / "table_scene_mug_stereo_textured.pcd")
    # the sensor is at the origin: drop the room behind the table, then the table plane
    clean = SceneCleanConfig(remove_floor=True, max_range=1.5)
    options = ReconstructOptions(
        method="ball-pivoting",
        scene=SceneConfig(mode="all", clean=clean, cluster=ClusterConfig(min_object_size=0.03)),
    )
    result = reconstruct(cloud, options)
    assert [o.record.name for o in result.objects] == ["object_00"]
    size = np.asarray(result.objects[0].record.size)
    assert np.all((size > 0.05) & (size < 0.2))  # a mug, in metres


#: the second PCL tabletop frame (milk carton, bleach bottle and smaller things on a table),
#: from the shared data set beside the repository (not shipped in samples/)
MILK_FRAME = (
    Path(__file__).resolve().parents[3].parent
    / "shared/data/pointclouds/pcl/milk_cartoon_all_small_clorox.pcd"
)


@pytest.mark.skipif(not MILK_FRAME.exists(), reason="the shared PCL data set is not beside the repository")
def test_pcl_tabletop_with_several_objects_gives_one_mesh_each():
    cloud = read_cloud(MILK_FRAME)
    clean = SceneCleanConfig(remove_floor=True, max_range=1.5)
    options = ReconstructOptions(
        method="ball-pivoting",
        scene=SceneConfig(mode="all", clean=clean, cluster=ClusterConfig(min_object_size=0.03)),
    )
    result = reconstruct(cloud, options)
    # measured: 4 objects, 6-25 cm (the carton, the bottle, a box and a small item), table removed
    assert 3 <= len(result.objects) <= 6
    for obj in result.objects:
        size = np.asarray(obj.record.size)
        assert size.max() < 0.35 and size.max() > 0.03  # table-top objects in metres, not the table
        assert len(obj.mesh.faces) > 0
    assert result.metrics["scene"]["clean"]["planes"][0]["kind"] == "floor"


def test_autzen_tile_crop_and_mode_all_stay_georeferenced(samples_dir):
    cloud = read_cloud(samples_dir / "autzen_trim.laz")
    crop = Ball((636600.0, 849200.0, 460.0), 300.0)  # true State Plane feet, as `c2r3d info` prints
    options = ReconstructOptions(
        method="ball-pivoting",
        roi=crop,
        scene=SceneConfig(
            mode="all",
            clean=SceneCleanConfig(remove_floor=True, up=(0, 0, 1)),
            cluster=ClusterConfig(min_object_size=20.0),
        ),
    )
    result = reconstruct(cloud, options)
    assert 1 <= len(result.objects) <= 12
    assert result.mesh.units == "ft"
    centre = result.mesh.vertices.mean(axis=0)
    assert np.linalg.norm(centre[:2] - [636600.0, 849200.0]) < 300.0  # metres-in-metres-out: offsets kept


def test_cli_mode_all_writes_the_scene_as_the_named_glb(samples_dir, tmp_path):
    import json

    import trimesh

    from models.export.gltf import read_glb_json
    from service.cli import app

    out = tmp_path / "mug.glb"
    args = [
        "reconstruct", str(samples_dir / "table_scene_mug_stereo_textured.pcd"), "-o", str(out), "--method",
        "ball-pivoting", "--mode", "all", "--remove-floor", "--max-range", "1.5", "--min-object-size", "0.03",
        "--metrics", str(tmp_path / "m.json"), "-q", "--floor-node", "--ply",
    ]  # fmt: skip
    done = CliRunner().invoke(app, args)
    assert done.exit_code == 0, done.output
    assert (tmp_path / "mug_scene" / "objects" / "00" / "mesh.glb").exists()
    assert not (tmp_path / "mug_scene" / "scene.glb").exists()
    nodes = {n["name"]: n for n in read_glb_json(out)["nodes"]}
    assert set(nodes) == {"scan_frame", "object_00", "floor"}
    assert nodes["object_00"]["extras"]["metrics"]["method"] == "ball-pivoting"
    scene = trimesh.load(out)
    assert "object_00" in {scene.graph[n][1] for n in scene.graph.nodes_geometry} | set(scene.geometry)
    metrics = json.loads((tmp_path / "m.json").read_text())
    assert metrics["scene"]["cluster"]["objects"] == 1
    # the table was removed as the floor: its normal is the scan's up, which the scene stands on +Y
    assert metrics["up"]["source"] == "floor"
    assert metrics["up"]["up_axis"] is None  # the camera looks down at the table: a tilted up
    assert len(trimesh.load(tmp_path / "mug.ply").faces) > 0  # the merged mesh beside the scene


def test_cli_bad_crop_is_a_one_line_error(samples_dir, tmp_path):
    from service.cli import app

    done = CliRunner().invoke(
        app, ["reconstruct", str(samples_dir / "milk.pcd"), "-o", str(tmp_path / "x.glb"), "--crop", "1,2,3"]
    )
    assert done.exit_code == 2 and "invalid_option" in done.output


def test_scene_objects_take_the_whole_scans_lines_of_sight_floor_included(three_part_scene, monkeypatch):
    import models.scene.run as run
    from models.preprocess.sight import build_sight_lines

    cloud = three_part_scene.scan.cloud
    options = ReconstructOptions(
        method="implicit-hoppe",
        resolution=48,
        scene=SceneConfig(mode="all", clean=SceneCleanConfig(remove_floor=True)),
    )
    with_scene = reconstruct(cloud, options).metrics
    monkeypatch.setattr(run, "build_sight_lines", lambda *a, **k: None)  # each object's own returns only
    own = reconstruct(cloud, options).metrics
    assert with_scene["scene"]["sight_lines"] == {"built": True, "views": 2}
    removed = {o["name"]: o["metrics"]["sight_lines"] for o in with_scene["objects"]}
    alone = {o["name"]: o["metrics"]["sight_lines"] for o in own["objects"]}
    assert {r["source"] for r in removed.values()} == {"scene"} and {r["source"] for r in alone.values()} == {
        "scan"
    }
    scene_volume = sum(r["removed_volume"] for r in removed.values())
    own_volume = sum(r["removed_volume"] for r in alone.values())
    print(f"volume the lines of sight removed: scene {scene_volume:.0f}, own returns {own_volume:.0f} mm^3")
    assert scene_volume > 2 * own_volume
    # and the floor's lines of sight never cut into a part
    sight = build_sight_lines(cloud, inside_allowed=True)
    rng = np.random.default_rng(0)
    for part in three_part_scene.parts:
        q = rng.uniform(part.bounds[0], part.bounds[1], (20_000, 3))
        inside = q[part.contains(q)]
        assert sight.free(inside.astype(np.float32)).mean() <= 0.001
