"""The networks and what feeds them: the occupancy network (encoder, decoder, neighbourhood
graphs, configs), the completion network, the grid prior, and the scan-anchoring and
support-plane fields wrapped around their output.
"""
