"""Solid part families: castings, blocks, random CSG, hubs and smooth organic shapes, in millimetres.

The families of ``models.data.parts`` are mostly thin-walled (plates, brackets, pipes, housings).
A prior trained only on them learns that a surface is a wall a few millimetres thick and skins a
solid part instead of closing it. These families cover the other end of the thickness range:
each has its own spread of wall-to-size ratio, from fully solid (organic blobs, shafts) to
solid bodies with blind pockets and bores (castings, hubs).

Declared like the families in ``models.data.parts`` (``param``/``count``/``choice`` fields and a
``build`` function) and registered in ``SOLID_FAMILIES``; ``models.data.parts.FAMILIES`` includes
them, while the fixed synthetic test split keeps its own family order
(``models.data.generate.FAMILY_ORDER``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from manifold3d import Manifold

from models.data.csg import (
    SEGMENTS,
    box,
    cylinder,
    drop_repeated,
    ellipsoid,
    extrude_polygon,
    revolve_profile,
    rounded_rectangle,
    subtract,
    union,
)
from models.data.parts import SINK, PartFamily, choice, count, param


@dataclass(frozen=True)
class CastBlockParams:
    length: float = param(60, 450, "block length along x")
    width_ratio: float = param(0.4, 1.0, "width / length")
    height_ratio: float = param(0.25, 0.9, "height / length")
    corner_radius_ratio: float = param(0.0, 0.3, "outline corner radius (the fillet of a casting) / width")
    pockets: int = count(0, 3, "blind pockets milled into the top face")
    pocket_depth_ratio: float = param(0.1, 0.45, "pocket depth / height")
    bosses: int = count(0, 3, "round bosses standing on the top face")
    side_bore: bool = choice((True, False), "a blind bore into one end face")
    step_ratio: float = param(0.0, 0.5, "height of a step cut along one long edge / height (under 0.1: none)")


def build_cast_block(p: CastBlockParams) -> Manifold:
    L = p.length
    W = max(30.0, p.width_ratio * L)
    H = max(20.0, p.height_ratio * L)
    rc = p.corner_radius_ratio * W
    body = extrude_polygon(rounded_rectangle(L, W, rc), H)
    solids = [body]
    rng = np.random.default_rng(int(L * 1000) % 2**31)
    for k in range(p.bosses):
        rb = min(0.12 * L, 0.2 * W) * (0.6 + 0.4 * rng.random())
        hb = min(0.3 * H, 2 * rb) * (0.5 + 0.5 * rng.random())
        x = (k - (p.bosses - 1) / 2) * (L / max(p.bosses, 1)) * 0.8
        solids.append(cylinder(rb, hb + SINK, (x, 0.0, H + hb / 2 - SINK / 2)))
    block = union(solids)
    cutters = []
    depth = p.pocket_depth_ratio * H
    if p.pockets and not p.bosses:
        pl = 0.7 * L / p.pockets
        pw = 0.55 * W
        for k in range(p.pockets):
            x = (k - (p.pockets - 1) / 2) * (L * 0.85 / p.pockets)
            pocket = extrude_polygon(rounded_rectangle(pl * 0.8, pw, min(6.0, pw / 4)), depth + 1, H - depth)
            cutters.append(pocket.translate((x, 0.0, 0.0)))
    if p.side_bore:
        rb = min(0.25 * W, 0.3 * H)
        cutters.append(cylinder(rb, 0.6 * L, (L / 2, 0.0, 0.5 * H), axis="x"))
    if p.step_ratio > 0.1:
        sh = p.step_ratio * H
        cutters.append(box((L + 2, 0.3 * W, sh + 1), (0.0, W / 2, H - sh / 2 + 0.5)))
    return subtract(block, cutters)


@dataclass(frozen=True)
class RandomCsgParams:
    size: float = param(60, 450, "size of the first primitive")
    primitives: int = count(2, 5, "primitives unioned (boxes, cylinders, spheres)")
    cuts: int = count(0, 2, "primitives subtracted (each a blind cut, never a through hole)")
    spread: float = param(0.2, 0.5, "how far the primitives' centres wander / size")
    seed: int = count(0, 2**30, "draw of the primitives' shapes and places")


def _primitive(rng: np.random.Generator, size: float, centre: np.ndarray) -> Manifold:
    kind = int(rng.integers(3))
    dims = size * rng.uniform(0.35, 1.0, 3)
    where = [float(c) for c in centre]
    if kind == 0:
        return box([float(d) for d in dims], where)
    if kind == 1:
        axis = "xyz"[int(rng.integers(3))]
        return cylinder(float(dims[0]) / 2, float(dims[1]), where, axis=axis)
    return ellipsoid(dims / 2, centre)


def build_random_csg(p: RandomCsgParams) -> Manifold:
    rng = np.random.default_rng(p.seed)
    centres = [np.zeros(3)]
    solids = [_primitive(rng, p.size, centres[0])]
    for _ in range(p.primitives - 1):
        # each new primitive is centred on or near an earlier one, so the union stays one body
        base = centres[int(rng.integers(len(centres)))]
        centre = base + rng.normal(size=3) * p.spread * p.size * 0.5
        centres.append(centre)
        solids.append(_primitive(rng, p.size * rng.uniform(0.5, 0.9), centre))
    body = union(solids)
    cutters = []
    for _ in range(p.cuts):
        centre = centres[int(rng.integers(len(centres)))] + rng.normal(size=3) * 0.4 * p.size
        cutters.append(_primitive(rng, p.size * rng.uniform(0.15, 0.35), centre))
    return subtract(body, cutters)


@dataclass(frozen=True)
class HubParams:
    outer_diameter: float = param(60, 450, "outer (rim) diameter")
    width_ratio: float = param(0.25, 0.8, "rim width along the axis / outer diameter")
    web_ratio: float = param(0.3, 1.0, "web thickness / rim width (1: a solid disc)")
    hub_ratio: float = param(0.25, 0.5, "hub diameter / outer diameter")
    hub_length_ratio: float = param(1.0, 1.6, "hub length / rim width")
    bore_ratio: float = param(0.0, 0.5, "bore diameter / hub diameter (under 0.15: no bore)")
    chamfer_ratio: float = param(0.0, 0.08, "rim chamfer / outer diameter")
    on_side: bool = choice((True, False), "lying on its face (axis up) or standing on its rim")


def build_hub(p: HubParams) -> Manifold:
    ro = p.outer_diameter / 2
    w = p.width_ratio * p.outer_diameter
    tw = max(4.0, p.web_ratio * w)
    rh = p.hub_ratio * ro
    lh = p.hub_length_ratio * w
    c = p.chamfer_ratio * p.outer_diameter
    rb = p.bore_ratio * rh if p.bore_ratio >= 0.15 else 0.0
    rim_inner = max(rh + 4.0, ro - max(0.15 * ro, 6.0))
    profile = [
        (rb, -lh / 2),
        (rh, -lh / 2),
        (rh, -tw / 2),
        (rim_inner, -tw / 2),
        (rim_inner, -w / 2),
        (ro - c, -w / 2),
        (ro, -w / 2 + c),
        (ro, w / 2 - c),
        (ro - c, w / 2),
        (rim_inner, w / 2),
        (rim_inner, tw / 2),
        (rh, tw / 2),
        (rh, lh / 2),
        (rb, lh / 2),
    ]
    if rb == 0.0:
        profile = [(0.0, -lh / 2), *profile[1:-1], (0.0, lh / 2)]
    hub = revolve_profile(drop_repeated(profile))
    return hub if p.on_side else hub.rotate((90.0, 0.0, 0.0))


@dataclass(frozen=True)
class OrganicParams:
    size: float = param(80, 500, "size of the body")
    lobes: int = count(1, 6, "ellipsoids blended into the body")
    elongation: float = param(1.0, 2.5, "longest / shortest axis of the main ellipsoid")
    spread: float = param(0.15, 0.45, "how far the lobes sit from the centre / size")
    seed: int = count(0, 2**30, "draw of the lobes")


def build_organic(p: OrganicParams) -> Manifold:
    rng = np.random.default_rng(p.seed)
    axes = np.array([p.elongation, rng.uniform(0.7, 1.0), 1.0]) * p.size / (2 * p.elongation)
    axes[0] = p.size / 2
    solids = [ellipsoid(axes)]
    for _ in range(p.lobes - 1):
        direction = rng.normal(size=3)
        direction /= max(float(np.linalg.norm(direction)), 1e-9)
        centre = direction * p.spread * p.size * rng.uniform(0.5, 1.0)
        radii = p.size * rng.uniform(0.15, 0.35, 3)
        lobe = ellipsoid(radii).rotate(tuple(float(a) for a in rng.uniform(0, 180, 3))).translate(tuple(centre))
        solids.append(lobe)
    # smoothing the union's creases turns the lobes into one organic body
    return union(solids).as_original().refine(2).smooth_out(60.0, 0.5) if p.lobes > 1 else solids[0]


SOLID_FAMILIES: dict[str, PartFamily] = {
    f.name: f
    for f in [
        PartFamily(
            "cast_block",
            CastBlockParams,
            build_cast_block,
            (55, 560),
            "solid casting: block with fillets, blind pockets, bosses, a step",
        ),
        PartFamily(
            "random_csg",
            RandomCsgParams,
            build_random_csg,
            (30, 800),
            "union of boxes, cylinders and spheres with blind cuts",
        ),
        PartFamily(
            "hub", HubParams, build_hub, (55, 600), "wheel hub or pulley: rim, web or solid disc, hub, bore"
        ),
        PartFamily(
            "organic", OrganicParams, build_organic, (60, 700), "smooth organic solid of blended ellipsoids"
        ),
    ]
}
