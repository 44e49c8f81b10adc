"""FKAConv-LSA-DC encoder (paper section 3.2.1, Figure 3).

stem: a fixed-kernel point convolution (cv0) + BN + ReLU, then five residual blocks. Each block:
1x1 reduce -> hybrid convolution ``sigma(alpha) * F_FKAConv + (1 - sigma(alpha)) * F_DC`` -> BN
ReLU -> local self-attention (residual) -> 1x1 expand + BN; shortcut (max-pooled over the
neighbourhood when the block subsamples, 1x1 when the widths differ); residual sum + ReLU.

All tensors are channels-last: features (B, N, C), positions (B, N, 3), neighbourhoods
(B, M, K, C). Neighbour indices come from ``models.nets.graph`` (computed outside the net).
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import torch
from jaxtyping import Float, Int
from torch import Tensor, nn

from models.nets.config import NetConfig
from models.nets.graph import EncoderGraph
from models.nets.layers import PointBatchNorm, SharedMLP, gather_points


class FKAConv(nn.Module):
    """Fixed-kernel point convolution of Boulch et al. (FKAConv, ACCV 2020), channels-last.

    For every centre, the K relative neighbour positions (scaled by the neighbourhood's radius)
    go through a small point-wise network with max-pooled context to a (K, S) matrix that
    projects the neighbours' features onto S kernel elements; a linear layer maps the (C_in*S)
    result to C_out. A learned distance weighting sigmoid(-a*d + b) damps far neighbours.
    """

    def __init__(self, c_in: int, c_out: int, kernel_size: int = 16):
        super().__init__()
        s = kernel_size
        self.kernel_size = s
        self.fc1 = nn.Linear(3, s)
        self.fc2 = nn.Linear(2 * s, s)
        self.fc3 = nn.Linear(2 * s, s)
        self.bn1 = PointBatchNorm(s)
        self.bn2 = PointBatchNorm(s)
        self.dist_a = nn.Parameter(torch.ones(()))
        self.dist_b = nn.Parameter(torch.ones(()))
        self.proj = nn.Linear(c_in * s, c_out, bias=False)

    def forward(
        self,
        neighbour_features: Float[Tensor, "B M K C_in"],
        relative_positions: Float[Tensor, "B M K 3"],
    ) -> Float[Tensor, "B M C_out"]:
        """neighbour_features (B, M, K, C_in) and their positions relative to each centre (B, M, K, 3)
        -> (B, M, C_out) features of the centres.
        """
        rel = relative_positions
        dist = rel.norm(dim=-1)  # (B, M, K)
        radius = dist.detach().amax(dim=-1, keepdim=True).clamp_min(1e-6)
        rel = rel / radius.unsqueeze(-1)
        dist = dist / radius
        m = torch.relu(self.bn1(self.fc1(rel)))  # (B, M, K, S)
        m = torch.cat([m, m.amax(dim=2, keepdim=True).expand_as(m)], dim=-1)
        m = torch.relu(self.bn2(self.fc2(m)))
        m = torch.cat([m, m.amax(dim=2, keepdim=True).expand_as(m)], dim=-1)
        m = torch.relu(self.fc3(m))
        w = torch.sigmoid(-self.dist_a * dist + self.dist_b)  # (B, M, K)
        w = w / (w.sum(dim=-1, keepdim=True) + 1e-6)  # sums to 1 over K: scale-free in K
        m = m * w.unsqueeze(-1)
        out = torch.einsum("bmkc,bmks->bmcs", neighbour_features, m)  # (B, M, C_in, S)
        return self.proj(out.flatten(2))


class DeformableConv(nn.Module):
    """Deformable point convolution: kernel scores from feature contrasts (paper eq. 1-2).

    ``S = softmax_K(MLP([x_c, x_n - x_c]))``: (B, M, K, S) scores, normalised over the K
    neighbours for each of the S kernel bases; ``Y = sum_i W_i (sum_n S_{n,i} x_n)`` with one
    learnable kernel W_i (C_in -> C_out) per basis, implemented as one linear over (C_in*S).
    """

    def __init__(self, c_in: int, c_out: int, kernel_size: int = 16):
        super().__init__()
        self.score = SharedMLP((2 * c_in, c_in, kernel_size))
        self.proj = nn.Linear(c_in * kernel_size, c_out, bias=False)

    def forward(
        self,
        neighbour_features: Float[Tensor, "B M K C_in"],
        centre_features: Float[Tensor, "B M C_in"],
    ) -> Float[Tensor, "B M C_out"]:
        """neighbour_features (B, M, K, C_in) and the centres' own features (B, M, C_in) -> (B, M, C_out)
        features of the centres.
        """
        xc = centre_features.unsqueeze(2).expand_as(neighbour_features)
        s = torch.softmax(self.score(torch.cat([xc, neighbour_features - xc], dim=-1)), dim=2)
        out = torch.einsum("bmkc,bmks->bmcs", neighbour_features, s)
        return self.proj(out.flatten(2))


class HybridConv(nn.Module):
    """``sigma(alpha) * FKAConv + (1 - sigma(alpha)) * DeformableConv``; FKAConv only if ``no_dc``."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, no_dc: bool = False):
        super().__init__()
        self.fka = FKAConv(c_in, c_out, kernel_size)
        self.dc = None if no_dc else DeformableConv(c_in, c_out, kernel_size)
        # sigma(0) = 0.5: both branches start with equal weight
        self.gate = None if no_dc else nn.Parameter(torch.zeros(()))

    def forward(
        self,
        features: Float[Tensor, "B N C_in"],
        positions: Float[Tensor, "B N 3"],
        centre_positions: Float[Tensor, "B M 3"],
        centre_features: Float[Tensor, "B M C_in"],
        neighbours: Int[Tensor, "B M K"],
    ) -> Float[Tensor, "B M C_out"]:
        """(B, M, C_out) features of the M centres, convolved over their K ``neighbours`` (indices into
        the N points of ``features`` and ``positions``).
        """
        nf = gather_points(features, neighbours)
        rel = gather_points(positions, neighbours) - centre_positions.unsqueeze(2)
        f = self.fka(nf, rel)
        if self.dc is None:
            return f
        assert self.gate is not None  # built together with self.dc
        g = torch.sigmoid(self.gate)
        return g * f + (1 - g) * self.dc(nf, centre_features)


class LocalSelfAttention(nn.Module):
    """``F + Proj(softmax(Q K^T / sqrt(d)) V)`` over each point's K neighbours (paper eq. 4).

    Q, K, V come from shared 1x1 layers (Q of the centre, K and V of its neighbours).
    """

    def __init__(self, channels: int):
        super().__init__()
        self.q = nn.Linear(channels, channels, bias=False)
        self.k = nn.Linear(channels, channels, bias=False)
        self.v = nn.Linear(channels, channels, bias=False)
        self.proj = nn.Linear(channels, channels)
        self.scale = 1.0 / math.sqrt(channels)

    def forward(
        self, features: Float[Tensor, "B M C"], neighbours: Int[Tensor, "B M K"]
    ) -> Float[Tensor, "B M C"]:
        """``features`` (B, M, C) plus their attention over each point's K ``neighbours`` (rows of ``features``)."""
        q = self.q(features)  # (B, M, C)
        # project first, gather second: K*M gathers of already-projected rows cost the same
        k = gather_points(self.k(features), neighbours)  # (B, M, K, C)
        v = gather_points(self.v(features), neighbours)
        att = torch.softmax((k * q.unsqueeze(2)).sum(-1) * self.scale, dim=-1)  # (B, M, K)
        return features + self.proj((att.unsqueeze(-1) * v).sum(dim=2))


class ResidualBlock(nn.Module):
    """One FKAConv-LSA-DC residual block: (B, N, C_in) at level i-1 -> (B, M, C_out) at level i."""

    def __init__(self, c_in: int, c_out: int, config: NetConfig):
        super().__init__()
        mid = c_out // 2
        self.reduce = SharedMLP((c_in, mid), norm=True, last_activation=True)
        self.conv = HybridConv(mid, mid, config.kernel_size, no_dc=config.no_dc)
        self.bn_conv = PointBatchNorm(mid)
        self.lsa = None if config.no_lsa else LocalSelfAttention(mid)
        self.expand = nn.Linear(mid, c_out, bias=False)
        self.bn_expand = PointBatchNorm(c_out)
        self.shortcut = (
            None
            if c_in == c_out
            else nn.Sequential(nn.Linear(c_in, c_out, bias=False), PointBatchNorm(c_out))
        )

    def forward(
        self,
        features: Float[Tensor, "B N C_in"],
        positions: Float[Tensor, "B N 3"],
        support: Int[Tensor, "B M"] | None,
        conv_neighbours: Int[Tensor, "B M K"],
        self_neighbours: Int[Tensor, "B M K"],
    ) -> tuple[Float[Tensor, "B M C_out"], Float[Tensor, "B M 3"]]:
        """(B, M, C_out) features and (B, M, 3) positions at level i from (B, N, C_in) at level i-1.

        support: (B, M) rows of level i-1 kept at level i, or None when the block does not pool (then
        M = N); conv_neighbours index level i-1, self_neighbours level i.
        """
        h = self.reduce(features)
        if support is None:
            centre_pos, centre_h = positions, h
        else:
            centre_pos, centre_h = gather_points(positions, support), gather_points(h, support)
        h = torch.relu(self.bn_conv(self.conv(h, positions, centre_pos, centre_h, conv_neighbours)))
        if self.lsa is not None:
            h = self.lsa(h, self_neighbours)
        h = self.bn_expand(self.expand(h))
        short = features
        if support is not None:
            # max-pool the shortcut over each kept point's neighbourhood in the previous level
            short = gather_points(features, conv_neighbours).amax(dim=2)
        if self.shortcut is not None:
            short = self.shortcut(short)
        return torch.relu(h + short), centre_pos


class Encoded(NamedTuple):
    """Encoder output.

    points: (B, M, 3) positions of the encoded (last-level) points
    features: (B, M, C) their latent features, C = config.latent_dim
    """

    points: Tensor
    features: Tensor


class FKAConvLSADCEncoder(nn.Module):
    """Stem + five residual blocks: points (B, N, 3) + graph -> Encoded (B, M, 3), (B, M, C)."""

    def __init__(self, config: NetConfig):
        super().__init__()
        self.config = config
        self.stem = FKAConv(3, config.stem_width, config.kernel_size)
        self.stem_bn = PointBatchNorm(config.stem_width)
        widths = (config.stem_width, *config.widths)
        self.blocks = nn.ModuleList(
            ResidualBlock(widths[i], widths[i + 1], config) for i in range(len(config.widths))
        )
        c = config.latent_dim
        self.global_fuse = nn.Linear(2 * c, c) if config.global_context else None
        # ReZero gate, 1e-3 at init (not 0, so gradients reach the branch from the first step): a
        # warm start from weights without the global branch starts almost unchanged, and Adam's
        # first steps cannot blow the latents up (a zero-initialised Linear alone moved them by
        # ~lr x |features| x 2C per step and undid the warm start)
        self.global_gate = nn.Parameter(torch.tensor(1e-3)) if config.global_context else None

    def forward(self, points: Float[Tensor, "B N 3"], graph: EncoderGraph) -> Encoded:
        """Encoded points and features of a batch of clouds (B, N, 3) in the unit sphere; ``graph`` must
        be collated (``collate_graphs``) and have one level per block plus the stem's.
        """
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"points must be (B, N, 3), got {tuple(points.shape)}")
        if len(graph.levels) != len(self.blocks) + 1:
            raise ValueError(
                f"graph has {len(graph.levels)} levels, the encoder needs {len(self.blocks) + 1}"
            )
        # the network gets collated graphs (collate_graphs), whose indices are tensors
        nb0 = cast(Tensor, graph.levels[0].conv_neighbours)
        rel = gather_points(points, nb0) - points.unsqueeze(2)
        # the stem convolves the coordinates themselves (unit sphere), so features know where they are
        x = torch.relu(self.stem_bn(self.stem(gather_points(points, nb0), rel)))
        pos = points
        for block, level in zip(self.blocks, graph.levels[1:]):
            x, pos = block(x, pos, level.support, level.conv_neighbours, level.self_neighbours)
        if self.global_fuse is not None:
            g = x.amax(dim=1, keepdim=True).expand_as(x)  # (B, M, C), order-invariant
            x = x + self.global_gate * self.global_fuse(torch.cat([x, g], dim=-1))
        return Encoded(pos, x)


__all__ = [
    "DeformableConv",
    "Encoded",
    "FKAConv",
    "FKAConvLSADCEncoder",
    "HybridConv",
    "LocalSelfAttention",
    "ResidualBlock",
]
