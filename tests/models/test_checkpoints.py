import json

import pytest
import torch

from models.checkpoints import load_networks, read_record, save_weights, verify_weights
from models.errors import WeightsUnavailable
from models.nets.config import get_net_config
from models.nets.occupancy import OccupancyNetwork


@pytest.fixture
def saved(tmp_path):
    cfg = get_net_config("tiny")
    torch.manual_seed(0)
    net = OccupancyNetwork(cfg)
    record = save_weights(net, cfg, tmp_path, provenance={"steps": 7})
    return tmp_path, net, record


def test_save_and_load_round_trip(saved):
    path, net, record = saved
    assert record["steps"] == 7 and len(record["sha256"]) == 64
    loaded = load_networks(path)
    assert loaded.config == get_net_config("tiny")
    assert not loaded.occupancy.training
    for (k, a), (_, b) in zip(net.state_dict().items(), loaded.occupancy.state_dict().items()):
        assert torch.equal(a, b), k


def test_corrupt_weights_raise_weights_unavailable(saved):
    path, _, _ = saved
    data = bytearray((path / "occupancy.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (path / "occupancy.pt").write_bytes(bytes(data))
    with pytest.raises(WeightsUnavailable, match="corrupt"):
        load_networks(path)


def test_missing_weights_raise_weights_unavailable(saved, tmp_path_factory):
    path, _, _ = saved
    (path / "occupancy.pt").unlink()
    with pytest.raises(WeightsUnavailable, match="missing"):
        verify_weights(path)
    with pytest.raises(WeightsUnavailable, match="no weights record") as e:
        load_networks(tmp_path_factory.mktemp("empty"))
    assert e.value.code == "weights_unavailable"


def test_unreadable_record_raises_weights_unavailable(saved):
    path, _, _ = saved
    (path / "occupancy.json").write_text("{not json")
    with pytest.raises(WeightsUnavailable, match="unreadable"):
        read_record(path)


def test_weights_for_another_architecture_raise(saved):
    path, _, _ = saved
    record = json.loads((path / "occupancy.json").read_text())
    record["net_config"] = get_net_config("light").to_dict()
    (path / "occupancy.json").write_text(json.dumps(record))
    with pytest.raises(WeightsUnavailable, match="do not fit"):
        load_networks(path)
