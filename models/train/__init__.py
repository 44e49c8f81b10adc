"""Training loops, data streams and weight export of the networks in ``models.nets``
(occupancy network, completion network, grid prior); each trains as ``python -m`` on a CPU.
"""
