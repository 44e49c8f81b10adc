from dataclasses import replace

import numpy as np
import pytest
import trimesh

from models.errors import UnknownComponent
from models.nets.config import get_net_config
from models.train.data import (
    SampleConfig,
    TrainPart,
    collate,
    completed_cloud,
    inside_mesh,
    make_sample,
    part_loaders,
    primitive_part,
    random_rotation,
    with_query_pool,
)


def _sphere_part(center=(3.0, -2.0, 1.0), radius=2.0) -> TrainPart:
    m = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    m.apply_translation(center)
    surf, _ = trimesh.sample.sample_surface(m, 5000, seed=0)
    # a one-sided partial scan: the +x half
    scan = surf[surf[:, 0] > center[0]]
    return TrainPart(
        np.asarray(m.vertices),
        np.asarray(m.faces, dtype=np.int64),
        surf.astype(np.float32),
        [scan.astype(np.float32)],
    )


def test_random_rotation_is_proper_orthogonal():
    r = random_rotation(np.random.default_rng(0))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_inside_mesh_sphere():
    part = _sphere_part(center=(0, 0, 0), radius=1.0)
    q = np.array([[0, 0, 0], [0.5, 0.2, 0.1], [1.2, 0, 0], [0, 0, -1.5]], dtype=np.float64)
    assert inside_mesh(part.vertices, part.faces, q).tolist() == [True, True, False, False]


@pytest.mark.parametrize("pooled", [False, True])
def test_make_sample_labels_survive_rotation_and_mirror(pooled):
    part = _sphere_part()
    if pooled:
        part = with_query_pool(part, seed=0)
    cfg = get_net_config("tiny")
    scfg = SampleConfig(input_points=256, queries=2000, partial_share=0.0, input_noise=0.0)
    for seed in range(4):
        s = make_sample(part, cfg, scfg, np.random.default_rng(seed))
        # complete input: normalised by its own centroid and radius -> the sphere is ~ the unit sphere
        r = np.linalg.norm(s.queries, axis=1)
        clear = np.abs(r - 1.0) > 0.03
        np.testing.assert_array_equal(s.labels[clear] > 0.5, r[clear] < 1.0)


def test_make_sample_partial_input_shapes_and_normalisation():
    part = _sphere_part()
    cfg = get_net_config("tiny")
    scfg = SampleConfig(input_points=256, queries=100, partial_share=1.0, input_noise=0.0)
    s = make_sample(part, cfg, scfg, np.random.default_rng(0))
    assert s.points.shape == (256, 3) and s.points.dtype == np.float32
    assert np.linalg.norm(s.points - s.points.mean(0), axis=1).max() <= 1.0 + 1e-4
    assert s.queries.shape == (100, 3) and s.labels.shape == (100,)
    assert s.query_idx.shape == (100, cfg.decoder_k)
    b = collate([s, s])
    assert tuple(b.points.shape) == (2, 256, 3) and tuple(b.labels.shape) == (2, 100)


def test_primitive_part_is_watertight_and_has_scans():
    p = primitive_part(3, n_surface=2000)
    assert trimesh.Trimesh(p.vertices, p.faces).is_watertight
    assert len(p.scans) == 2 and all(len(s) > 100 for s in p.scans)


def test_part_loaders_unknown_source():
    with pytest.raises(UnknownComponent):
        part_loaders("nope", range(1), None)


def test_sample_config_is_frozen():
    with pytest.raises(AttributeError):
        replace(SampleConfig(), queries=3).queries = 4


def test_completed_cloud_covers_more_of_the_part_in_the_scans_own_frame():
    from scipy.spatial import cKDTree

    from models.completion.data import pair_from_mesh
    from models.data.generate import part_of
    from models.data.parts import make_part

    gains = []
    for i in range(3):
        family, seed = part_of("test", i)
        partial, complete = pair_from_mesh(make_part(family, seed), "single-view", seed=seed, n_complete=4096)
        # a scanner's frame: millimetres, far from the origin; the completion must come back there
        offset = np.array([1500.0, -300.0, 20.0])
        scan, truth = partial * 250.0 + offset, complete * 250.0 + offset
        completed = completed_cloud(scan.astype(np.float64), seed=0)
        assert completed.shape[1] == 3 and np.isfinite(completed).all()
        tau = 0.05 * float(np.ptp(truth, axis=0).max())
        covered = [float((cKDTree(c).query(truth)[0] < tau).mean()) for c in (scan, completed)]
        gains.append(covered[1] - covered[0])
    assert np.mean(gains) > 0.05, gains


def test_make_sample_with_completion_share_feeds_the_completed_cloud():
    part = primitive_part(3)
    net = get_net_config("tiny")
    only_scans = replace(part, surface=part.surface, scans=[part.scans[0]])
    base = SampleConfig(
        input_points=net.input_points, queries=64, partial_share=1.0, rotate=False, mirror=False
    )
    plain = make_sample(only_scans, net, base, np.random.default_rng(0))
    fed = make_sample(only_scans, net, replace(base, completion_share=1.0), np.random.default_rng(0))
    assert fed.points.shape == plain.points.shape
    assert not np.allclose(fed.points, plain.points)


def test_completed_scan_runs_the_network_once_per_scan_and_reuses_the_disk_cache(tmp_path, monkeypatch):
    import models.train.data as data

    part = primitive_part(5)
    calls = []

    def fake_completion(points, seed):
        calls.append(seed)
        return np.concatenate([points, points + 0.01])

    monkeypatch.setattr(data, "completed_cloud", fake_completion)
    first = data.completed_scan(part, 0, tmp_path)
    again = data.completed_scan(part, 0, tmp_path)
    assert len(calls) == 1 and again is first and len(first) == 2 * len(part.scans[0])
    files = list(tmp_path.glob("*.npy"))
    assert len(files) == 1 and not list(tmp_path.glob("*.tmp*"))
    # a fresh copy of the part (another worker, a later run) reads the file instead
    fresh = replace(part, completions={})
    np.testing.assert_allclose(data.completed_scan(fresh, 0, tmp_path), first, atol=1e-5)
    assert len(calls) == 1
    # another scan is another key; a torn file is completed again and replaced
    data.completed_scan(fresh, 1, tmp_path)
    assert len(calls) == 2 and len(list(tmp_path.glob("*.npy"))) == 2
    files[0].write_bytes(b"torn")
    data.completed_scan(replace(part, completions={}), 0, tmp_path)
    assert len(calls) == 3 and calls[2] == calls[0]  # seeded by the scan: the same completion
    np.load(files[0])  # whole again


def test_make_sample_completes_each_scan_once_across_samples(monkeypatch):
    import models.train.data as data

    part = primitive_part(3)
    net = get_net_config("tiny")
    calls = []
    real = data.completed_cloud
    monkeypatch.setattr(data, "completed_cloud", lambda p, seed: calls.append(seed) or real(p, seed))
    cfg = SampleConfig(input_points=net.input_points, queries=32, partial_share=1.0, completion_share=1.0)
    rng = np.random.default_rng(0)
    for _ in range(6):
        make_sample(part, net, cfg, rng)
    assert 1 <= len(calls) <= len(part.scans) and len(set(calls)) == len(calls)
