"""Scene form fields (passed through): ``crop``/``crop_box``/``roi``/``mode``/... in
``ReconstructCreate`` as comma-separated strings or number lists, typed 422 errors in the one
JSON shape naming the field, stored on the job (only those off their default), the same for
batches; ``mode=all`` artifacts with a slash in their name download through
``/jobs/{id}/artifacts/{name:path}`` and nothing outside the recorded names does.
"""

from __future__ import annotations

import io

import pytest
import trimesh
from pydantic import ValidationError

from models.io import write_cloud
from models.reconstruct import reconstruct as pipeline_reconstruct
from models.scene.options import scene_options_from
from service.schemas import BatchManifestItem, ReconstructCreate
from tests.service.conftest import assert_error
from tests.worker.test_runner_scene import two_spheres


def errors_of(values: dict) -> list[tuple[str, str]]:
    with pytest.raises(ValidationError) as info:
        ReconstructCreate.model_validate(values)
    return [(e["loc"][-1], e["type"]) for e in info.value.errors()]


def test_reconstruct_create_scene_fields_from_strings_are_stored_off_default():
    options = ReconstructCreate.model_validate(
        {
            "crop_box": "4.2, 1.0,1.1,1.5,0.8,1.2,30",
            "roi": "1,2,0.5,0.8",
            "mode": "all",
            "remove_floor": "true",
            "remove_walls": "1",
            "up": "0,0,1",
            "plane_threshold": "0.02",
            "gap": "0.05",
            "min_object_points": "50",
            "tiling": "on",
            "detail": "0.002",
            "tile_cells": "32",
            "min_object_size": "",  # a blank form field is the default
        }
    ).to_request()
    scene = {k: v for k, v in options.options.items() if k not in ReconstructCreate().to_request().options}
    assert scene == {
        "crop_box": [4.2, 1.0, 1.1, 1.5, 0.8, 1.2, 30.0],
        "roi": [1.0, 2.0, 0.5, 0.8],
        "mode": "all",
        "remove_floor": True,
        "remove_walls": True,
        "up": [0.0, 0.0, 1.0],
        "plane_threshold": 0.02,
        "gap": 0.05,
        "min_object_points": 50,
        "tiling": "on",
        "detail": 0.002,
        "tile_cells": 32,
    }
    mapped = scene_options_from(options.options)  # what the worker does with the row
    assert mapped["scene"].clean.remove_walls and mapped["tiling"].mode == "on"
    assert mapped["roi"].radius == 0.8 and mapped["crop"].half_size == (1.5, 0.8, 1.2)


def test_reconstruct_create_scene_fields_take_number_lists_and_default_to_nothing_stored():
    item = BatchManifestItem.model_validate({"upload_id": "u", "crop": [0, 0, 0, 1, 2, 3], "up": [0, 1, 0]})
    assert item.to_request().options["crop"] == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0]
    plain = ReconstructCreate.model_validate({"mode": "single", "tiling": "auto", "crop": ""}).to_request()
    assert not {"crop", "mode", "tiling", "remove_floor", "tile_cells"} & set(plain.options)


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ({"crop": "1,2,3"}, [("crop", "invalid_option")]),
        ({"crop": "0,0,0,a,1,1"}, [("crop", "invalid_option")]),
        ({"crop": "1,1,1,0,0,0"}, [("crop", "invalid_option")]),  # lo > hi
        ({"crop_box": "0,0,0,1,1,1,10,20"}, [("crop_box", "invalid_option")]),  # 8 numbers
        ({"crop_box": "0,0,0,1,0,1"}, [("crop_box", "invalid_option")]),  # zero half size
        ({"crop": "0,0,0,1,1,1", "crop_box": "0,0,0,1,1,1"}, [("crop_box", "invalid_option")]),
        ({"roi": "0,0,0,-1"}, [("roi", "invalid_option")]),
        ({"up": "0,0,0"}, [("up", "invalid_option")]),
        ({"remove_walls": "true"}, [("remove_walls", "invalid_option")]),  # needs remove_floor
        ({"tile_cells": "10"}, [("tile_cells", "invalid_option")]),
        ({"tile_cells": "4"}, [("tile_cells", "greater_than_equal")]),
        ({"mode": "every"}, [("mode", "enum")]),
        ({"tiling": "maybe"}, [("tiling", "enum")]),
        ({"detail": "-1"}, [("detail", "greater_than")]),
        ({"gap": "nan"}, [("gap", "finite_number")]),
        ({"max_range": "far"}, [("max_range", "float_parsing")]),
        ({"min_object_points": "0"}, [("min_object_points", "greater_than_equal")]),
        ({"remove_floor": "perhaps"}, [("remove_floor", "bool_parsing")]),
    ],
)
def test_reconstruct_create_bad_scene_field_is_a_typed_error_naming_it(values, expected):
    assert errors_of(values) == expected


@pytest.fixture
def cell_bytes(tmp_path):
    path = tmp_path / "cell.ply"
    write_cloud(two_spheres(), path, format="ply")
    return path.read_bytes()


@pytest.mark.anyio
async def test_reconstruct_bad_scene_field_is_422_in_the_error_shape(client, sender, cell_bytes):
    r = await client.post(
        "/reconstruct", files={"file": ("cell.ply", cell_bytes)}, data={"crop": "1,2", "mode": "all"}
    )
    err = assert_error(r, 422, "validation_error")
    assert [(e["loc"][-1], e["type"]) for e in err["details"]["errors"]] == [("crop", "invalid_option")]
    assert sender.sent == []


@pytest.mark.anyio
async def test_batches_take_the_scene_fields(client, cell_bytes):
    files = [("files", (f"c{i}.ply", cell_bytes)) for i in range(2)]
    r = await client.post("/batches", files=files, data={"mode": "largest", "roi": "0,0,0,1"})
    assert r.status_code == 202, r.text
    for job in r.json()["jobs"]:
        assert (job["options"]["mode"], job["options"]["roi"]) == ("largest", [0.0, 0.0, 0.0, 1.0])
    assert_error(await client.post("/batches", files=files, data={"tiling": "x"}), 422, "validation_error")


@pytest.mark.anyio
async def test_mode_all_object_artifacts_download_by_their_slash_names(client, sender, cell_bytes):
    r = await client.post(
        "/reconstruct",
        files={"file": ("cell.ply", cell_bytes)},
        data={"method": "implicit-hoppe", "resolution": "32", "mode": "all", "outputs": "glb,metrics"},
    )
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    sender.run(job_id, reconstruct=pipeline_reconstruct)
    listed = (await client.get(f"/jobs/{job_id}")).json()
    assert listed["status"] == "succeeded", listed["error"]
    url = listed["links"]["objects/01/mesh.glb"]
    assert url.endswith(f"/jobs/{job_id}/artifacts/objects/01/mesh.glb")
    got = await client.get(url)
    assert got.status_code == 200 and got.headers["content-type"] == "model/gltf-binary"
    assert "objects_01_mesh.glb" in got.headers["content-disposition"]
    mesh = trimesh.load(io.BytesIO(got.content), file_type="glb", force="mesh")
    assert mesh.is_watertight
    scene = await client.get(listed["links"]["scene.glb"])
    assert scene.status_code == 200
    # the guard: only recorded names; traversal and unknown names are 404 in the error shape
    for name in (
        "objects/%2E%2E/metrics.json",
        "%2E%2E/%2E%2E/jobs.sqlite3",
        "objects/07/mesh.glb",
        "..%2F..%2Fjobs.sqlite3",
        "objects/01/",
    ):
        assert_error(await client.get(f"/jobs/{job_id}/artifacts/{name}"), 404)
