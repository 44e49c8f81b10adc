"""Classical surface reconstruction baselines (registered as methods in ``models.registry``).

Every comparison with the learned network runs them through the same loader, normaliser,
exporter and metrics (``models.pipeline``). Each receives a cloud in the unit sphere and returns
a mesh in that frame; those that need normals estimate them when the cloud has none.

- ``poisson``: screened Poisson, and ``poisson-hull`` clipped by the lines of sight (open3d)
- ``ball_pivoting``, ``alpha``: interpolating meshers (open3d)
- ``implicit``: the Hoppe signed distance of the oriented points, meshed by marching cubes
  (numpy only; also the anchor field of the learned methods and a tile provider)

The package imports none of them, so that importing one does not load open3d for the others.
"""
