import numpy as np
import pytest
import trimesh

from models.structures import Mesh


@pytest.fixture(scope="module")
def unit_sphere() -> Mesh:
    return Mesh.from_trimesh(trimesh.creation.icosphere(subdivisions=4))


def box(lo, hi) -> Mesh:
    return Mesh.from_trimesh(trimesh.creation.box(bounds=np.array([lo, hi], dtype=float)))
