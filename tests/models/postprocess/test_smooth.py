import numpy as np
import pytest
import trimesh

from models.errors import InvalidInput
from models.postprocess import SmoothConfig, taubin_smooth
from models.structures import Mesh


def _noisy_sphere(seed: int = 0) -> Mesh:
    tm = trimesh.creation.icosphere(4, radius=10.0)
    rng = np.random.default_rng(seed)
    v = tm.vertices * (1.0 + 0.02 * rng.standard_normal((len(tm.vertices), 1)))
    return Mesh(
        np.asarray(v), np.asarray(tm.faces), units="mm", vertex_attributes={"provenance": np.ones(len(v))}
    )


def _radial_std(mesh: Mesh) -> float:
    return float(np.linalg.norm(mesh.vertices, axis=1).std())


def test_taubin_smooth_removes_noise_and_keeps_volume_exactly():
    mesh = _noisy_sphere()
    out, report = taubin_smooth(mesh, SmoothConfig(iterations=10))
    assert _radial_std(out) < 0.5 * _radial_std(mesh)
    vol_in = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).volume
    vol_out = trimesh.Trimesh(out.vertices, out.faces, process=False).volume
    assert abs(vol_out - vol_in) / vol_in < 1e-9
    assert report["volume_filtered"] != pytest.approx(
        report["volume_before"], rel=1e-9
    )  # the correction did work
    assert np.array_equal(out.faces, mesh.faces) and "provenance" in out.vertex_attributes


def test_taubin_smooth_without_volume_correction_changes_volume():
    mesh = _noisy_sphere()
    out, _ = taubin_smooth(mesh, SmoothConfig(iterations=10, keep_volume=False))
    vol_in = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).volume
    vol_out = trimesh.Trimesh(out.vertices, out.faces, process=False).volume
    assert abs(vol_out - vol_in) / vol_in > 1e-6


def test_taubin_smooth_zero_iterations_is_identity():
    mesh = _noisy_sphere()
    out, _ = taubin_smooth(mesh, SmoothConfig(iterations=0))
    assert out is mesh


def test_taubin_smooth_rejects_unstable_parameters():
    with pytest.raises(InvalidInput) as err:
        taubin_smooth(_noisy_sphere(), SmoothConfig(iterations=3, lamb=0.6, mu=-0.5))
    assert err.value.code == "invalid_option"
