import pytest
import torch

from models.nets.layers import PointBatchNorm, SharedMLP, gather_points


def test_gather_points_matches_indexing():
    x = torch.randn(2, 10, 4)
    idx = torch.randint(0, 10, (2, 5, 3))
    out = gather_points(x, idx)
    assert out.shape == (2, 5, 3, 4)
    for b in range(2):
        assert torch.equal(out[b], x[b][idx[b]])


def test_gather_points_two_dim_index_gives_rows():
    x = torch.randn(3, 7, 2)
    idx = torch.tensor([[0, 6], [1, 1], [5, 2]])
    out = gather_points(x, idx)
    assert out.shape == (3, 2, 2)
    assert torch.equal(out[2, 0], x[2, 5])


def test_gather_points_rejects_bad_shapes():
    with pytest.raises(ValueError):
        gather_points(torch.randn(10, 3), torch.zeros(10, 2, dtype=torch.long))


def test_shared_mlp_acts_on_last_axis():
    mlp = SharedMLP((5, 8, 3), norm=True)
    x = torch.randn(2, 4, 6, 5)
    y = mlp(x)
    assert y.shape == (2, 4, 6, 3)
    # a shared 1x1 layer: each point's output depends on that point only
    x2 = x.clone()
    x2[0, 0, 0] += 1.0
    mlp.eval()
    assert torch.allclose(mlp(x)[1], mlp(x2)[1])
    assert not torch.allclose(mlp(x)[0, 0, 0], mlp(x2)[0, 0, 0])


def test_point_batch_norm_normalises_channels():
    bn = PointBatchNorm(3)
    y = bn(torch.randn(4, 50, 3) * 5 + 2)
    assert y.shape == (4, 50, 3)
    assert torch.allclose(y.reshape(-1, 3).mean(0), torch.zeros(3), atol=1e-5)
