"""Hyper-parameters of the occupancy network (paper section 3.2, Table 2) and named presets.

The structure is always the paper's (stem, five residual FKAConv-LSA-DC blocks, boundary-aware
multi-head interpolation decoder); widths, neighbour counts and heads are configuration so the
same code serves the full-size network and a light one that a 2-core CPU can train.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from models.errors import UnknownComponent


@dataclass(frozen=True)
class NetConfig:
    """Occupancy network configuration (frozen; stored inside every checkpoint)."""

    stem_width: int = 32
    """channels of the initial point convolution (cv0 + BN + ReLU)"""
    widths: tuple[int, ...] = (32, 64, 128, 256, 256)
    """output channels of the five residual blocks (paper: latent widths 32/64/128/256)"""
    sample_ratios: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0)
    """fraction of the previous level's points each block keeps (1.0: no pooling); FPS picks them"""
    neighbours: int = 16
    """K, neighbours of every encoder point convolution and local self-attention"""
    kernel_size: int = 16
    """kernel bases of the fixed-kernel (FKAConv) and deformable convolutions"""
    decoder_k: int = 64
    """encoded points interpolated per query"""
    heads: int = 4
    """heads H of the boundary-aware interpolation"""
    ba_alpha_init: float = 1.0
    """initial value of the boundary-aware scalar alpha (paper: 1.0)"""
    input_points: int = 3000
    """points the network is trained on; inference resamples to this count by FPS"""
    no_dc: bool = False
    """ablation: no deformable convolution and no gate (FKAConv only)"""
    no_lsa: bool = False
    """ablation: no local self-attention"""
    no_ba: bool = False
    """ablation: no boundary-aware modulation (alpha and u_h removed)"""
    offset_scale: float = 1.0
    """the decoder multiplies the query offsets ``q - p`` by this before its first layer. In the
    unit sphere those offsets are ~0.01-0.3 while the latent features are O(1), so at 1.0 the
    first layer barely sees where the query lies relative to its neighbours until its offset
    weights have grown by an order of magnitude. 1.0 only for weights trained before it existed."""
    global_context: bool = False
    """fuse a global max-pooled feature into every encoded point (the paper's "global max
    pooling ... encodes both global context and local detail", section 3.2.1); without it
    each latent sees only a few neighbourhood hops and cannot tell inside from outside far
    from the surface. False only for weights trained before it existed."""

    def __post_init__(self) -> None:
        if len(self.widths) != len(self.sample_ratios):
            raise ValueError("widths and sample_ratios must have one entry per residual block")
        if not all(0.0 < r <= 1.0 for r in self.sample_ratios):
            raise ValueError("sample_ratios must lie in (0, 1]")
        if any(w % 2 for w in self.widths):
            raise ValueError("block widths must be even (the blocks work at half width inside)")

    @property
    def latent_dim(self) -> int:
        """Channels of the encoded points handed to the decoder"""
        return self.widths[-1]

    def level_sizes(self, n_points: int) -> tuple[int, ...]:
        """Points at each level for ``n_points`` inputs: (N, M_1, ..., M_5)."""
        sizes = [n_points]
        for r in self.sample_ratios:
            sizes.append(max(1, round(sizes[-1] * r)))
        return tuple(sizes)

    def to_dict(self) -> dict:
        """The fields as a JSON-ready dict (tuples become lists in JSON)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> NetConfig:
        """The config a ``to_dict`` dict describes (its lists read back as tuples)."""
        d = dict(d)
        for key in ("widths", "sample_ratios"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)


#: decoder offset scale of the presets: brings the offsets of near-surface queries to unit
#: spread (measured on training batches, docs/training.md "Offset scale")
OFFSET_SCALE = 10.0

NET_PRESETS: dict[str, NetConfig] = {
    # Table 2 of the paper: 3000 points, full-resolution blocks, k=64, 4 heads
    "paper": NetConfig(global_context=True, offset_scale=OFFSET_SCALE),
    # same structure, a CPU budget: narrower, last two blocks at N/4, k=32, 2 heads
    "light": NetConfig(
        stem_width=16,
        widths=(16, 32, 32, 64, 128),
        sample_ratios=(1.0, 1.0, 1.0, 0.25, 1.0),
        decoder_k=32,
        heads=2,
        input_points=2048,
        global_context=True,
        offset_scale=OFFSET_SCALE,
    ),
    # for unit tests: tiny and fast
    "tiny": NetConfig(
        stem_width=8,
        widths=(8, 8, 16, 16, 16),
        sample_ratios=(1.0, 1.0, 0.5, 1.0, 1.0),
        neighbours=8,
        kernel_size=4,
        decoder_k=8,
        heads=2,
        input_points=256,
        global_context=True,
        offset_scale=OFFSET_SCALE,
    ),
    # tiny's structure, a little wider: enough capacity to memorise one shape quickly (the
    # overfit check of tests/models/train/test_overfit.py and bench/offset_scale.py)
    "overfit": NetConfig(
        stem_width=16,
        widths=(16, 16, 32, 32, 32),
        sample_ratios=(1.0, 1.0, 0.5, 1.0, 1.0),
        neighbours=8,
        kernel_size=8,
        decoder_k=16,
        heads=2,
        input_points=512,
        global_context=True,
        offset_scale=OFFSET_SCALE,
    ),
}


def get_net_config(name: str) -> NetConfig:
    """The preset ``name``; UnknownComponent lists the valid ones."""
    try:
        return NET_PRESETS[name]
    except KeyError:
        raise UnknownComponent("network preset", name, list(NET_PRESETS)) from None


__all__ = ["NET_PRESETS", "NetConfig", "get_net_config"]
