from importlib import metadata

from models.versions import RESULT_LIBRARIES, library_versions


def test_library_versions_reports_installed_versions_and_none_for_missing():
    versions = library_versions(("numpy", "no-such-distribution-c2r3d"))
    assert versions["numpy"] == metadata.version("numpy")
    assert versions["no-such-distribution-c2r3d"] is None


def test_result_libraries_cover_the_csg_mesh_and_network_libraries():
    assert {"manifold3d", "trimesh", "open3d", "numpy", "torch"} <= set(RESULT_LIBRARIES)
