"""Whole-cell scans and large assets: region of interest, scene clean-up, object separation,
per-object and tiled reconstruction.

- ``region``: ``Box`` (axis-aligned or oriented) and ``Ball`` keep-regions, ``apply_region``;
- ``cleanup``: RANSAC floor/wall removal, statistical/radius outliers, far-from-scanner points;
- ``cluster``: voxel DBSCAN-style clustering into ``SceneObject`` records;
- ``run``: ``SceneConfig`` (mode single | largest | all) and the pipeline's scene path;
- ``tiling``: ``TilingConfig``, ``plan_tiles`` (pre-flight), ``tiled_mesh`` over any occupancy provider;
- ``implicit``: the Hoppe occupancy (method ``implicit-hoppe``), the classical provider;
- ``providers``: method name -> occupancy provider, the pipeline's tiled path;
- ``export``: ``objects/NN/mesh.*`` and ``scene.glb``.
"""

from models.scene.cleanup import SceneCleanConfig, SceneCleanReport, clean_scene
from models.scene.cluster import ClusterConfig, SceneObject, segment_objects
from models.scene.region import Ball, Box, apply_region
from models.scene.run import SCENE_MODES, ObjectResult, SceneConfig
from models.scene.tiling import OccupancyProvider, TilePlan, TilingConfig, plan_tiles, tiled_mesh

__all__ = [
    "SCENE_MODES",
    "Ball",
    "Box",
    "ClusterConfig",
    "ObjectResult",
    "OccupancyProvider",
    "SceneCleanConfig",
    "SceneCleanReport",
    "SceneConfig",
    "SceneObject",
    "TilePlan",
    "TilingConfig",
    "apply_region",
    "clean_scene",
    "plan_tiles",
    "segment_objects",
    "tiled_mesh",
]
