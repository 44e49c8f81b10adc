"""The grid prior in models/weights/ is the trained one, and it uses its inputs: on a test-split part
it beats the same network untrained, and it gets worse without its grid or its local terms.
"""

import numpy as np
import pytest
import torch

from models.nets import grid_method
from models.nets.grid_method import GridPriorField, load_grid_prior
from models.nets.grid_prior import QUERY_TERMS, GridPriorNet
from models.train.data import inside_mesh

#: query IoU the shipped weights must exceed on the part below, with a margin on both sides of the
#: trained and untrained figures (docs/grid_prior.md, "Tests")
SHIPPED_MIN_IOU = 0.7
#: ... and the margin by which they must beat their own field without the grid or the local terms
INPUT_MARGIN = 0.1


@pytest.fixture(scope="module")
def scene():
    from models.data.parts import make_part
    from models.data.scanner import scan_mesh_detailed
    from models.pipeline import ReconstructOptions, get_method, prepare_input

    # a test-split seed (models.data.generate: test seeds start at 3_000_000), never trained on
    mesh = make_part("flange", 3_000_003)
    scan = scan_mesh_detailed(mesh, "tripod-2-views", 7)
    cloud = scan.cloud.select(np.flatnonzero(~scan.is_floor))
    prepared = prepare_input(cloud, ReconstructOptions(method="grid-prior"), get_method("grid-prior"))
    t = prepared.transform
    vertices = (np.asarray(mesh.vertices) - t.center) * t.scale
    rng = np.random.default_rng(0)
    lo, hi = vertices.min(0) - 0.05, vertices.max(0) + 0.05
    queries = rng.uniform(lo, hi, (30_000, 3)).astype(np.float32)
    return prepared, queries, inside_mesh(vertices, np.asarray(mesh.faces), queries)


def _iou(field: GridPriorField, queries, truth) -> float:
    pred = field(queries) > 0.5
    return float((pred & truth).sum() / max((pred | truth).sum(), 1))


def _field(net, prepared):
    return GridPriorField(net, prepared.unit.points, prepared.unit.normals, prepared.params.sight)


def test_shipped_grid_prior_beats_the_untrained_network(scene):
    prepared, queries, truth = scene
    shipped = _iou(_field(load_grid_prior(), prepared), queries, truth)
    torch.manual_seed(0)
    untrained = _iou(_field(GridPriorNet(load_grid_prior().config).eval(), prepared), queries, truth)
    assert shipped > SHIPPED_MIN_IOU > untrained


def test_shipped_grid_prior_needs_its_grid_and_its_local_terms(scene, monkeypatch):
    prepared, queries, truth = scene
    net = load_grid_prior()
    full = _iou(_field(net, prepared), queries, truth)

    no_grid = _field(net, prepared)
    no_grid.features = tuple(torch.zeros_like(f) for f in no_grid.features)
    without_grid = _iou(no_grid, queries, truth)
    monkeypatch.setattr(
        grid_method, "query_terms", lambda terms, q, config: np.zeros((len(q), len(QUERY_TERMS)), np.float32)
    )
    without_terms = _iou(_field(net, prepared), queries, truth)
    assert full > without_grid + INPUT_MARGIN
    assert full > without_terms + INPUT_MARGIN


#: the volume of a one-view reconstruction of a solid part may differ from the part's by this share
SOLID_VOLUME_TOLERANCE = 0.2


@pytest.fixture(scope="module")
def one_view_solid():
    """A smooth solid body of the test split's seed range (never trained on), one scanner view."""
    from models.data.parts import make_part
    from models.data.scanner import scan_mesh_detailed

    mesh = make_part("organic", 3_000_003)
    scan = scan_mesh_detailed(mesh, "single-view", 3, units="mm")
    return mesh, scan.cloud.select(np.flatnonzero(~scan.is_floor))


@pytest.mark.parametrize("method, closes", [("grid-prior-solid", True), ("grid-prior", False)])
def test_a_solid_part_seen_from_one_side_comes_out_solid(one_view_solid, method, closes):
    """The solid release fills in the unseen side of a solid part; the default's weights, trained
    on thin-walled parts only, leave a shell (the test fails with them).
    """
    from models.pipeline import ReconstructOptions
    from models.reconstruct import reconstruct

    mesh, cloud = one_view_solid
    result = reconstruct(cloud, ReconstructOptions(method=method, metric_points=5_000))
    assert result.metrics["mesh"]["watertight"]
    ratio = result.metrics["mesh"]["volume"] / mesh.volume
    assert bool(abs(ratio - 1.0) <= SOLID_VOLUME_TOLERANCE) is closes, ratio
