from dataclasses import replace

import numpy as np
import pytest

from models.errors import InvalidInput, UnknownComponent
from models.metrics import compare_meshes
from models.postprocess import DECIMATORS, DecimateConfig, Decimator, check_holes, decimate
from tests.models.postprocess.shapes import cad_plate, chamfer_noise_floor, mc_bracket, sample_meshes

#: allowed Chamfer-L1 excess of a 10 % decimation over the sampling noise floor, as a share of
#: the part's longest side (0.2 %: 0.16 mm on an 80 mm part); fast-simplification's rejected,
#: pinched result on the CAD plate (7 % of the volume lost) is 0.0027 above the floor
CHAMFER_EXCESS = 0.002


def _shapes():
    cases = {"mc_bracket": mc_bracket, "cad_plate": lambda: cad_plate(refine=6)}
    for name, mesh in sample_meshes().items():
        cases[f"sample:{name}"] = lambda mesh=mesh: mesh
    return cases


SHAPES = _shapes()


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_decimate_to_10_percent_keeps_watertight_and_close(name):
    full = SHAPES[name]()
    assert check_holes(full).watertight
    target = len(full.faces) // 10
    out, report = decimate(full, target)
    assert report.reached_target and len(out.faces) <= target * 1.1
    assert report.watertight_out and check_holes(out).watertight
    assert report.volume_change < 0.01
    chamfer = compare_meshes(out, full, n_samples=30_000, iou_points=0)["chamfer_l1"]
    floor = chamfer_noise_floor(full)
    assert chamfer < floor + CHAMFER_EXCESS, (chamfer, floor)


def _holey(vertices, faces, target):
    # a broken backend: decimates properly, then punches a hole by dropping a face
    v, f = DECIMATORS["fast-simplification"].run(vertices, faces, target)
    return v, f[1:]


def test_decimate_rejects_a_candidate_with_holes_and_falls_back(monkeypatch):
    monkeypatch.setitem(DECIMATORS, "holey", Decimator(_holey, "test"))
    full = mc_bracket(64)
    config = DecimateConfig(backends=("holey", "fast-simplification"), repair=False)
    out, report = decimate(full, len(full.faces) // 10, config)
    assert report.backend == "fast-simplification"
    assert report.attempts[0].startswith("holey@") and "rejected" in report.attempts[0]
    assert check_holes(out).watertight


def test_decimate_repairs_a_simple_hole(monkeypatch):
    monkeypatch.setitem(DECIMATORS, "holey", Decimator(_holey, "test"))
    full = mc_bracket(64)
    out, report = decimate(full, len(full.faces) // 10, DecimateConfig(backends=("holey",), repair=True))
    assert report.backend == "holey" and report.repaired
    assert check_holes(out).watertight


def test_decimate_keeps_the_input_when_no_candidate_is_watertight(monkeypatch):
    def pinch(vertices, faces, target):
        v, f = DECIMATORS["fast-simplification"].run(vertices, faces, target)
        return v, np.concatenate([f, f[:1]])  # a duplicated face: three faces on its edges

    monkeypatch.setitem(DECIMATORS, "pinch", Decimator(pinch, "test"))
    full = mc_bracket(48)
    out, report = decimate(full, len(full.faces) // 10, DecimateConfig(backends=("pinch",)))
    assert out is full
    assert not report.reached_target and report.backend is None and report.faces_out == len(full.faces)
    assert report.attempts[-1].startswith("kept the input")


def test_decimate_transfers_vertex_attributes_by_nearest_vertex():
    full = mc_bracket(64)
    provenance = (full.vertices[:, 0] > 0).astype(np.uint8)  # observed on +x, inferred on -x
    full = replace(full, vertex_attributes={"provenance": provenance})
    out, _ = decimate(full, len(full.faces) // 10)
    got = out.vertex_attributes["provenance"]
    assert got.shape == (len(out.vertices),) and got.dtype == np.uint8
    far = np.abs(out.vertices[:, 0]) > 2.0  # away from the seam, where nearest-vertex is exact
    assert np.array_equal(got[far], (out.vertices[far, 0] > 0).astype(np.uint8))


def test_decimate_budget_above_faces_returns_input():
    full = mc_bracket(48)
    out, report = decimate(full, len(full.faces) + 10)
    assert out is full and report.reached_target


def test_decimate_rejects_tiny_budget():
    with pytest.raises(InvalidInput) as err:
        decimate(mc_bracket(32), 2)
    assert err.value.code == "invalid_option"


def test_decimate_unknown_backend_lists_valid():
    with pytest.raises(UnknownComponent) as err:
        decimate(mc_bracket(32), 100, DecimateConfig(backends=("meshlab",)))
    assert "open3d" in err.value.details["valid"]


def test_decimate_skips_a_stalled_family_and_says_so():
    full = cad_plate(refine=6)  # thin triangles: fast-simplification stalls far above the target
    _out, report = decimate(full, len(full.faces) // 10)
    assert report.backend == "open3d"
    assert not any(a.startswith("fast-simplification-careful@") for a in report.attempts)
    assert report.attempts[0].startswith("fast-simplification@") and "rejected" in report.attempts[0]


def test_decimate_drops_collapsed_faces_instead_of_rejecting(monkeypatch):
    def collapsed(vertices, faces, target):
        # what fast-simplification sometimes leaves: a zero-area face naming one vertex twice
        v, f = DECIMATORS["fast-simplification"].run(vertices, faces, target)
        a, b = f[0, 0], f[0, 1]
        return v, np.concatenate([f, [[a, b, a]]])

    monkeypatch.setitem(DECIMATORS, "collapsed", Decimator(collapsed, "test"))
    full = mc_bracket(48)
    out, report = decimate(full, len(full.faces) // 10, DecimateConfig(backends=("collapsed",)))
    assert report.backend == "collapsed" and report.watertight_out
    f = out.faces
    assert not ((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])).any()


@pytest.mark.parametrize("budget", [100, 200])
def test_a_small_face_budget_is_met_on_a_curved_closed_part(budget):
    import trimesh

    from models.structures import Mesh

    sphere = trimesh.creation.icosphere(subdivisions=4)
    full = Mesh(vertices=np.asarray(sphere.vertices), faces=np.asarray(sphere.faces, dtype=np.int64))
    out, report = decimate(full, budget)
    # few flat faces cannot hold a curved part's volume: the budget still counts
    assert report.reached_target and len(out.faces) <= budget * 1.1, report.attempts
    assert check_holes(out).watertight and report.volume_change <= 8.0 / len(out.faces)


def test_a_volume_change_beyond_the_coarse_allowance_is_still_rejected(monkeypatch):
    def shrink(vertices, faces, target):
        v, f = DECIMATORS["fast-simplification"].run(vertices, faces, target)
        return v * 0.9, f  # watertight, but 27 % of the volume gone

    monkeypatch.setitem(DECIMATORS, "shrink", Decimator(shrink, "test"))
    full = mc_bracket(48)
    out, report = decimate(full, 400, DecimateConfig(backends=("shrink",)))
    assert out is full and not report.reached_target and "volume changed" in report.attempts[0]
