import numpy as np

from models.ops.parity import propagate_parity


def test_propagate_parity_recovers_hidden_flips_on_two_components():
    rng = np.random.default_rng(0)
    n = 200
    truth = rng.random(n) < 0.5
    # two chains with random extra edges inside each half
    rows = np.r_[np.arange(99), np.arange(100, 199), rng.integers(0, 100, 50)]
    cols = np.r_[np.arange(1, 100), np.arange(101, 200), rng.integers(0, 100, 50)]
    disagree = truth[rows] != truth[cols]
    flip, labels = propagate_parity(n, rows, cols, disagree)
    assert len(np.unique(labels)) == 2
    for c in np.unique(labels):
        part = labels == c
        rel = flip[part] ^ truth[part]
        assert rel.all() or not rel.any()  # right up to one global flip per component
