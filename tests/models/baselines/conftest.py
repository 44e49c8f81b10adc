"""Synthetic clouds sampled from trimesh primitives, in the unit sphere as methods receive them."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from models.structures import Mesh, PointCloud


def sampled(mesh: trimesh.Trimesh, n: int, seed: int = 0, normals: bool = True) -> PointCloud:
    points, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return PointCloud(
        points=points.astype(np.float32),
        normals=mesh.face_normals[face].astype(np.float32) if normals else None,
    )


@pytest.fixture(scope="session")
def sphere() -> trimesh.Trimesh:
    """Unit sphere, radius 1 (already normalised)"""
    return trimesh.creation.icosphere(subdivisions=5)


@pytest.fixture(scope="session")
def box() -> trimesh.Trimesh:
    """Box 1.2 x 0.8 x 0.5 centred at the origin (half-diagonal 0.76, inside the unit sphere)"""
    return trimesh.creation.box((1.2, 0.8, 0.5))


@pytest.fixture(scope="session")
def sphere_cloud(sphere) -> PointCloud:
    return sampled(sphere, 20_000)


@pytest.fixture(scope="session")
def box_cloud(box) -> PointCloud:
    return sampled(box, 20_000)


def as_mesh(mesh: trimesh.Trimesh) -> Mesh:
    return Mesh.from_trimesh(mesh)
