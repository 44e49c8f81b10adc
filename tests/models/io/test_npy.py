"""NPY/NPZ clouds: round trip, table layouts, no unpickling, zip bombs."""

import io
import zipfile

import numpy as np
import pytest

from models.errors import InvalidInput
from models.io import read_cloud, write_cloud


def test_npz_round_trip_keeps_every_field(tmp_path, cloud):
    write_cloud(cloud, tmp_path / "c.npz")
    back = read_cloud(tmp_path / "c.npz")
    assert back.source_format == "npz" and back.units == "mm"
    for name in ("points", "normals", "colors", "intensity", "scan_index", "scanner_positions", "offset"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cloud, name))


def test_npy_plain_xyz_array(tmp_path):
    pts = np.arange(30, dtype=np.float64).reshape(10, 3)
    np.save(tmp_path / "p.npy", pts)
    np.testing.assert_array_equal(read_cloud(tmp_path / "p.npy").points, pts.astype(np.float32))


def test_npy_six_columns_with_unit_normals(tmp_path):
    normals = np.tile([0.0, 0.0, 1.0], (5, 1))
    np.save(tmp_path / "p.npy", np.hstack([np.random.default_rng(0).random((5, 3)), normals]))
    c = read_cloud(tmp_path / "p.npy")
    np.testing.assert_array_equal(c.normals, normals)


def test_npy_structured_array_by_field_names():
    rows = np.zeros(4, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "f4")])
    rows["x"] = [1, 2, 3, 4]
    rows["intensity"] = 0.5
    buf = io.BytesIO()
    np.save(buf, rows)
    c = read_cloud(buf.getvalue())
    np.testing.assert_array_equal(c.points[:, 0], [1, 2, 3, 4])
    np.testing.assert_array_equal(c.intensity, 0.5)


def test_npy_object_array_is_refused_as_unsafe():
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    with pytest.raises(InvalidInput) as err:
        read_cloud(buf.getvalue())
    assert err.value.code == "unsafe_file"


def test_npy_truncated_is_typed():
    buf = io.BytesIO()
    np.save(buf, np.zeros((100, 3)))
    with pytest.raises(InvalidInput) as err:
        read_cloud(buf.getvalue()[:-50])
    assert err.value.code in ("truncated_file", "corrupt_file")


def test_npy_wrong_shape_is_corrupt():
    buf = io.BytesIO()
    np.save(buf, np.zeros((10, 2)))
    with pytest.raises(InvalidInput) as err:
        read_cloud(buf.getvalue())
    assert err.value.code == "corrupt_file"


def test_npz_declared_sizes_over_max_bytes_are_too_large_before_inflating():
    buf = io.BytesIO()
    np.savez_compressed(buf, points=np.zeros((200_000, 3), np.float32))  # 2.4 MB of zeros -> a few kB
    data = buf.getvalue()
    assert len(data) < 100_000
    with pytest.raises(InvalidInput) as err:
        read_cloud(data, max_bytes=100_000)
    assert err.value.code == "too_large"


def test_a_refused_npz_bomb_allocates_almost_nothing():
    import tracemalloc

    buf = io.BytesIO()
    np.savez_compressed(buf, points=np.zeros((4_000_000, 3), np.float32))  # 48 MB of zeros
    data = buf.getvalue()
    tracemalloc.start()
    try:
        with pytest.raises(InvalidInput) as err:
            read_cloud(data, max_decoded_bytes=8 * 1024**2)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert err.value.code == "too_large"
    assert peak < 4 * 1024**2, f"{peak / 1024**2:.1f} MiB allocated before refusing"


def test_max_decoded_bytes_limits_decompression_but_not_the_file_size():
    buf = io.BytesIO()
    np.savez_compressed(buf, points=np.zeros((200_000, 3), np.float32))  # 2.4 MB decoded
    data = buf.getvalue()
    # a file-size limit above the file and a decoded limit above the data: read
    assert len(read_cloud(data, max_bytes=len(data) + 1, max_decoded_bytes=4 * 1024**2)) > 0
    with pytest.raises(InvalidInput) as err:
        read_cloud(data, max_bytes=len(data) + 1, max_decoded_bytes=1024**2)
    assert err.value.code == "too_large"


def test_npz_of_any_single_array_is_read():
    buf = io.BytesIO()
    np.savez(buf, np.ones((3, 3)))
    assert len(read_cloud(buf.getvalue())) == 3


def test_zip_that_is_not_npz_is_unsupported():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("model.obj", "v 0 0 0\n")
    with pytest.raises(InvalidInput) as err:
        read_cloud(buf.getvalue())
    assert err.value.code == "unsupported_format"
