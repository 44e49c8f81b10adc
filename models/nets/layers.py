"""Shared building blocks of the networks: channels-last MLPs, batch norm over points, gathers.

Every tensor here is channels-last, ``(..., C)``: point sets are ``(B, N, C)``, neighbourhoods
``(B, M, K, C)``. Linear layers act on the last axis, which is exactly a shared 1x1 convolution,
so no module ever transposes to ``(B, C, N)``.
"""

from __future__ import annotations

import torch
from jaxtyping import Float, Int
from torch import Tensor, nn


def gather_points(x: Float[Tensor, "B N C"], idx: Int[Tensor, "B ..."]) -> Float[Tensor, "B ... C"]:
    """Rows of ``x`` picked per batch: ``out[b, i..., :] = x[b, idx[b, i...], :]``.

    x: (B, N, C); idx: (B, M) or (B, M, K) int64 in [0, N). Returns (B, M, C) or (B, M, K, C).
    """
    if x.ndim != 3 or idx.shape[0] != x.shape[0]:
        raise ValueError(f"gather_points: x must be (B, N, C) and idx (B, ...), got {x.shape} / {idx.shape}")
    b, _, c = x.shape
    flat = idx.reshape(b, -1)
    out = torch.gather(x, 1, flat.unsqueeze(-1).expand(b, flat.shape[1], c))
    return out.reshape(*idx.shape, c)


class PointBatchNorm(nn.Module):
    """BatchNorm1d over every point (and neighbour) of a channels-last tensor ``(..., C)``."""

    def __init__(self, channels: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(channels)

    def forward(self, x: Float[Tensor, "... C"]) -> Float[Tensor, "... C"]:
        """``x`` normalised per channel over every leading position, same shape."""
        shape = x.shape
        return self.bn(x.reshape(-1, shape[-1])).reshape(shape)


class SharedMLP(nn.Module):
    """A stack of shared 1x1 layers on the last axis: ``(..., C_in) -> (..., C_out)``.

    channels: (C_in, C_1, ..., C_out). Hidden layers are Linear (+ BatchNorm) + ReLU; the last
    layer is plain Linear unless ``last_activation`` (then it also gets norm + ReLU).
    """

    def __init__(self, channels: tuple[int, ...], *, norm: bool = False, last_activation: bool = False):
        super().__init__()
        if len(channels) < 2:
            raise ValueError("SharedMLP needs at least (C_in, C_out)")
        layers: list[nn.Module] = []
        n = len(channels) - 1
        for i in range(n):
            act = i < n - 1 or last_activation
            layers.append(nn.Linear(channels[i], channels[i + 1], bias=not (act and norm)))
            if act:
                if norm:
                    layers.append(PointBatchNorm(channels[i + 1]))
                layers.append(nn.ReLU(inplace=True))
        self.net = nn.Sequential(*layers)

    def forward(self, x: Float[Tensor, "... C_in"]) -> Float[Tensor, "... C_out"]:
        """The stack applied to the last axis of ``x``."""
        return self.net(x)


__all__ = ["PointBatchNorm", "SharedMLP", "gather_points"]
