"""Whole-cell scans and large assets: region of interest, scene clean-up, object separation,
per-object and tiled reconstruction. The scene layer is the outer one: ``models.reconstruct``
hands a scan here when it asks for a region or clean-up, and each object goes through the
per-object pipeline (``models.pipeline.reconstruct_object``), which imports nothing back from
``run``.

- ``config``: ``SceneConfig`` (mode single | largest | all);
- ``region``: ``Box`` (axis-aligned or oriented) and ``Ball`` keep-regions, ``apply_region``;
- ``cleanup``: RANSAC floor/wall removal, statistical/radius outliers, far-from-scanner points;
- ``cluster``: voxel DBSCAN-style clustering into ``SceneObject`` records;
- ``run``: the scene path: region, clean-up, objects, one reconstruction per object;
- ``tiling``: ``TilingConfig``, ``plan_tiles`` (pre-flight), ``tiled_mesh`` over any occupancy provider;
- ``providers``: method name -> occupancy provider, the pipeline's tiled path;
- ``export``: ``objects/NN/mesh.*`` and ``scene.glb``.

The package imports none of them, so that a module can use one without loading the rest.
"""
