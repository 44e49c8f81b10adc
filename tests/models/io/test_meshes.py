"""Mesh formats: GLB with extras, OBJ, STL, OFF; mesh vertices as clouds."""

import io

import numpy as np
import pytest
import trimesh

from models.errors import InvalidInput
from models.io import read_cloud, read_glb_metadata, read_mesh, write_mesh
from models.structures import Mesh


@pytest.fixture
def box() -> Mesh:
    tm = trimesh.creation.box(extents=(2.0, 3.0, 4.0))
    return Mesh(np.asarray(tm.vertices), np.asarray(tm.faces, dtype=np.int64), units="mm")


def test_glb_round_trip_with_metadata_in_extras(tmp_path, box):
    meta = {"method": "poisson", "metrics": {"chamfer_l1": 0.01}}
    write_mesh(box, tmp_path / "m.glb", metadata=meta)
    back = read_mesh(tmp_path / "m.glb")
    np.testing.assert_allclose(back.vertices, box.vertices, atol=1e-6)
    np.testing.assert_array_equal(back.faces, box.faces)
    assert back.units == "mm"
    extras = read_glb_metadata(tmp_path / "m.glb")
    assert (
        extras["method"] == "poisson" and extras["metrics"]["chamfer_l1"] == 0.01 and extras["units"] == "mm"
    )
    assert trimesh.load(tmp_path / "m.glb", force="mesh").is_watertight


def test_glb_metadata_must_be_json(tmp_path, box):
    with pytest.raises(InvalidInput) as err:
        write_mesh(box, tmp_path / "m.glb", metadata={"bad": object()})
    assert err.value.code == "invalid_option"


def test_obj_round_trip_keeps_georeferenced_precision_and_units(tmp_path, box):
    geo = Mesh(box.vertices + [636000.0, 849000.0, 400.0], box.faces, units="ft")
    write_mesh(geo, tmp_path / "m.obj")
    back = read_mesh(tmp_path / "m.obj")
    np.testing.assert_allclose(back.vertices, geo.vertices, atol=1e-5)
    np.testing.assert_array_equal(back.faces, geo.faces)
    assert back.units == "ft"


def test_stl_is_merged_into_shared_vertices(box):
    data = trimesh.Trimesh(box.vertices, box.faces).export(file_type="stl")
    mesh = read_mesh(data)
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 12
    cloud = read_cloud(data)
    assert len(cloud) == 8 and cloud.source_format == "stl"


def test_off_mesh_and_vertices(box):
    data = trimesh.Trimesh(box.vertices, box.faces).export(file_type="off").encode()
    mesh = read_mesh(data)
    np.testing.assert_allclose(mesh.vertices, box.vertices)
    assert len(read_cloud(data)) == 8


def test_obj_vertex_only_cloud_with_colours():
    c = read_cloud(b"# cloud\nv 0 0 0 1 0 0\nv 1 1 1 0 1 0\nv 2 2 2 0 0 1\n")
    assert c.source_format == "obj" and len(c) == 3
    np.testing.assert_array_equal(c.colors, [[255, 0, 0], [0, 255, 0], [0, 0, 255]])


def test_real_stl_samples(samples_dir):
    plate = read_mesh(samples_dir / "plate_holes.STL", units="mm")
    assert plate.units == "mm" and len(plate.faces) == 1252
    assert trimesh.Trimesh(plate.vertices, plate.faces).is_watertight
    part = read_mesh(samples_dir / "obj_06.stl")
    assert len(part.vertices) == 2840 and len(part.faces) == 5700


def test_ply_mesh_and_glb_from_the_same_mesh_agree(tmp_path, box):
    write_mesh(box, tmp_path / "m.ply")
    write_mesh(box, tmp_path / "m.glb")
    np.testing.assert_allclose(read_mesh(tmp_path / "m.ply").vertices, read_mesh(tmp_path / "m.glb").vertices,
                               atol=1e-6)  # fmt: skip


def test_garbage_stl_is_corrupt():
    data = b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 zz\nendloop\nendfacet\nendsolid\n"
    with pytest.raises(InvalidInput) as err:
        read_mesh(data)
    assert err.value.code in ("corrupt_file", "no_points", "no_faces")


def test_truncated_glb_is_typed(tmp_path, box):
    write_mesh(box, tmp_path / "m.glb")
    data = (tmp_path / "m.glb").read_bytes()
    with pytest.raises(InvalidInput):
        read_mesh(data[: len(data) // 2])


def test_write_mesh_unknown_format_is_unsupported(tmp_path, box):
    with pytest.raises(InvalidInput) as err:
        write_mesh(box, tmp_path / "m.fbx")
    assert err.value.code == "unsupported_format"


def test_mesh_file_without_faces_is_no_faces():
    with pytest.raises(InvalidInput) as err:
        read_mesh(b"v 0 0 0\nv 1 0 0\n", format="obj")
    assert err.value.code in ("no_faces", "no_points")


def test_glb_written_stream_is_a_valid_gltf(tmp_path, box):
    write_mesh(box, tmp_path / "m.glb", metadata={"a": 1})
    scene = trimesh.load(io.BytesIO((tmp_path / "m.glb").read_bytes()), file_type="glb")
    assert len(scene.geometry) == 1


def test_glb_accessors_declaring_more_than_the_cap_are_too_large_before_decoding():
    from tests.security.corpus import corpus

    files = corpus()
    with pytest.raises(InvalidInput) as err:
        read_cloud(files["glb_zero_accessor_bomb.glb"], max_decoded_bytes=512 * 1024**2)
    assert err.value.code == "too_large" and "decoded GLB geometry" in err.value.message
    with pytest.raises(InvalidInput) as err:
        read_cloud(files["glb_draco_required.glb"])
    assert err.value.code == "unsupported_format"
