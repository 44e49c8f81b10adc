"""Boundary-aware multi-head interpolation decoder (paper section 3.2.2, Figure 4).

For a query q and its k nearest encoded points p_k (indices computed outside the net):
``z = MLP([z_p, s * (q - p)])`` (s = ``NetConfig.offset_scale``, a fixed constant; three
shared 1x1 layers, ReLU); per head h,
``s_h = softmax_k(w_h . z) * (1 + alpha * sigmoid(u_h . z))`` with alpha initialised to 1.0;
``z_q = sum_h sum_k s_h * z``; occupancy ``sigmoid(D(z_q))`` with D three 1x1 layers.
``no_ba`` removes alpha and u_h (plain multi-head softmax interpolation).
"""

from __future__ import annotations

from typing import cast

import torch
from jaxtyping import Float, Int
from torch import Tensor, nn
from torch.nn import functional as F

from models.nets.config import NetConfig
from models.nets.encoder import Encoded
from models.nets.layers import SharedMLP, gather_points


class BoundaryAwareDecoder(nn.Module):
    """(Encoded, queries (B, Q, 3), neighbours (B, Q, k)) -> occupancy logits (B, Q)."""

    def __init__(self, config: NetConfig):
        super().__init__()
        c = config.latent_dim
        self.relative = SharedMLP((c + 3, c, c, c), last_activation=True)
        self.w = nn.Linear(c, config.heads, bias=False)
        self.u = None if config.no_ba else nn.Linear(c, config.heads)
        self.alpha = None if config.no_ba else nn.Parameter(torch.tensor(float(config.ba_alpha_init)))
        self.head = SharedMLP((c, c, c, 1))
        self.offset_scale = float(config.offset_scale)

    def forward(
        self,
        encoded: Encoded,
        queries: Float[Tensor, "B Q 3"],
        neighbours: Int[Tensor, "B Q k"],
    ) -> Float[Tensor, "B Q"]:
        """Logits (apply ``torch.sigmoid`` for occupancy in (0, 1); training uses BCE-with-logits)."""
        if queries.ndim != 3 or queries.shape[-1] != 3:
            raise ValueError(f"queries must be (B, Q, 3), got {tuple(queries.shape)}")
        offset = queries.unsqueeze(2) - gather_points(encoded.points, neighbours)  # (B, Q, k, 3)
        z = self._relative(encoded.features, neighbours, offset * self.offset_scale)  # (B, Q, k, C)
        s = torch.softmax(self.w(z), dim=2)  # (B, Q, k, H), normalised over the k neighbours
        if self.u is not None:
            assert self.alpha is not None  # built together with self.u
            s = s * (1 + self.alpha * torch.sigmoid(self.u(z)))
        zq = torch.einsum("bqkh,bqkc->bqc", s, z)  # sum over heads and neighbours
        return self.head(zq).squeeze(-1)

    def _relative(
        self,
        features: Float[Tensor, "B N C"],
        neighbours: Int[Tensor, "B Q k"],
        offset: Float[Tensor, "B Q k 3"],
    ) -> Float[Tensor, "B Q k C"]:
        """``self.relative(cat([gather(features), offset]))``, with its first layer split in two.

        The first layer is linear in the concatenation, ``W [z_p; d] + b = (W_z z_p + b) + W_d d``,
        so ``W_z z_p + b`` is computed once per encoded point and gathered, instead of once per
        (query, neighbour) pair: the widest matrix product of the decoder shrinks from
        Q*k*(C+3)*C to N*C*C + Q*k*3*C, and the (B, Q, k, C + 3) concatenation is never built.
        Same parameters (and state-dict keys) as the plain form, same values up to rounding.
        """
        # SharedMLP always starts with a Linear layer
        first, rest = cast(nn.Linear, self.relative.net[0]), self.relative.net[1:]
        c = features.shape[-1]
        per_point = F.linear(features, first.weight[:, :c], first.bias)  # (B, N, C)
        z = gather_points(per_point, neighbours) + F.linear(offset, first.weight[:, c:])
        return rest(z)


__all__ = ["BoundaryAwareDecoder"]
