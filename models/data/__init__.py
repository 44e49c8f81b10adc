"""Synthetic industrial parts, a virtual tripod laser scanner, and the dataset shards built from them.

- ``parts``: ``FAMILIES`` (16 CSG part families, parameters with documented ranges) and
  ``make_part(family, seed) -> trimesh.Trimesh`` (mm, watertight, one body, resting on z = 0)
- ``scanner``: ``SCANNER_PRESETS``, ``ScannerConfig``, ``scan_mesh`` / ``scan_mesh_detailed``
- ``sampling``: ``surface_samples``, ``occupancy_samples`` (ONet/POCO-style), ``inside``
- ``dataset``: shard format, ``load_part(path) -> PartSample``
- ``generate``: ``python -m models.data.generate --split train|val|test --count N --out DIR``

Submodules are imported on use (``from models.data.parts import make_part``) so that importing
``models.data`` stays free of manifold3d and embree for callers that only read shards.
"""
