import json

import numpy as np
import pytest
import trimesh

from models.export.ply import METADATA_COMMENT, write_ply
from models.io import read_mesh
from models.structures import Mesh


@pytest.fixture
def mesh():
    box = trimesh.creation.box((2.0, 1.0, 0.5))
    v = np.asarray(box.vertices) + [500_000.25, 4_000_000.5, 12.0]  # georeferenced: needs float64
    n = len(v)
    return Mesh(
        vertices=v,
        faces=np.asarray(box.faces),
        vertex_normals=np.asarray(box.vertex_normals, np.float32),
        vertex_attributes={
            "distance_to_scan": np.linspace(0, 1, n),
            "provenance": np.arange(n) % 2 == 0,
            "label": np.arange(n, dtype=np.int64),
        },
        units="m",
    )


def test_written_ply_reads_back_exactly_with_our_reader_and_trimesh(mesh, tmp_path):
    path = tmp_path / "m.ply"
    write_ply(mesh, path, {"method": "implicit-hoppe", "note": "caf\u00e9"})
    back = read_mesh(path)
    assert np.array_equal(back.vertices, mesh.vertices)  # float64 kept
    assert np.array_equal(back.faces, mesh.faces)
    tm = trimesh.load(path, process=False)
    assert np.allclose(tm.vertices, mesh.vertices) and np.array_equal(tm.faces, mesh.faces)


def test_written_ply_carries_units_metadata_and_attributes_for_plyfile(mesh, tmp_path):
    plyfile = pytest.importorskip("plyfile")  # a test-only cross-check (GPL, not a runtime dependency)
    path = tmp_path / "m.ply"
    write_ply(mesh, path, {"method": "implicit-hoppe"})
    data = plyfile.PlyData.read(str(path))
    assert "units m" in data.comments
    meta = next(c for c in data.comments if c.startswith(METADATA_COMMENT))
    assert json.loads(meta[len(METADATA_COMMENT) :]) == {"method": "implicit-hoppe"}
    vertex = data["vertex"]
    assert np.allclose(vertex["distance_to_scan"], mesh.vertex_attributes["distance_to_scan"])
    assert np.array_equal(vertex["provenance"], mesh.vertex_attributes["provenance"].astype(np.uint8))
    assert np.array_equal(vertex["label"], np.arange(len(mesh.vertices)))
    assert np.allclose(np.stack([vertex["nx"], vertex["ny"], vertex["nz"]], 1), mesh.vertex_normals)
