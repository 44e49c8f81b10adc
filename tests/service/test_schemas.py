"""The export options of ``ReconstructCreate`` / ``JobRestart``: parsing of form values,
typed validation errors, and what is stored on the job.
"""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from service.schemas import DEFAULT_OUTPUTS, BatchManifestItem, JobRestart, ReconstructCreate


def error_locs(values: dict, model=ReconstructCreate) -> list[tuple]:
    with pytest.raises(ValidationError) as info:
        model.model_validate(values)
    return [e["loc"] for e in info.value.errors()]


def test_reconstruct_create_defaults_are_glb_ply_without_lod():
    options = ReconstructCreate().to_request().options
    assert options["outputs"] == list(DEFAULT_OUTPUTS) == ["glb", "ply", "metrics", "preview"]
    assert (options["faces"], options["lod"], options["smooth"], options["center"]) == (None, False, 0, False)


def test_reconstruct_create_form_strings_parse_to_typed_options():
    options = (
        ReconstructCreate.model_validate(
            {
                "outputs": ["glb,STL", "usdz", "glb"],
                "faces": "5000",
                "lod": "true",
                "smooth": "3",
                "center": "1",
            }
        )
        .to_request()
        .options
    )
    assert options["outputs"] == ["glb", "stl", "usdz"]  # comma lists and repeats, order kept, no duplicates
    assert (options["faces"], options["lod"], options["smooth"], options["center"]) == (5000, True, 3, True)


def test_reconstruct_create_blank_fields_mean_the_defaults():
    options = (
        ReconstructCreate.model_validate({"outputs": "", "faces": "", "lod": "", "smooth": " ", "center": ""})
        .to_request()
        .options
    )
    assert options["outputs"] == list(DEFAULT_OUTPUTS)
    assert (options["faces"], options["lod"], options["smooth"], options["center"]) == (None, False, 0, False)


@pytest.mark.parametrize(
    ("values", "loc"),
    [
        ({"outputs": "glb,fbx"}, ("outputs",)),
        ({"faces": "3"}, ("faces",)),
        ({"faces": "many"}, ("faces",)),
        ({"faces": "2.5"}, ("faces",)),
        ({"smooth": "-1"}, ("smooth",)),
        ({"smooth": "101"}, ("smooth",)),
        ({"lod": "perhaps"}, ("lod",)),
        ({"center": "2"}, ("center",)),
    ],
)
def test_reconstruct_create_bad_export_option_names_its_field(values, loc):
    assert error_locs(values) == [loc]


def test_batch_manifest_item_takes_the_same_export_options():
    item = BatchManifestItem.model_validate({"upload_id": "u1", "outputs": ["usd"], "lod": True, "faces": 64})
    assert item.to_request().options["outputs"] == ["usd"] and item.to_request().options["lod"] is True
    assert error_locs({"upload_id": "u1", "faces": 1}, BatchManifestItem) == [("faces",)]


def test_job_restart_changes_only_the_options_given_and_can_clear_faces():
    assert JobRestart.model_validate({"lod": True, "outputs": "glb,usdz"}).options() == {
        "lod": True,
        "outputs": ["glb", "usdz"],
    }
    assert JobRestart.model_validate({"faces": None}).options() == {"faces": None}
    assert JobRestart.model_validate({}).options() == {}
    assert error_locs({"outputs": ["step"]}, JobRestart) == [("outputs",)]


def test_reconstruct_create_stores_refine_only_when_asked():
    assert "refine" not in ReconstructCreate().to_request().options
    assert ReconstructCreate(refine="observed").to_request().options["refine"] == "observed"
    assert ReconstructCreate(refine="off").to_request().options["refine"] == "off"
    assert error_locs({"refine": "harder"}) == [("refine",)]


def test_job_restart_can_switch_refine_and_refuses_unknown_modes():
    assert JobRestart.model_validate({"refine": "observed"}).options() == {"refine": "observed"}
    assert error_locs({"refine": "harder"}, JobRestart) == [("refine",)]


def test_reconstruct_create_stores_anchor_only_when_not_auto_and_restart_can_switch_it():
    assert "anchor" not in ReconstructCreate().to_request().options
    assert ReconstructCreate(anchor="off").to_request().options["anchor"] == "off"
    assert error_locs({"anchor": "always"}) == [("anchor",)]
    assert JobRestart.model_validate({"anchor": "on"}).options() == {"anchor": "on"}
    assert error_locs({"anchor": "always"}, JobRestart) == [("anchor",)]


def test_reconstruct_create_stores_sight_lines_only_when_off_and_restart_can_switch_it():
    assert "sight_lines" not in ReconstructCreate().to_request().options
    assert ReconstructCreate(sight_lines="off").to_request().options["sight_lines"] == "off"
    assert error_locs({"sight_lines": "sometimes"}) == [("sight_lines",)]
    assert JobRestart.model_validate({"sight_lines": "off"}).options() == {"sight_lines": "off"}


def test_reconstruct_create_stores_views_only_when_given_and_bounds_them():
    assert "views" not in ReconstructCreate().to_request().options
    assert ReconstructCreate(views=4).to_request().options["views"] == 4
    assert error_locs({"views": 0}) == [("views",)]
    assert error_locs({"views": 17}) == [("views",)]
    assert JobRestart.model_validate({"views": 2}).options() == {"views": 2}
    # views has no default, so an explicit null on restart resets it to the method's own
    assert JobRestart.model_validate({"views": None}).options() == {"views": None}


@pytest.mark.parametrize(
    ("status", "offered", "withheld"),
    [("queued", "cancel", "restart"), ("running", "cancel", "restart"), ("succeeded", "restart", "cancel"),
     ("failed", "restart", "cancel"), ("cancelled", "restart", "cancel")],
)  # fmt: skip
def test_job_links_offer_only_the_actions_its_state_allows(status, offered, withheld):
    from types import SimpleNamespace

    from service.schemas import JobPublic

    now = 1_700_000_000.0
    job = SimpleNamespace(
        id="j1", status=status, stage="load", progress=0.0, method="poisson", options={}, meta={},
        batch_id=None, input_name="a.ply", input_format="ply", input_bytes=1, input_sha256="0" * 64,
        attempts=0, cancel_requested=False, error_code=None, error_message=None, error_details=None,
        estimate={}, timings={}, metrics={}, artifacts={}, callback_url=None, webhook_status=None,
        webhook_attempts=0, created_at=now, started_at=None, finished_at=None,
    )  # fmt: skip
    links = JobPublic.from_row(job, base="/v1").links
    assert links[offered] == f"/v1/jobs/j1/{offered}" and withheld not in links
