import numpy as np
import pytest

from models.errors import InvalidInput
from models.metrics import input_fidelity
from tests.models.metrics.conftest import box


def test_input_fidelity_exact_distances_to_a_box():
    cube = box([0, 0, 0], [1, 1, 1])
    rng = np.random.default_rng(0)
    on = np.c_[rng.uniform(0, 1, (900, 2)), np.ones(900)]  # on the top face
    off = np.c_[rng.uniform(0.2, 0.8, (100, 2)), np.full(100, 1.03)]  # 0.03 above it
    pts = np.r_[on, off]
    f = input_fidelity(pts, cube, taus=(0.001, 0.05), normalise="none")
    assert f["max"] == pytest.approx(0.03, abs=1e-9)
    assert f["mean"] == pytest.approx(0.003, abs=1e-9)
    assert f["share_within@0.001"] == pytest.approx(0.9)
    assert f["share_within@0.05"] == 1.0
    rel = input_fidelity(pts * 10, box([0, 0, 0], [10, 10, 10]), taus=(0.001,))
    assert rel["max"] == pytest.approx(0.03 / rel["scale"] * 10, rel=1e-6)


def test_input_fidelity_rejects_no_points():
    with pytest.raises(InvalidInput) as info:
        input_fidelity(np.full((3, 3), np.nan), box([0, 0, 0], [1, 1, 1]))
    assert info.value.code == "no_points"
