"""The ``c2r3d`` command line end to end on the shipped samples (see samples/README.md)."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from models.export.frame import UpFrame
from models.io import read_cloud, read_glb_metadata, read_mesh
from models.metrics import mesh_quality
from models.pipeline import DEFAULT_METHOD
from service.cli import _STEPS, EXIT_USER_ERROR, app, progress_bar

# every GLB/USD written under tmp_path passes the format validators (tests/conformance.py)
pytestmark = pytest.mark.usefixtures("conforming_outputs")

runner = CliRunner()


def _bbox(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(points, dtype=np.float64)
    return p.min(axis=0), p.max(axis=0)


def _one_line_error(result, code: str) -> None:
    assert result.exit_code == EXIT_USER_ERROR, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"c2r3d: error: [{code}]"), result.stderr
    assert "Traceback" not in result.output


@pytest.fixture(scope="module")
def part_run(samples_dir, tmp_path_factory):
    """T-LESS object 06 (4096 points with normals, millimetres) against its CAD model."""
    out = tmp_path_factory.mktemp("cli")
    args = [
        "reconstruct",
        str(samples_dir / "4096_obj_06.pcd"),
        "-o",
        str(out / "part.glb"),
        "--method",
        "poisson",
        "--units",
        "mm",
        "--reference",
        str(samples_dir / "obj_06.stl"),
        "--metrics",
        str(out / "metrics.json"),
        "--max-points",
        "4096",
        "--resolution",
        "128",
        "--ply",
    ]
    return runner.invoke(app, args), out


def test_reconstruct_sample_scan_writes_a_watertight_glb(part_run):
    result, out = part_run
    assert result.exit_code == 0, result.output
    assert "watertight" in result.stdout and "NOT" not in result.stdout
    glb = trimesh.load(out / "part.glb", force="mesh", process=False)
    # trimesh's own check, independent of the project's metrics
    assert glb.is_watertight and glb.volume > 0
    assert mesh_quality(read_mesh(out / "part.glb"))["watertight"]


def test_reconstruct_outputs_keep_the_scan_frame_glb_in_metres_ply_in_scan_units(part_run, samples_dir):
    """GlTF is metres by definition: the GLB is the scan (mm here) scaled exactly to metres, with the
    scan's unit recorded; the PLY keeps the scan's own units. Both keep the scan's frame.
    """
    _, out = part_run
    scan = read_cloud(samples_dir / "4096_obj_06.pcd", units="mm")
    lo, hi = _bbox(scan.points)
    diag = float(np.linalg.norm(hi - lo))  # ~97 mm
    for name, to_scan_units in (("part.glb", 1000.0), ("part.ply", 1.0)):
        mesh = read_mesh(out / name)
        mlo, mhi = _bbox(mesh.vertices * to_scan_units)
        np.testing.assert_allclose(mlo, lo, atol=0.02 * diag)
        np.testing.assert_allclose(mhi, hi, atol=0.02 * diag)
    glb_meta = read_glb_metadata(out / "part.glb")
    assert glb_meta["units"] == "m" and glb_meta["original_units"] == "mm" and glb_meta["frame"] == "scan"


def test_reconstruct_writes_the_metrics_json_with_reference_metrics(part_run):
    _, out = part_run
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["method"] == "poisson" and metrics["units"] == "mm"
    assert metrics["mesh"]["watertight"] is True
    assert metrics["input_fidelity"]["taus"]["1cm"] == pytest.approx(10.0)
    # Occupancy-Networks convention (unit cube of the CAD model); Poisson on 4096 samples
    assert metrics["reference"]["chamfer_l1"] < 0.02 and metrics["reference"]["iou"] > 0.85
    assert metrics["reference_metric"]["fscore@1cm"] > 0.95
    assert set(metrics["timings"]) >= {"clean", "normalise", "reconstruct", "metrics", "total"}
    # names, never this machine's paths
    assert metrics["outputs"] == ["part.glb", "part.ply"] and metrics["source"]["name"] == "4096_obj_06.pcd"
    assert str(out) not in (out / "metrics.json").read_text()


def test_reconstruct_real_quickstart_scan_gives_a_watertight_glb_in_the_scan_frame(samples_dir, tmp_path):
    """The README's quickstart: a real one-view Kinect scan (metres), the default method."""
    glb, report = tmp_path / "milk.glb", tmp_path / "milk.json"
    args = ["reconstruct", str(samples_dir / "milk.pcd"), "-o", str(glb), "--metrics", str(report)]
    result = runner.invoke(app, [*args, "--max-points", "3000", "--resolution", "64"])
    assert result.exit_code == 0, result.output
    metrics = json.loads(report.read_text())
    mesh = trimesh.load(glb, force="mesh", process=False)
    # trimesh's own check, independent of the project's metrics, and the JSON agrees with it
    assert mesh.is_watertight and mesh.volume > 0
    assert metrics["mesh"]["watertight"] is True and metrics["method"] == DEFAULT_METHOD == "grid-prior"
    lo, hi = _bbox(read_cloud(samples_dir / "milk.pcd").points)
    margin = 0.1 * float(np.linalg.norm(hi - lo))
    # the sensor frame (metres) is kept under the root that stands the Kinect's -Y on glTF's +Y:
    # undone, the mesh covers the scan and does not balloon past it
    # (one view: the closed surface may bulge a little where the scanner saw nothing)
    assert metrics["up"]["source"] == "camera" and metrics["up"]["up"] == [0.0, -1.0, 0.0]
    scan_frame = UpFrame.from_dict(trimesh.load(glb).metadata["up"]).points_to_scan_frame(mesh.vertices)
    got_lo, got_hi = _bbox(scan_frame)
    assert (np.abs(got_lo - lo) <= margin).all() and (np.abs(got_hi - hi) <= margin).all()
    assert metrics["units"] == "m" and metrics["used_points"] == 3000
    assert metrics["input_fidelity"]["share_within@1cm"] > 0.99


def test_reconstruct_truncated_file_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\n"
                    b"property float y\nproperty float z\nend_header\n" + b"\x00" * 100)  # fmt: skip
    _one_line_error(
        runner.invoke(app, ["reconstruct", str(bad), "-o", str(tmp_path / "o.glb")]), "truncated_file"
    )
    assert not (tmp_path / "o.glb").exists()


def test_reconstruct_unsupported_and_missing_files_exit_2(tmp_path):
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 4)
    out = str(tmp_path / "o.glb")
    _one_line_error(runner.invoke(app, ["reconstruct", str(junk), "-o", out]), "unsupported_format")
    _one_line_error(
        runner.invoke(app, ["reconstruct", str(tmp_path / "none.ply"), "-o", out]), "unreadable_file"
    )


def test_reconstruct_flat_scan_and_bad_options_exit_2(tmp_path):
    plane = tmp_path / "plane.xyz"
    rng = np.random.default_rng(0)
    np.savetxt(plane, np.c_[rng.uniform(size=(200, 2)), np.zeros(200)])
    out = str(tmp_path / "o.glb")
    _one_line_error(runner.invoke(app, ["reconstruct", str(plane), "-o", out]), "coplanar_points")
    cube = tmp_path / "cube.xyz"
    np.savetxt(cube, rng.uniform(size=(200, 3)))
    _one_line_error(
        runner.invoke(app, ["reconstruct", str(cube), "-o", out, "--method", "nope"]), "unknown_component"
    )
    _one_line_error(
        runner.invoke(app, ["reconstruct", str(cube), "-o", out, "--resolution", "2"]), "invalid_option"
    )
    _one_line_error(
        runner.invoke(app, ["reconstruct", str(cube), "-o", out, "--units", "parsec"]), "invalid_option"
    )
    _one_line_error(
        runner.invoke(app, ["reconstruct", str(cube), "-o", out, "--refine", "harder"]), "invalid_option"
    )
    _one_line_error(
        runner.invoke(app, ["reconstruct", str(cube), "-o", out, "--views", "0"]), "invalid_option"
    )
    _one_line_error(
        runner.invoke(app, ["reconstruct", str(cube), "-o", out, "--anchor", "always"]), "invalid_option"
    )


def test_info_prints_format_points_bbox_and_units(samples_dir):
    result = runner.invoke(app, ["info", str(samples_dir / "milk.pcd")])
    assert result.exit_code == 0, result.output
    assert "pcd" in result.stdout and "13704" in result.stdout and "units    m" in result.stdout
    data = json.loads(runner.invoke(app, ["info", str(samples_dir / "milk.pcd"), "--json"]).stdout)
    assert data["format"] == "pcd" and data["points"] == 13704 and data["units"] == "m"
    assert data["bbox_min"][2] == pytest.approx(0.714, abs=1e-3) and data["scans"] == 1


def test_info_bad_file_exits_2(tmp_path):
    empty = tmp_path / "empty.las"
    empty.write_bytes(b"")
    _one_line_error(runner.invoke(app, ["info", str(empty)]), "no_points")


def test_evaluate_a_mesh_against_itself_scores_perfectly(samples_dir, tmp_path):
    stl = str(samples_dir / "obj_06.stl")
    result = runner.invoke(
        app, ["evaluate", stl, stl, "--samples", "5000", "--out", str(tmp_path / "e.json")]
    )
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "e.json").read_text())
    assert data["compare"]["chamfer_l1"] == 0.0 and data["compare"]["fscore@0.01"] == 1.0
    assert data["quality"]["watertight"] and data["reference_quality"] == data["quality"]
    # file names only: no absolute machine paths in what a user shares
    assert data["prediction"] == data["reference"] == "obj_06.stl"


def test_evaluate_a_point_cloud_as_prediction_exits_2(samples_dir):
    result = runner.invoke(app, ["evaluate", str(samples_dir / "milk.pcd"), str(samples_dir / "obj_06.stl")])
    _one_line_error(result, "unsupported_format")


def test_methods_lists_the_baselines_and_marks_the_default():
    result = runner.invoke(app, ["methods"])
    assert result.exit_code == 0
    lines = {line.split()[0]: line for line in result.stdout.splitlines()}
    assert {"poisson", "ball-pivoting", "alpha"} <= set(lines)
    assert "default" in lines["grid-prior"] and "default" not in lines["implicit-hoppe"]


def test_progress_bar_accepts_every_step_and_method_substages():
    with progress_bar(True) as update:
        for step in _STEPS:
            update(step, 0.0)
            update(step, 1.0)
        update("poisson", 0.5)  # a method's own sub-stage counts as "reconstruct"


def test_console_entry_point_exits_2_without_a_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "service.cli",
            "reconstruct",
            str(tmp_path / "none.e57"),
            "-o",
            str(tmp_path / "o.glb"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == EXIT_USER_ERROR
    assert (
        proc.stderr.strip().startswith("c2r3d: error: [unreadable_file]") and "Traceback" not in proc.stderr
    )


def test_reconstruct_names_the_flags_the_method_does_not_take_and_records_them(samples_dir, tmp_path):
    report = tmp_path / "m.json"
    args = [
        "reconstruct",
        str(samples_dir / "milk.pcd"),
        "-o",
        str(tmp_path / "o.ply"),
        "--metrics",
        str(report),
    ]
    result = runner.invoke(app, [*args, "--method", "alpha", "--views", "3", "--resolution", "64"])
    assert result.exit_code == 0, result.output
    assert "method alpha does not take --resolution, --views; ignored" in result.output
    metrics = json.loads(report.read_text())
    assert metrics["ignored_options"] == ["resolution", "views"] and metrics["method_options"] == {}


def test_evaluate_a_metre_glb_against_a_millimetre_stl_needs_the_reference_units(part_run, samples_dir):
    """The GLB records metres (glTF), an STL records nothing: unsaid, the boxes are 1000x apart and
    the comparison is refused instead of scoring a right mesh at zero.
    """
    _, out = part_run
    stl = str(samples_dir / "obj_06.stl")
    refused = runner.invoke(app, ["evaluate", str(out / "part.glb"), stl, "--samples", "5000"])
    _one_line_error(refused, "scale_mismatch")
    assert "--reference-units" in refused.output
    scores = {}
    for name in ("part.glb", "part.ply"):
        target = out / f"{name}.json"
        args = [
            "evaluate",
            str(out / name),
            stl,
            "--reference-units",
            "mm",
            "-o",
            str(target),
        ]  # evaluate's default sampling, the run's own: F-score depends on the sampling density
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        scores[name] = json.loads(target.read_text())
    glb, ply = scores["part.glb"], scores["part.ply"]
    assert glb["units"]["units"] == "m" and ply["units"]["units"] == "mm"
    # the scores the reconstruction itself measured against the same CAD model
    at_run = json.loads((out / "metrics.json").read_text())["reference"]
    assert glb["compare"]["iou"] > 0.85
    assert glb["compare"]["fscore@0.01"] == pytest.approx(at_run["fscore@0.01"], abs=0.05)
    # unit-cube metrics do not depend on the unit the two were brought into
    assert glb["compare"]["fscore@0.01"] == pytest.approx(ply["compare"]["fscore@0.01"], abs=0.02)
    assert glb["compare"]["iou"] == pytest.approx(ply["compare"]["iou"], abs=0.02)
    assert glb["reference_solidity"]["volume_ratio"] == pytest.approx(1.0, abs=0.15)


def test_info_prints_the_up_direction_a_job_would_use_and_its_source(samples_dir):
    data = json.loads(runner.invoke(app, ["info", str(samples_dir / "milk.pcd"), "--json"]).stdout)
    assert data["up"]["axis"] == "-y" and data["up"]["source"] == "camera"
    text = runner.invoke(app, ["info", str(samples_dir / "data.xyz")]).stdout
    assert "up       +z (default: nothing says which way is up" in text


def test_the_summary_line_gives_the_faces_written_and_the_reference_scores(samples_dir, tmp_path):
    args = [
        "reconstruct",
        str(samples_dir / "4096_obj_06.pcd"),
        "-o",
        str(tmp_path / "part.glb"),
        "--units",
        "mm",
        "--method",
        "poisson",
        "--faces",
        "2000",
        "--reference",
        str(samples_dir / "obj_06.stl"),
        "--metrics",
        str(tmp_path / "m.json"),
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    written = trimesh.load(tmp_path / "part.glb", force="mesh", process=False)
    assert f"{len(written.faces)} faces" in result.stdout and len(written.faces) <= 2000
    assert "vs reference: IoU 0." in result.stdout and "F@1% " in result.stdout
    summary = json.loads((tmp_path / "m.json").read_text())["summary"]
    assert summary["reference"]["iou"] > 0.8 and summary["watertight"] is True


def test_the_default_method_reconstructs_the_shipped_aerial_samples(samples_dir, tmp_path):
    """An aerial tile has no inside to close: the default (a part prior) hands it to a field that
    follows an open surface, and says so.
    """
    for name in ("simple.las", "1.2-with-color.ptx"):
        report = tmp_path / f"{name}.json"
        args = [
            "reconstruct",
            str(samples_dir / name),
            "-o",
            str(tmp_path / f"{name}.glb"),
            "--metrics",
            str(report),
        ]
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        metrics = json.loads(report.read_text())
        assert metrics["method_choice"]["requested"] == DEFAULT_METHOD
        assert metrics["method_choice"]["used"] == metrics["method"] == "implicit-hoppe"
        assert "open 2.5-D surface" in metrics["method_choice"]["reason"]
        assert "method_chosen" in {w["code"] for w in metrics["summary"]["warnings"]}
        assert metrics["mesh"]["watertight"]


def test_version_prints_the_installed_version():
    from models.versions import c2r3d_version

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout.strip() == f"c2r3d {c2r3d_version()}"
