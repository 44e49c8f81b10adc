import numpy as np
import pytest

from models.nets.config import get_net_config
from models.nets.graph import build_encoder_graph, collate_graphs, farthest_point_indices, query_neighbours
from models.ops.knn import knn_brute_force

from .conftest import sphere_points


def test_build_encoder_graph_level_shapes_follow_config():
    cfg = get_net_config("tiny")
    p = sphere_points(256, 0)
    graph, enc = build_encoder_graph(p, cfg)
    sizes = cfg.level_sizes(256)
    assert len(graph.levels) == 6
    for level, m in zip(graph.levels, sizes):
        assert level.conv_neighbours.shape == (m, cfg.neighbours)
        assert level.self_neighbours.shape == (m, cfg.neighbours)
    assert enc.shape == (sizes[-1], 3)
    pooled = graph.levels[3]
    assert pooled.support.shape == (128,)
    # conv neighbours index the previous level (256 points), self neighbours this level (128)
    assert pooled.conv_neighbours.max() < 256 and pooled.self_neighbours.max() < 128
    np.testing.assert_array_equal(enc, p[pooled.support])


def test_build_encoder_graph_neighbours_are_exact_knn():
    cfg = get_net_config("tiny")
    p = sphere_points(200, 3)
    graph, _ = build_encoder_graph(p, cfg)
    ref = knn_brute_force(p, p, cfg.neighbours).idx
    np.testing.assert_array_equal(np.sort(graph.levels[0].conv_neighbours, 1), np.sort(ref, 1))


def test_farthest_point_indices_is_order_invariant_as_a_set():
    p = sphere_points(300, 1)
    perm = np.random.default_rng(0).permutation(300)
    a = set(map(tuple, p[farthest_point_indices(p, 50)]))
    b = set(map(tuple, p[perm][farthest_point_indices(p[perm], 50)]))
    assert a == b


def test_build_encoder_graph_rejects_too_few_points():
    with pytest.raises(ValueError):
        build_encoder_graph(sphere_points(4, 0), get_net_config("tiny"))


def test_collate_graphs_stacks_batch():
    cfg = get_net_config("tiny")
    gs = [build_encoder_graph(sphere_points(256, s), cfg)[0] for s in range(3)]
    g = collate_graphs(gs)
    assert tuple(g.levels[0].conv_neighbours.shape) == (3, 256, cfg.neighbours)
    assert g.levels[0].support is None
    assert tuple(g.levels[3].support.shape) == (3, 128)


def test_query_neighbours_shape():
    enc = sphere_points(64, 0)
    q = sphere_points(10, 1) * 0.5
    assert query_neighbours(enc, q, 8).shape == (10, 8)
