"""The geometry and network core of C2R3D: scan I/O, preprocessing, reconstruction methods,
meshing, metrics and export.

Pure computation on numpy arrays and torch tensors: it imports no web, queue or database code,
so the API (``service``) and the worker (``worker``) build on it and never the other way round.
"""
