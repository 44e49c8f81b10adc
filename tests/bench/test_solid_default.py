"""bench.solid_default: ADR 0037's rule applied to per-group means, and the solidity columns a
real run's rows carry.
"""

from __future__ import annotations

import numpy as np
import trimesh

from bench.quality import Case, QualityConfig, row_label, run_case
from bench.solid_default import verdict
from models.structures import Mesh

CAND, V1, HOPPE = (
    row_label("grid-prior-solid", "auto"),
    row_label("grid-prior", "auto"),
    row_label("implicit-hoppe", "auto"),
)


def _entry(iou, hollow, cd, f, watertight=1.0, ok=10):
    return {
        "ok": ok,
        "runs": 10,
        "iou": iou,
        "hollow": hollow,
        "cd_l1": cd,
        "f@1%": f,
        "watertight": watertight,
    }


def _groups(candidate):
    return {
        "tripod-2": {
            CAND: candidate,
            V1: _entry(0.55, 0.4, 0.015, 0.67),
            HOPPE: _entry(0.61, 0.1, 0.022, 0.61),
        }
    }


def test_a_candidate_better_on_iou_and_hollow_share_within_the_surface_tolerance_passes():
    assert verdict(_groups(_entry(0.7, 0.0, 0.0155, 0.66)))["passed"] is True


def test_any_failed_check_fails_the_group_and_says_which():
    for candidate, failed in [
        (_entry(0.6, 0.0, 0.015, 0.67), "iou"),  # not above implicit-hoppe's 0.61
        (_entry(0.7, 0.2, 0.015, 0.67), "hollow"),  # more hollow meshes than implicit-hoppe
        (_entry(0.7, 0.0, 0.0160, 0.67), "cd_l1"),  # 6.7 % worse than v1
        (_entry(0.7, 0.0, 0.015, 0.63), "f@1%"),  # 6 % worse than v1
        (_entry(0.7, 0.0, 0.015, 0.67, watertight=0.9), "watertight"),
    ]:
        result = verdict(_groups(candidate))
        assert result["passed"] is False
        assert result["groups"]["tripod-2"]["checks"][failed] is False, failed


def test_solid_synthetic_groups_are_reported_but_not_judged():
    groups = {
        **_groups(_entry(0.7, 0.0, 0.015, 0.67)),
        "solid synthetic, single-view": {CAND: _entry(0.1, 1.0, 1.0, 0.0)},
    }
    result = verdict(groups)
    assert result["passed"] is True and "solid synthetic, single-view" not in result["groups"]


def test_a_run_row_carries_volume_ratio_hollow_and_the_seen_unseen_split():
    box = trimesh.creation.box((0.2, 0.12, 0.08))
    box.apply_translation([0, 0, 0.04])
    from models.data.scanner import scan_mesh_detailed, with_views

    cloud = scan_mesh_detailed(box, with_views("tripod-2-views", 1), 0, units="m").cloud
    case = Case("box", "single-view", "test", cloud, Mesh.from_trimesh(box, units="m"))
    config = QualityConfig(parts=(), samples=False, resolution=64, metric_points=5000, max_points=None)
    row = run_case(case, "implicit-hoppe", config)
    assert row["status"] == "ok"
    assert row["volume_ratio"] > 0.0 and row["hollow"] in (0.0, 1.0)
    assert row["hollow"] == float(row["volume_ratio"] < 0.8)
    assert 0.0 <= row["seen_r@1%"] <= 1.0 and 0.0 <= row["unseen_r@1%"] <= 1.0
    assert row["genus_ok"] in (0.0, 1.0) and np.isfinite(row["shell_rel"])


def test_candidate_weights_run_as_their_own_method_and_are_judged(tmp_path, monkeypatch):
    import shutil

    from bench.solid_default import CANDIDATE_METHOD, register_candidate
    from models import registry
    from models.nets.weights import GRID_RELEASES, grid_prior_record
    from models.registry import get_method

    # the registry is the process's: the candidate must not outlive this test
    monkeypatch.setattr(registry, "METHODS", dict(registry.METHODS))

    folder = tmp_path / "candidate"
    shutil.copytree(GRID_RELEASES["solid"], folder)
    assert register_candidate(folder) == CANDIDATE_METHOD
    spec = get_method(CANDIDATE_METHOD)
    assert spec.ready() == grid_prior_record(folder) and spec.run.bound["checkpoint_dir"] == folder.resolve()
    groups = {
        "tripod-2": {
            row_label(CANDIDATE_METHOD, "auto"): _entry(0.7, 0.0, 0.0155, 0.66),
            **_groups(None)["tripod-2"],
        }
    }
    del groups["tripod-2"][CAND]
    assert verdict(groups, CANDIDATE_METHOD)["passed"] is True
