import numpy as np
import pytest

from models.errors import InvalidInput
from models.postprocess import PostprocessConfig, SmoothConfig, check_holes, postprocess
from tests.models.postprocess.shapes import mc_bracket


def test_postprocess_lods_are_100_25_5_percent_of_the_budget_and_watertight():
    full = mc_bracket(80)
    result = postprocess(full, PostprocessConfig(faces=8000, lod=True))
    counts = [len(level.faces) for level in result.levels]
    assert len(counts) == 3
    for got, share in zip(counts, (1.0, 0.25, 0.05)):
        assert abs(got - 8000 * share) <= 0.1 * 8000 * share + 2, counts
    assert result.report["watertight"] and all(check_holes(level).watertight for level in result.levels)
    assert all(
        level.vertex_normals is not None and level.vertex_normals.shape == level.vertices.shape
        for level in result.levels
    )


def test_postprocess_without_budget_keeps_full_resolution():
    full = mc_bracket(48)
    result = postprocess(full)
    assert len(result.levels) == 1 and np.array_equal(result.levels[0].faces, full.faces)


def test_postprocess_smooths_before_decimating():
    full = mc_bracket(48)
    result = postprocess(full, PostprocessConfig(smooth=SmoothConfig(iterations=5)))
    assert result.report["smooth"]["iterations"] == 5
    assert not np.allclose(result.levels[0].vertices, full.vertices)


def test_postprocess_rejects_lod_fractions_not_starting_at_one():
    with pytest.raises(InvalidInput):
        postprocess(mc_bracket(32), PostprocessConfig(lod=True, lod_fractions=(0.5, 0.1)))
