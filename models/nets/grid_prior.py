"""The grid prior: a learned occupancy field that a 2-core CPU trains and decodes quickly.

The oriented points (and the scanners' lines of sight, where the scan has poses) are rasterised
into a dense ``R^3`` grid over the meshing box ``[-h, h]^3`` of the unit sphere; a small 3-D U-Net
turns that grid into a feature grid; a query's occupancy logit is a small MLP of the features
trilinearly sampled at the query (full and half resolution) and of two local terms measured at
the query itself: the smoothed Hoppe signed distance of the scan, the distance to its nearest
point and the signed distance to its bounding box. Grid encoders that decode by trilinear lookup are what Convolutional Occupancy
Networks (grid variant) and IF-Net use; the known / seen-empty input channels are 3D-EPN's.

The local terms are what keep the result on the scan where the scan saw the surface (the
Hoppe distance puts the zero crossing on the points at sub-cell precision); the grid features
decide how far to trust it under noise and fill in what the scanners missed.

Input channels per cell (``GRID_CHANNELS``), all dimensionless:

- ``count``: points in the cell over the mean count of occupied cells, clipped to 4;
- ``occupied``: 1 where the cell holds a point;
- ``normal_x/y/z``: mean outward normal of the cell's points (0 where empty);
- ``hoppe``: Hoppe signed distance at the cell centre in cells, clipped to +-``clip``;
- ``distance``: distance from the cell centre to the nearest point in cells, clipped to ``clip``;
- ``box``: signed distance to the points' bounding box grown by one point spacing (negative
  inside), in cells, clipped to +-``clip`` (``implicit-hoppe`` intersects its field with that box;
  here it is evidence, since a learned prior must also fill in beyond it, behind a one-sided scan);
- ``free``: a scanner looked through the cell centre; ``near``: the centre lies in a seen
  depth bin's band; ``posed``: 1 everywhere when lines of sight were given (0: unknown, not free);
  ``behind``: the centre lies behind a return along some scanner's line of sight (occluded by the
  seen surface, not seen empty by any scanner). With poses, ``posed - free - near - behind`` is the
  space no scanner looked towards; without poses all four are 0;
- ``mirrored``: 1 where the cell holds a point of the scan mirrored about its symmetry planes
  (``models.preprocess.symmetry``: planes the seen surface supports and the seen-empty space does
  not contradict; mirrored points a scanner saw empty dropped), 0 everywhere without a plane;
- ``mirror_hoppe``: the Hoppe signed distance of the scan and its mirror image together, in
  cells, clipped (equal to ``hoppe`` without a plane): what the symmetry says is inside.

The symmetry channels are computed only for networks that read them (``input_channels`` above
``SOLID_CHANNELS``); older releases read a prefix of the channels and get zeros there.

The U-Net's coarsest level is also pooled over the whole grid into one global code, broadcast back
into the decoder level: closing a part needs to know its whole seen extent, which a few 3x3x3
convolutions at a coarse level do not span.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from jaxtyping import Float
from torch import nn

from models.errors import UnknownComponent
from models.ops.hoppe import hoppe_distance
from models.ops.knn import KnnIndex

GRID_CHANNELS = (
    "count",
    "occupied",
    "normal_x",
    "normal_y",
    "normal_z",
    "hoppe",
    "distance",
    "box",
    "free",
    "near",
    "posed",
    "behind",
    "mirrored",
    "mirror_hoppe",
)
#: the channels of the first release of the prior (weights with ``input_channels`` of 11)
LEGACY_CHANNELS = 11
#: the channels of the solid release (no symmetry cue)
SOLID_CHANNELS = 12
#: per-query local terms fed to the decoder beside the sampled features
QUERY_TERMS = ("hoppe", "distance", "box")


@dataclass(frozen=True)
class GridPriorConfig:
    """Grid prior hyper-parameters (stored inside every checkpoint)."""

    resolution: int = 32
    """input grid cells per axis"""
    half_extent: float = 1.05
    """the grid spans [-half_extent, half_extent]^3 of the unit sphere (the meshing box)"""
    widths: tuple[int, int, int] = (16, 32, 64)
    """U-Net channels at full, half and quarter resolution"""
    hidden: int = 64
    """decoder MLP width"""
    clip: float = 3.0
    """local distance terms are measured in cells and clipped to this"""
    hoppe_k: int = 12
    """nearest points of the Hoppe distance"""
    hoppe_bandwidth: float = 2.0
    """Gaussian weight radius of the Hoppe distance, in point spacings"""
    input_channels: int = SOLID_CHANNELS
    """the first this many of ``GRID_CHANNELS`` are the network's input (``len(GRID_CHANNELS)``:
    the symmetry channels too)"""
    global_context: bool = True
    """pool the coarsest level into a global code fed back into the decoder level"""

    @property
    def cell(self) -> float:
        """Edge length of one input grid cell in unit-sphere units."""
        return 2.0 * self.half_extent / self.resolution

    def to_dict(self) -> dict:
        """The fields as a JSON-ready dict (the form stored inside a checkpoint)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> GridPriorConfig:
        """The config a ``to_dict`` dict describes (``widths`` read back as a tuple)."""
        d = dict(d)
        d["widths"] = tuple(d["widths"])
        # records written before these fields existed describe the first release's network
        d.setdefault("input_channels", LEGACY_CHANNELS)
        d.setdefault("global_context", False)
        return cls(**d)


#: candidate sizes (``bench.train_sweep --net grid-prior`` measures them); tiny: for tests
GRID_PRESETS: dict[str, GridPriorConfig] = {
    "small": GridPriorConfig(),
    "tiny": GridPriorConfig(resolution=16, widths=(4, 8, 8), hidden=16),
    "fine": GridPriorConfig(resolution=48),
    "wide": GridPriorConfig(widths=(32, 64, 128), hidden=96),
    # with the mirror-symmetry channels (no shipped release reads them)
    "small-symmetry": GridPriorConfig(input_channels=len(GRID_CHANNELS)),
}


def get_grid_config(name: str) -> GridPriorConfig:
    """The preset ``name`` of ``GRID_PRESETS``; UnknownComponent for an unknown name."""
    if name not in GRID_PRESETS:
        raise UnknownComponent("grid prior preset", name, list(GRID_PRESETS))
    return GRID_PRESETS[name]


class LocalTerms:
    """The scan's local geometry at any query: smoothed Hoppe signed distance (negative inside,
    normals outward), nearest-point distance and signed distance to the points' bounding box
    grown by one spacing, all in the unit sphere's units.

    points: (N, 3) float32 unit sphere; normals: (N, 3) outward unit normals.
    """

    def __init__(
        self, points: Float[np.ndarray, "N 3"], normals: Float[np.ndarray, "N 3"], k: int, bandwidth: float
    ):
        self.points = np.ascontiguousarray(points, dtype=np.float32)
        self.normals = np.ascontiguousarray(normals, dtype=np.float32)
        self.index = KnnIndex(self.points)
        self.k = min(k, len(self.points))
        sample = self.points[:: max(1, len(self.points) // 20_000)]
        spacing = max(float(np.median(self.index.query(sample, min(2, len(self.points))).dists[:, -1])), 1e-6)
        self.spacing = spacing
        self.h2 = (bandwidth * spacing) ** 2
        lo, hi = self.points.min(axis=0), self.points.max(axis=0)
        self.box_centre, self.box_half = (lo + hi) / 2, (hi - lo) / 2 + spacing

    def __call__(self, query: Float[np.ndarray, "M 3"]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Query (M, 3) -> (hoppe (M,), distance (M,), box (M,)) float32."""
        q = np.ascontiguousarray(query, dtype=np.float32)
        hoppe, res = hoppe_distance(self.index, self.normals, q, self.k, self.h2)
        box = (np.abs(q - self.box_centre) - self.box_half).max(axis=1)
        return hoppe.astype(np.float32), res.dists[:, 0].astype(np.float32), box.astype(np.float32)


def query_terms(terms: LocalTerms, query: np.ndarray, config: GridPriorConfig) -> np.ndarray:
    """(M, 3) unit-sphere queries -> (M, len(QUERY_TERMS)) float32 decoder terms in cells, clipped."""
    hoppe, dist, box = terms(query)
    c, clip = config.cell, config.clip
    return np.stack(
        [np.clip(hoppe / c, -clip, clip), np.clip(dist / c, 0.0, clip), np.clip(box / c, -clip, clip)], axis=1
    ).astype(np.float32)


def cell_centres(config: GridPriorConfig) -> np.ndarray:
    """(R^3, 3) float32 cell centres, index order (x, y, z) with z fastest."""
    r, h = config.resolution, config.half_extent
    axis = -h + (np.arange(r) + 0.5) * config.cell
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)


def grid_inputs(
    points: Float[np.ndarray, "N 3"],
    normals: Float[np.ndarray, "N 3"],
    sight=None,
    config: GridPriorConfig = GridPriorConfig(),
    terms: LocalTerms | None = None,
) -> np.ndarray:
    """Rasterise one scan: points (N, 3) unit sphere with outward normals, optional
    ``models.preprocess.sight.SightLines`` -> (C, R, R, R) float32 with C = len(GRID_CHANNELS),
    axes (channel, x, y, z).
    """
    r = config.resolution
    p = np.asarray(points, dtype=np.float32)
    n = np.asarray(normals, dtype=np.float32)
    ijk = np.clip(((p + config.half_extent) / config.cell).astype(np.int64), 0, r - 1)
    flat = (ijk[:, 0] * r + ijk[:, 1]) * r + ijk[:, 2]
    count = np.bincount(flat, minlength=r**3).astype(np.float32)
    occupied = count > 0
    out = np.zeros((len(GRID_CHANNELS), r**3), dtype=np.float32)
    out[0] = np.clip(count / max(float(count[occupied].mean()), 1e-6), 0.0, 4.0)
    out[1] = occupied
    for a in range(3):
        out[2 + a] = np.bincount(flat, weights=n[:, a], minlength=r**3) / np.maximum(count, 1.0)
    terms = terms or LocalTerms(p, n, config.hoppe_k, config.hoppe_bandwidth)
    centres = cell_centres(config)
    first = GRID_CHANNELS.index("hoppe")
    out[first : first + len(QUERY_TERMS)] = query_terms(terms, centres, config).T
    if sight is not None:
        from models.preprocess.sight import BEHIND, FREE, NEAR

        label = sight.classify(centres)
        out[GRID_CHANNELS.index("free")] = label == FREE
        out[GRID_CHANNELS.index("near")] = label == NEAR
        out[GRID_CHANNELS.index("posed")] = 1.0
        out[GRID_CHANNELS.index("behind")] = label == BEHIND
    if config.input_channels > SOLID_CHANNELS:
        out[SOLID_CHANNELS:] = symmetry_channels(p, n, sight, config, terms, centres, out[first])
    return out.reshape(len(GRID_CHANNELS), r, r, r)


def scan_mirror_image(
    points: np.ndarray, normals: np.ndarray, sight, config: GridPriorConfig, terms: LocalTerms
):
    """The scan's mirror planes and its mirror image as the symmetry channels see them: planes found
    with a tolerance of half a cell (at least two point spacings) and checked against ``sight``'s
    free space -> (planes, (M, 3) points, (M, 3) normals), mirrored points a scanner saw empty dropped.
    """
    from models.preprocess.symmetry import find_mirror_planes, mirrored_points

    free_test = sight.free if sight is not None else None
    tolerance = max(0.5 * config.cell, 2.0 * terms.spacing)
    planes = find_mirror_planes(points, normals, tolerance, free_test)
    return (planes, *mirrored_points(points, normals, planes, free_test))


def symmetry_channels(
    points: np.ndarray,
    normals: np.ndarray,
    sight,
    config: GridPriorConfig,
    terms: LocalTerms,
    centres: np.ndarray,
    hoppe: np.ndarray,
) -> np.ndarray:
    """(2, R^3) float32: the ``mirrored`` and ``mirror_hoppe`` channels of one scan (module
    docstring); ``hoppe``: (R^3,) the scan's own ``hoppe`` channel, what ``mirror_hoppe`` is without
    a mirror image.
    """
    r, c, clip = config.resolution, config.cell, config.clip
    out = np.zeros((2, r**3), dtype=np.float32)
    out[1] = hoppe
    _, mp, mn = scan_mirror_image(points, normals, sight, config, terms)
    inside = (np.abs(mp) < config.half_extent).all(axis=1)
    mp, mn = mp[inside], mn[inside]
    if len(mp) == 0:
        return out
    ijk = np.clip(((mp + config.half_extent) / c).astype(np.int64), 0, r - 1)
    out[0, (ijk[:, 0] * r + ijk[:, 1]) * r + ijk[:, 2]] = 1.0
    both = LocalTerms(
        np.concatenate([points, mp]), np.concatenate([normals, mn]), config.hoppe_k, config.hoppe_bandwidth
    )
    out[1] = np.clip(both(centres)[0] / c, -clip, clip)
    return out


def _conv(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv3d(c_in, c_out, 3, padding=1),
        nn.GroupNorm(4 if c_out % 4 == 0 else 1, c_out),
        nn.ReLU(inplace=True),
    )


def _block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(*_conv(c_in, c_out), *_conv(c_out, c_out))


class GridPriorNet(nn.Module):
    """grid (B, C, R, R, R) + queries (B, M, 3) unit sphere + terms (B, M, T) -> logits (B, M),
    C = len(GRID_CHANNELS), T = len(QUERY_TERMS).
    """

    def __init__(self, config: GridPriorConfig = GridPriorConfig()):
        super().__init__()
        self.config = config
        c0, c1, c2 = config.widths
        # one convolution at full resolution: it is where a CPU spends its time; context comes
        # from the half- and quarter-resolution levels
        self.enc0 = _conv(config.input_channels, c0)
        self.enc1 = _block(c0, c1)
        self.enc2 = _block(c1, c2)
        self.dec1 = _conv(c2 + c1 + (c2 if config.global_context else 0), c1)
        self.head = nn.Sequential(
            nn.Linear(c0 + c1 + len(QUERY_TERMS), config.hidden),
            nn.ReLU(inplace=True),
            nn.Linear(config.hidden, config.hidden),
            nn.ReLU(inplace=True),
            nn.Linear(config.hidden, 1),
        )

    def encode(self, grid: Float[torch.Tensor, "B C R R R"]) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (full (B, c0, R, R, R), half (B, c1, R/2, R/2, R/2)) feature grids; ``grid`` may
        carry more channels than the network takes (the first ``config.input_channels`` are read).
        """
        e0 = self.enc0(grid[:, : self.config.input_channels])
        e1 = self.enc1(F.max_pool3d(e0, 2))
        e2 = self.enc2(F.max_pool3d(e1, 2))
        levels = [F.interpolate(e2, size=e1.shape[2:], mode="trilinear"), e1]
        if self.config.global_context:
            levels.append(e2.mean(dim=(2, 3, 4), keepdim=True).expand(-1, -1, *e1.shape[2:]))
        d1 = self.dec1(torch.cat(levels, 1))
        return e0, d1

    def decode(
        self,
        features: tuple[torch.Tensor, torch.Tensor],
        queries: Float[torch.Tensor, "B M 3"],
        terms: Float[torch.Tensor, "B M T"],
    ) -> torch.Tensor:
        """-> (B, M) occupancy logits (inside > 0)."""
        # grid_sample's last coordinate indexes the first spatial axis after (B, C): (x, y, z)
        # grids need their coordinates reversed to (z, y, x)
        g = (queries / self.config.half_extent).flip(-1)[:, :, None, None, :]
        sampled = [
            F.grid_sample(f, g, mode="bilinear", padding_mode="border", align_corners=False)[:, :, :, 0, 0]
            for f in features
        ]
        x = torch.cat([*sampled, terms.transpose(1, 2)], 1).transpose(1, 2)
        return self.head(x).squeeze(-1)

    def forward(self, grid: torch.Tensor, queries: torch.Tensor, terms: torch.Tensor) -> torch.Tensor:
        """(B, M) occupancy logits (inside > 0): ``decode(encode(grid), queries, terms)``."""
        return self.decode(self.encode(grid), queries, terms)


def count_parameters(net: nn.Module) -> int:
    """Scalar parameters in ``net`` (trainable or not)."""
    return sum(p.numel() for p in net.parameters())


def widen_state(old: dict[str, torch.Tensor], net: GridPriorNet) -> dict[str, torch.Tensor]:
    """A state dict for ``net`` from one of a narrower network (fewer input channels, no global
    code): tensors of equal shape are copied, a wider convolution keeps the old weights on its
    first input channels and zeros on the new ones, so the widened network starts out computing
    exactly what the old one did.
    """
    state = net.state_dict()
    out = {}
    for name, target in state.items():
        source = old.get(name)
        if source is None:
            raise ValueError(f"{name} is missing from the state dict being widened")
        if source.shape == target.shape:
            out[name] = source.clone()
        elif source.dim() == 5 and source.shape[0] == target.shape[0] and source.shape[1] < target.shape[1]:
            widened = torch.zeros_like(target)
            widened[:, : source.shape[1]] = source
            out[name] = widened
        else:
            raise ValueError(f"{name}: {tuple(source.shape)} cannot be widened to {tuple(target.shape)}")
    return out
