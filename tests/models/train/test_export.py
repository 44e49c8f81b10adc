import json

import torch

from models.checkpoints import OCCUPANCY_RECORD, save_weights, sha256_file
from models.nets.config import get_net_config
from models.nets.occupancy import OccupancyNetwork
from models.train.export import LEVELS, recalibrate


def test_recalibrate_rewrites_only_the_level_fields_of_the_record(tmp_path):
    torch.manual_seed(0)
    cfg = get_net_config("tiny")
    before = save_weights(OccupancyNetwork(cfg), cfg, tmp_path, provenance={"step": 7, "iso_level": 0.5})
    weights_hash = sha256_file(tmp_path / before["file"])
    # val_dir=None: the two validation parts are generated from their seeds
    record = recalibrate(tmp_path, views=2, val_dir=None, val_parts=2)
    saved = json.loads((tmp_path / OCCUPANCY_RECORD).read_text())
    assert saved == record
    assert saved["calibrated_views"] == 2 and saved["val_parts"] == 2 and saved["iso_level"] in LEVELS
    assert set(saved["val_iou_by_level"]) == {str(lv) for lv in LEVELS}
    assert saved["step"] == 7 and saved["sha256"] == before["sha256"] == weights_hash
