"""Stage 1 of C2R3D: point-cloud completion around the network in ``models.nets.completion``.

``data``: partial -> complete training pairs from the synthetic shards; ``complete``: inference
(merge of observed and inferred points, coverage estimate); ``provenance``: observed / inferred
flags on mesh vertices; ``method``: the two-stage ``c2r3d`` method (registered in ``models.registry``).
"""
