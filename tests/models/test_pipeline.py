import json
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from models import pipeline
from models.errors import InvalidInput, ReconstructionFailed, UnknownComponent
from models.methods import MethodResult, MethodSpec
from models.pipeline import (
    DEFAULT_METHOD,
    STAGES,
    ReconstructOptions,
    available_methods,
    estimate_oriented_normals,
    get_method,
)
from models.reconstruct import reconstruct
from models.registry import METHODS
from models.structures import Mesh, PointCloud

#: a georeferenced origin far from zero: float32 would lose ~0.5 m here, float64 keeps it exact
OFFSET = np.array([500_000.0, 4_000_000.0, 100.0])
FAST = {"resolution": 64, "metric_points": 5_000}


@pytest.fixture(scope="module")
def part_mm() -> trimesh.Trimesh:
    """Sphere of radius 50 mm centred at (1000, 2000, 30) mm in the scan's local frame"""
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=50.0)
    mesh.apply_translation([1000.0, 2000.0, 30.0])
    return mesh


@pytest.fixture(scope="module")
def scan_mm(part_mm) -> PointCloud:
    points, _ = trimesh.sample.sample_surface(part_mm, 6_000, seed=0)
    return PointCloud(points=points.astype(np.float32), units="mm", offset=OFFSET.copy())


@pytest.fixture(scope="module")
def result(scan_mm, part_mm):
    reference = Mesh(vertices=part_mm.vertices + OFFSET, faces=part_mm.faces.astype(np.int64), units="mm")
    # 20k metric samples put the unit-cube CD-L1 floor of sampling alone near 0.006
    return reconstruct(
        scan_mm,
        ReconstructOptions(method="poisson", reference=reference, resolution=64, metric_points=20_000),
    )


def test_reconstruct_mesh_is_in_the_scan_units_and_true_frame(result, scan_mm):
    mesh = result.mesh
    assert mesh.units == "mm" and mesh.vertices.dtype == np.float64
    true_points = scan_mm.points.astype(np.float64) + OFFSET
    np.testing.assert_allclose(mesh.vertices.min(axis=0), true_points.min(axis=0), atol=1.5)
    np.testing.assert_allclose(mesh.vertices.max(axis=0), true_points.max(axis=0), atol=1.5)
    # the georeferenced centre survives to well under a micrometre of float64 round-off
    centre = 0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0))
    np.testing.assert_allclose(centre - OFFSET, [1000.0, 2000.0, 30.0], atol=1.0)


def test_reconstruct_poisson_sphere_is_watertight_and_matches_the_reference(result):
    m = result.metrics
    assert m["method"] == "poisson" and m["mesh"]["watertight"] and m["mesh"]["components"] == 1
    assert m["mesh"]["volume"] == pytest.approx(4 / 3 * np.pi * 50.0**3, rel=0.03)
    assert m["reference"]["normalise"] == "unit_cube"
    assert m["reference"]["chamfer_l1"] < 0.009 and m["reference"]["iou"] > 0.95
    # metric comparison in millimetres: every sample within 1 cm of the reference sphere
    assert m["reference_metric"]["fscore@1cm"] == pytest.approx(1.0)
    assert m["reference_metric"]["units"] == "mm"


def test_reconstruct_input_fidelity_uses_taus_in_the_scan_units(result, scan_mm):
    fidelity = result.metrics["input_fidelity"]
    diag = float(np.linalg.norm(np.ptp(scan_mm.points.astype(np.float64), axis=0)))
    assert fidelity["taus"]["1%diag"] == pytest.approx(0.01 * diag, rel=1e-3)
    assert fidelity["taus"]["1cm"] == pytest.approx(10.0)  # 1 cm in millimetres
    assert fidelity["mean"] < 0.5  # mm: Poisson at depth 6 sits within half a millimetre of the scan
    assert fidelity["share_within@1%diag"] > 0.95


def test_reconstruct_metrics_are_json_serialisable(result):
    text = json.dumps(result.metrics)
    assert json.loads(text)["mesh"]["watertight"] is True


def test_reconstruct_reports_every_stage_in_order_and_times_it(scan_mm):
    seen = []
    out = reconstruct(scan_mm, ReconstructOptions(**FAST), lambda stage, f: seen.append((stage, f)))
    stages = [s for i, (s, _) in enumerate(seen) if i == 0 or seen[i - 1][0] != s]
    assert stages == list(STAGES)
    for stage in STAGES:
        fractions = [f for s, f in seen if s == stage]
        assert fractions[0] == 0.0 and fractions[-1] == 1.0 and fractions == sorted(fractions)
    assert set(out.timings) == {*STAGES, "total"}
    assert out.timings["total"] >= sum(out.timings[s] for s in STAGES) - 1e-6
    assert out.metrics["timings"] == out.timings


def test_reconstruct_estimates_normals_only_when_the_method_needs_them(scan_mm):
    assert reconstruct(scan_mm, ReconstructOptions(method="alpha", **FAST)).metrics["normals"] == "not needed"
    hoppe = ReconstructOptions(method="implicit-hoppe", **FAST)  # needs normals, and is fast
    assert reconstruct(scan_mm, hoppe).metrics["normals"] == "estimated, outward"
    centred = scan_mm.points - scan_mm.points.mean(axis=0)
    with_normals = replace(scan_mm, normals=centred / np.linalg.norm(centred, axis=1, keepdims=True))
    assert reconstruct(with_normals, hoppe).metrics["normals"] == "from scan"


def test_reconstruct_unknown_units_get_only_relative_taus(scan_mm):
    cloud = replace(scan_mm, units="unknown", offset=np.zeros(3))
    out = reconstruct(cloud, ReconstructOptions(method="alpha", **FAST))
    assert set(out.metrics["input_fidelity"]["taus"]) == {"0.5%diag", "1%diag", "2%diag"}


def test_reconstruct_max_points_subsamples_deterministically(scan_mm):
    a = reconstruct(scan_mm, ReconstructOptions(method="ball-pivoting", max_points=2_000, **FAST))
    b = reconstruct(scan_mm, ReconstructOptions(method="ball-pivoting", max_points=2_000, **FAST))
    assert a.metrics["input_points"] == 6_000 and a.metrics["used_points"] == 2_000
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)


@pytest.mark.parametrize(
    ("points", "code"),
    [
        (np.full((100, 3), np.nan, np.float32), "all_non_finite"),
        (np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32), "too_few_points"),
        (
            np.c_[np.random.default_rng(0).normal(size=(200, 2)), np.zeros(200)].astype(np.float32),
            "coplanar_points",
        ),
        (np.ones((100, 3), np.float32), "degenerate_points"),
    ],
)
def test_reconstruct_unusable_input_raises_invalid_input_with_its_code(points, code):
    with pytest.raises(InvalidInput) as info:
        reconstruct(PointCloud(points=points), ReconstructOptions(**FAST))
    assert info.value.code == code


@pytest.mark.parametrize(
    "bad",
    [
        {"resolution": 4},
        {"resolution": 4096},
        {"completion": "maybe"},
        {"max_points": 3},
        {"orient": "in"},
        {"refine": "harder"},
    ],
)
def test_reconstruct_options_reject_bad_values(bad):
    with pytest.raises(InvalidInput) as info:
        ReconstructOptions(**bad)
    assert info.value.code == "invalid_option"


def test_reconstruct_refine_observed_pulls_a_mesh_that_is_off_onto_the_scan_and_keeps_it_closed(
    monkeypatch, scan_mm, part_mm
):
    # a method whose surface is 2 % inside the truth, as a briefly trained network's can be; it
    # needs no normals, so the refine stage estimates the scan's own
    def shrunken_hull(cloud, params, progress):
        centre = np.asarray(cloud.points, np.float64).mean(axis=0)
        radius = 0.98 * float(np.linalg.norm(cloud.points - centre, axis=1).mean())
        sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
        return MethodResult(Mesh(np.asarray(sphere.vertices) + centre, np.asarray(sphere.faces, np.int64)))

    monkeypatch.setitem(
        METHODS, "shrunken", MethodSpec(name="shrunken", run=shrunken_hull, description="2 % inside")
    )
    options = ReconstructOptions(method="shrunken", **FAST)
    plain = reconstruct(scan_mm, options)  # refine=auto: off for a classical method
    refined = reconstruct(scan_mm, replace(options, refine="observed"))
    assert plain.metrics["refine"] == {"mode": "off", "requested": "auto"}
    report = refined.metrics["refine"]
    assert report["mode"] == "observed" and report["normals"].startswith("estimated")
    assert report["moved_share"] > 0.9
    # the surface was 1 mm inside (2 % of 50 mm): the move is reported in the scan's millimetres
    assert report["length_units"] == "mm" and 0.5 < report["mean_move"] < 1.5
    assert refined.metrics["mesh"]["watertight"] and len(refined.mesh.faces) == len(plain.mesh.faces)
    centre = np.asarray(part_mm.vertices).mean(axis=0) + OFFSET

    def off_sphere(mesh: Mesh) -> float:  # mean distance of the vertices to the true surface, mm
        return float(np.abs(np.linalg.norm(mesh.vertices - centre, axis=1) - 50.0).mean())

    assert off_sphere(plain.mesh) > 0.9  # 2 % of 50 mm
    # what is left is mostly the bias of flat fits to this curvature (~0.1-0.2 mm)
    assert off_sphere(refined.mesh) < 0.25 * off_sphere(plain.mesh)


def test_refine_measures_the_provenance_again_on_the_moved_vertices(monkeypatch, scan_mm):
    from models.completion.provenance import annotate

    def annotated_shrunken_hull(cloud, params, progress):
        centre = np.asarray(cloud.points, np.float64).mean(axis=0)
        radius = 0.96 * float(np.linalg.norm(cloud.points - centre, axis=1).mean())
        sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
        mesh = Mesh(np.asarray(sphere.vertices) + centre, np.asarray(sphere.faces, np.int64))
        scale = float(cloud.meta.get("normalisation", {}).get("scale", 1.0))
        return MethodResult(annotate(mesh, cloud.points, scale=scale))

    monkeypatch.setitem(
        METHODS,
        "annotated",
        MethodSpec(name="annotated", run=annotated_shrunken_hull, description="4 % inside, with provenance"),
    )
    options = ReconstructOptions(method="annotated", **FAST)
    plain = reconstruct(scan_mm, options)
    refined = reconstruct(scan_mm, replace(options, refine="observed"))
    before = plain.mesh.vertex_attributes["distance_to_scan"]
    after = refined.mesh.vertex_attributes["distance_to_scan"]
    assert len(after) == len(refined.mesh.vertices)
    assert np.median(after) < 0.5 * np.median(before)  # snapped onto the scan: measured so
    points = np.asarray(scan_mm.points, np.float64) + np.asarray(scan_mm.offset)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(points).query(refined.mesh.vertices)
    np.testing.assert_allclose(np.median(after), np.median(d), rtol=0.1)


def test_reconstruct_method_failure_surfaces_as_reconstruction_failed(monkeypatch, scan_mm):
    def fail(cloud, params, progress):
        raise ReconstructionFailed("nothing usable")

    monkeypatch.setitem(METHODS, "broken", MethodSpec(name="broken", run=fail, description="always fails"))
    with pytest.raises(ReconstructionFailed):
        reconstruct(scan_mm, ReconstructOptions(method="broken", **FAST))


def test_get_method_unknown_name_lists_the_valid_ones():
    with pytest.raises(UnknownComponent) as info:
        get_method("marching-squares")
    assert {"poisson", "ball-pivoting", "alpha"} <= set(info.value.details["valid"])


def test_available_methods_start_with_the_baselines_and_default_to_the_grid_prior():
    names = [m.name for m in available_methods()]
    assert names[:4] == ["poisson", "poisson-hull", "ball-pivoting", "alpha"]
    assert DEFAULT_METHOD == "grid-prior" == ReconstructOptions().method and DEFAULT_METHOD in names
    spec = get_method(DEFAULT_METHOD)
    assert spec.learned and spec.needs_normals and spec.uses_sight_lines and "c2r3d" in names
    assert get_method("poisson") is METHODS["poisson"]


def test_methods_whose_packages_are_missing_are_listed_as_unavailable_and_say_why(monkeypatch):
    import importlib.util

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "torch" else real_find_spec(name, *a)
    )
    missing = pipeline.unavailable_methods()
    learned = [m.name for m in available_methods() if m.learned]
    assert [m["method"] for m in missing] == learned and "grid-prior" in learned
    assert all(m["reason"] == "torch is not installed" for m in missing)
    # every method stays listed: a worker elsewhere may have what this process lacks
    assert len(available_methods()) == len(METHODS)


def test_a_method_whose_module_cannot_be_imported_is_method_unavailable(monkeypatch):
    from models.errors import MethodUnavailable
    from models.methods import LazyCallable

    spec = MethodSpec(name="gone", run=LazyCallable("models.no_such_module:run"), description="t")
    monkeypatch.setitem(METHODS, "gone", spec)
    cloud = PointCloud(points=np.random.default_rng(0).normal(size=(200, 3)).astype(np.float32))
    with pytest.raises(MethodUnavailable) as err:
        reconstruct(cloud, ReconstructOptions(method="gone"))
    assert err.value.code == "method_unavailable" and "models.no_such_module" in err.value.message


def test_listing_and_checking_methods_imports_neither_torch_nor_open3d():
    import subprocess
    import sys

    code = (
        "import sys; from models.pipeline import available_methods, get_method, unavailable_methods; "
        "[get_method(m.name) for m in available_methods()]; unavailable_methods(); "
        "get_method('grid-prior').ready(); print(sorted({'torch', 'open3d'} & set(sys.modules)))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]", done.stdout + done.stderr


def test_every_method_module_loads_here():
    assert pipeline.unavailable_methods() == []


@pytest.fixture(scope="module")
def unit_sphere_cloud() -> PointCloud:
    points, _ = trimesh.sample.sample_surface(trimesh.creation.icosphere(subdivisions=4), 4_000, seed=1)
    return PointCloud(points=points.astype(np.float32))


def _outward_share(cloud: PointCloud) -> float:
    return float((np.einsum("ij,ij->i", cloud.normals, cloud.points) > 0).mean())


def test_estimate_oriented_normals_ignores_a_placeholder_pose_at_the_part_centre(unit_sphere_cloud):
    # what a PCD with the default VIEWPOINT 0 0 0 says about a part centred on the origin
    posed = replace(unit_sphere_cloud, scanner_positions=np.zeros((1, 3), np.float32))
    oriented, note = estimate_oriented_normals(posed)
    assert _outward_share(oriented) > 0.99 and "ignored" in note
    forced, note = estimate_oriented_normals(posed, orient="scanner")
    assert _outward_share(forced) < 0.01 and note == "estimated, towards the scanners"


def test_estimate_oriented_normals_keeps_a_genuine_exterior_pose(unit_sphere_cloud):
    cap = unit_sphere_cloud.select(unit_sphere_cloud.points[:, 2] > 0.2)
    posed = replace(cap, scanner_positions=np.float32([[0.0, 0.0, 5.0]]))
    oriented, note = estimate_oriented_normals(posed)
    assert note == "estimated, towards the scanners" and _outward_share(oriented) > 0.99


def test_estimate_oriented_normals_scanner_mode_without_poses_is_invalid(unit_sphere_cloud):
    with pytest.raises(InvalidInput) as info:
        estimate_oriented_normals(unit_sphere_cloud, orient="scanner")
    assert info.value.code == "invalid_option"


def test_reconstruct_placeholder_pose_still_gives_an_outward_mesh_with_the_default_method(scan_mm):
    centre = 0.5 * (scan_mm.points.min(axis=0) + scan_mm.points.max(axis=0))
    posed = replace(scan_mm, scanner_positions=centre[None].astype(np.float32))
    out = reconstruct(posed, ReconstructOptions(**FAST))
    assert out.metrics["mesh"]["watertight"] and out.metrics["mesh"]["volume"] > 0


@pytest.mark.parametrize("views", [0, 17, True, 2.5])
def test_reconstruct_options_refuse_views_outside_one_to_sixteen(views):
    with pytest.raises(InvalidInput, match="views"):
        ReconstructOptions(views=views)


def test_refine_auto_refines_learned_methods_only(monkeypatch, scan_mm):
    calls = []

    def counting_refine(mesh, unit, options):
        calls.append(options.method)
        return mesh, {"mode": "observed"}

    monkeypatch.setattr(pipeline, "refine_observed", counting_refine)

    def hull(cloud, params, progress):
        return MethodResult(
            Mesh.from_trimesh(trimesh.convex.convex_hull(np.asarray(cloud.points, np.float64)))
        )

    monkeypatch.setitem(
        METHODS, "learned-hull", MethodSpec(name="learned-hull", run=hull, description="t", learned=True)
    )
    monkeypatch.setitem(METHODS, "plain-hull", MethodSpec(name="plain-hull", run=hull, description="t"))
    learned = reconstruct(scan_mm, ReconstructOptions(method="learned-hull", **FAST))
    classical = reconstruct(scan_mm, ReconstructOptions(method="plain-hull", **FAST))
    forced_off = reconstruct(scan_mm, ReconstructOptions(method="learned-hull", refine="off", **FAST))
    assert calls == ["learned-hull"]
    assert learned.metrics["refine"] == {"mode": "observed", "requested": "auto"}
    assert classical.metrics["refine"]["mode"] == "off" and forced_off.metrics["refine"]["mode"] == "off"


def test_subsample_keeps_a_seeded_ordered_subset_and_small_clouds_whole():
    from models.pipeline import subsample

    cloud = PointCloud(np.random.default_rng(0).normal(size=(500, 3)).astype(np.float32))
    small = subsample(cloud, ReconstructOptions(max_points=1000))
    assert small is cloud
    a = subsample(cloud, ReconstructOptions(max_points=100, seed=3))
    b = subsample(cloud, ReconstructOptions(max_points=100, seed=3))
    assert len(a) == 100 and np.array_equal(a.points, b.points)
    rows = [int(np.flatnonzero((cloud.points == p).all(axis=1))[0]) for p in a.points]
    assert rows == sorted(rows)  # the original order is kept
    assert not np.array_equal(subsample(cloud, ReconstructOptions(max_points=100, seed=4)).points, a.points)


@pytest.mark.parametrize("method", ["poisson", "implicit-hoppe"])
def test_every_method_marks_each_vertex_observed_or_inferred_in_scan_units(method, scan_mm):
    result = reconstruct(scan_mm, ReconstructOptions(method=method, **FAST))
    attributes = result.mesh.vertex_attributes
    assert set(attributes) >= {"distance_to_scan", "observed"}
    assert len(attributes["observed"]) == len(result.mesh.vertices)
    # a complete sphere scan: the surface is observed nearly everywhere, within a millimetre or so
    assert result.metrics["provenance"]["observed_surface_share"] > 0.9
    assert np.median(attributes["distance_to_scan"]) < 2.0


def test_estimate_oriented_normals_ignores_a_placeholder_pose_below_the_part(samples_dir):
    from models.io import read_cloud

    # libE57's bunny: an identity pose just below the bunny, outside its bounding box; trusting it
    # turns the normals of the bunny's top towards its base
    bunny = read_cloud(samples_dir / "bunnyInt32.e57")
    _, note = estimate_oriented_normals(bunny)
    assert note.startswith("estimated, outward") and "behind nearer ones" in note


def test_the_summary_gathers_every_warning_a_user_should_read():
    from models.pipeline import SOLID_METHOD, metrics_summary

    thin = {"code": "thin_shell", "message": "the mesh is a thin shell"}
    metrics = {
        "method": "implicit-hoppe",
        "method_choice": {
            "requested": "grid-prior",
            "used": "implicit-hoppe",
            "reason": "an open 2.5-D surface",
        },
        "units": "m",
        "mesh": {"watertight": True, "genus": 0},
        "solidity": {"volume": 1.0, "shell_thickness_relative": 0.01, "warnings": [thin]},
        "up": {"up": [0.0, 0.0, 1.0], "up_axis": "+z", "source": "default"},
    }
    summary = metrics_summary(metrics)
    codes = [w["code"] for w in summary["warnings"]]
    assert codes == ["thin_shell", "up_assumed", "method_chosen"]
    assert SOLID_METHOD in summary["warnings"][0]["message"]
    assert thin["message"] == "the mesh is a thin shell"  # the solidity block itself is left as it is
    assert summary["up"] == "+z" and summary["up_source"] == "default" and "reference" not in summary
