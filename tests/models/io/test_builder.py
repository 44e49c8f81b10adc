"""CloudBuilder: non-finite rows, recentring, seeded subsampling, colour scaling, units."""

import numpy as np
import pytest

from models.errors import InvalidInput
from models.io.builder import CloudBuilder, resolve_units


def _build(builder: CloudBuilder):
    return builder.build(source_format="test", units="m")


def test_builder_drops_and_counts_non_finite_rows():
    b = CloudBuilder()
    b.add(np.array([[0, 0, 0], [np.nan, 0, 0], [1, 1, 1]], float))
    b.add(np.array([[np.inf, 0, 0]], float))
    c = _build(b)
    assert len(c) == 2 and c.meta["dropped_non_finite"] == 2 and c.meta["rows_read"] == 4


def test_builder_empty_is_no_points_and_all_nan_is_all_non_finite():
    with pytest.raises(InvalidInput) as err:
        _build(CloudBuilder())
    assert err.value.code == "no_points"
    b = CloudBuilder()
    b.add(np.full((4, 3), np.nan))
    with pytest.raises(InvalidInput) as err:
        _build(b)
    assert err.value.code == "all_non_finite"


def test_builder_subsample_is_uniform_deterministic_and_in_file_order():
    def sample(seed, chunks=10):
        b = CloudBuilder(max_points=500, seed=seed)
        for start in range(0, 10_000, 10_000 // chunks):
            xs = np.arange(start, start + 10_000 // chunks, dtype=float)
            b.add(np.stack([xs, xs, xs], axis=1))
        return _build(b).points[:, 0]

    a, again, other = sample(0), sample(0), sample(1)
    assert len(a) == 500
    np.testing.assert_array_equal(a, again)
    assert not np.array_equal(a, other)
    assert np.all(np.diff(a) > 0)  # file order kept
    # uniform: each tenth of the file holds about a tenth of the sample
    counts = np.histogram(a, bins=10, range=(0, 10_000))[0]
    assert counts.min() > 25 and counts.max() < 80


def test_builder_subsample_bounds_memory_across_many_chunks():
    b = CloudBuilder(max_points=10, seed=0)
    for k in range(50):
        b.add(np.full((100_000, 3), float(k)))
    assert b._buffered <= 10 + 1_000_000 + 100_000
    assert len(_build(b)) == 10


def test_builder_buffers_about_twice_its_cap_and_keeps_what_one_pass_would(monkeypatch):
    import models.io.builder as builder

    monkeypatch.setattr(builder, "PRUNE_SLACK_ROWS", 100)
    rows = np.arange(30_000, dtype=float)[:, None].repeat(3, axis=1)
    chunked = CloudBuilder(max_points=1_000, seed=3)
    most = 0
    for start in range(0, len(rows), 500):
        chunked.add(rows[start : start + 500])
        most = max(most, chunked._buffered)
    assert most <= 2 * 1_000 + 500
    whole = CloudBuilder(max_points=1_000, seed=3)
    whole.add(rows)
    a, b = _build(chunked), _build(whole)
    np.testing.assert_array_equal(a.points + a.offset, b.points + b.offset)


def test_builder_recentres_large_coordinates():
    b = CloudBuilder()
    true = np.array([[636000.001, 849000.002, 400.003], [636000.5, 849000.5, 400.5]])
    b.add(true)
    c = _build(b)
    assert np.any(c.offset)
    np.testing.assert_allclose(c.points + c.offset, true, atol=1e-5)


def test_builder_small_coordinates_are_not_recentred():
    b = CloudBuilder()
    b.add(np.array([[1.0, 2.0, 3.0]]))
    assert not np.any(_build(b).offset)


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        (np.array([[65535, 0, 32896]], np.uint16), [255, 0, 128]),
        (np.array([[1.0, 0.0, 0.5]], np.float32), [255, 0, 128]),
        (np.array([[200, 0, 3]], np.uint16), [200, 0, 3]),
    ],
)
def test_builder_colour_scaling(values, expected):
    b = CloudBuilder()
    b.add(np.zeros((1, 3)), colors=values)
    np.testing.assert_array_equal(_build(b).colors[0], expected)


def test_builder_non_finite_normals_are_dropped_not_kept():
    b = CloudBuilder()
    b.add(np.zeros((2, 3)), normals=np.array([[0, 0, 1], [np.nan, 0, 0]], float))
    c = _build(b)
    assert c.normals is None and c.meta["normals_dropped"] == "non_finite"


def test_resolve_units_override_and_aliases():
    assert resolve_units("mm", None) == "mm"
    assert resolve_units(None, None) == "m"
    assert resolve_units("mm", "Feet") == "ft"
    with pytest.raises(InvalidInput) as err:
        resolve_units(None, "furlong")
    assert err.value.code == "invalid_option"


def test_builder_rejects_bad_max_points():
    with pytest.raises(InvalidInput):
        CloudBuilder(max_points=0)
