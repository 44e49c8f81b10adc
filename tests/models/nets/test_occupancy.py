from dataclasses import replace

import pytest
import torch

from models.errors import UnknownComponent
from models.nets.config import NET_PRESETS, NetConfig, get_net_config
from models.nets.occupancy import OccupancyNetwork, build_network, count_parameters

from .conftest import make_inputs


def test_occupancy_network_forward_shape(tiny):
    net = OccupancyNetwork(tiny)
    pts, graph, q, qn = make_inputs(tiny, b=2, n=256, q=40)
    assert net(pts, graph, q, qn).shape == (2, 40)


def test_occupancy_network_gradients_reach_every_parameter(tiny):
    torch.manual_seed(0)
    net = OccupancyNetwork(tiny)
    pts, graph, q, qn = make_inputs(tiny, b=2, n=256, q=40)
    labels = (q.norm(dim=-1) < 0.7).float()
    loss = torch.nn.functional.binary_cross_entropy_with_logits(net(pts, graph, q, qn), labels)
    loss.backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert missing == []


@pytest.mark.parametrize("flag", ["no_dc", "no_lsa", "no_ba"])
def test_occupancy_network_each_ablation_removes_parameters(tiny, flag):
    full = count_parameters(OccupancyNetwork(tiny))
    ablated = OccupancyNetwork(replace(tiny, **{flag: True}))
    assert count_parameters(ablated) < full
    pts, graph, q, qn = make_inputs(tiny, b=1, n=256, q=8)
    assert ablated(pts, graph, q, qn).shape == (1, 8)


def test_presets_build_and_paper_matches_table_2():
    paper = get_net_config("paper")
    assert paper.input_points == 3000 and paper.decoder_k == 64 and paper.heads == 4
    assert paper.neighbours == 16 and paper.ba_alpha_init == 1.0
    for cfg in NET_PRESETS.values():
        assert isinstance(build_network("c2r3d-occupancy", cfg), OccupancyNetwork)


def test_config_round_trips_through_dict():
    cfg = get_net_config("light")
    assert NetConfig.from_dict(cfg.to_dict()) == cfg


def test_unknown_preset_and_network_raise_unknown_component():
    with pytest.raises(UnknownComponent):
        get_net_config("huge")
    with pytest.raises(UnknownComponent):
        build_network("nope", get_net_config("tiny"))


def test_old_configs_without_offset_scale_load_with_scale_one():
    d = get_net_config("light").to_dict()
    del d["offset_scale"]
    assert NetConfig.from_dict(d).offset_scale == 1.0
    assert get_net_config("light").offset_scale > 1.0


def test_rescaled_offset_weights_compute_the_same_occupancy(tiny):
    from models.train.occupancy import rescale_offset_weights

    torch.manual_seed(0)
    old = OccupancyNetwork(replace(tiny, offset_scale=1.0)).eval()
    new = OccupancyNetwork(replace(tiny, offset_scale=10.0)).eval()
    pts, graph, q, qn = make_inputs(tiny, b=1, n=256, q=32)
    with torch.no_grad():
        before = old(pts, graph, q, qn)
        new.load_state_dict(old.state_dict())
        unscaled = new(pts, graph, q, qn)
        new.load_state_dict(rescale_offset_weights(old.state_dict(), 1.0, 10.0))
        after = new(pts, graph, q, qn)
    assert not torch.allclose(unscaled, before, atol=1e-4)  # the scale does act on the offsets
    assert torch.allclose(after, before, atol=1e-5)
