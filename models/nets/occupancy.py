"""The occupancy network: FKAConv-LSA-DC encoder + boundary-aware decoder, and a registry."""

from __future__ import annotations

from jaxtyping import Float, Int
from torch import Tensor, nn

from models.errors import UnknownComponent
from models.nets.config import NetConfig
from models.nets.decoder import BoundaryAwareDecoder
from models.nets.encoder import Encoded, FKAConvLSADCEncoder
from models.nets.graph import EncoderGraph


class OccupancyNetwork(nn.Module):
    """points (B, N, 3) unit sphere + graph, queries (B, Q, 3) + their neighbours -> logits (B, Q).

    ``encode`` once per cloud, then ``decode`` any number of query chunks (inference); the
    neighbour indices of the queries refer to ``Encoded.points`` (see models.nets.graph).
    """

    def __init__(self, config: NetConfig):
        super().__init__()
        self.config = config
        self.encoder = FKAConvLSADCEncoder(config)
        self.decoder = BoundaryAwareDecoder(config)

    def encode(self, points: Float[Tensor, "B N 3"], graph: EncoderGraph) -> Encoded:
        """The encoded points and their latent features for a batch of clouds (B, N, 3) in the unit sphere."""
        return self.encoder(points, graph)

    def decode(
        self, encoded: Encoded, queries: Float[Tensor, "B Q 3"], neighbours: Int[Tensor, "B Q k"]
    ) -> Float[Tensor, "B Q"]:
        """(B, Q) occupancy logits at ``queries`` (B, Q, 3), interpolated from their ``neighbours``
        (B, Q, k) among ``encoded.points``.
        """
        return self.decoder(encoded, queries, neighbours)

    def forward(
        self,
        points: Float[Tensor, "B N 3"],
        graph: EncoderGraph,
        queries: Float[Tensor, "B Q 3"],
        query_neighbours: Int[Tensor, "B Q k"],
    ) -> Float[Tensor, "B Q"]:
        """(B, Q) occupancy logits: ``decode(encode(points, graph), queries, query_neighbours)``."""
        return self.decode(self.encode(points, graph), queries, query_neighbours)


#: network architectures by name (one today; a variant is a new entry, never an if-chain)
NETWORKS: dict[str, type[OccupancyNetwork]] = {"c2r3d-occupancy": OccupancyNetwork}


def build_network(name: str, config: NetConfig) -> OccupancyNetwork:
    """``NETWORKS[name](config)``; UnknownComponent for a bad name."""
    try:
        cls = NETWORKS[name]
    except KeyError:
        raise UnknownComponent("network", name, list(NETWORKS)) from None
    return cls(config)


def count_parameters(module: nn.Module) -> int:
    """Scalar parameters in ``module`` (trainable or not)."""
    return sum(p.numel() for p in module.parameters())


__all__ = ["NETWORKS", "OccupancyNetwork", "build_network", "count_parameters"]
