"""Synthetic industrial parts built with constructive solid geometry (manifold3d), in millimetres.

Each family is a frozen parameter dataclass whose fields carry their sampling range
(``param(lo, hi, doc)``, ``count(lo, hi, doc)``, ``choice(options, doc)``) plus a ``build``
function turning parameters into a solid. ``make_part(family, seed)`` draws the parameters with
``np.random.default_rng(seed)`` (uniform in each range, fields in declaration order), builds the
solid, places it resting on the floor (z_min = 0, centred in x and y) and checks that it is
watertight, a single connected volume and of positive volume.

Ratios (``*_ratio``) are relative to another dimension of the same part, so that every draw is
a plausible part (a bore is always smaller than its flange) without rejection sampling.
Assemblies (``pipe_run``, ``bracket_on_plate``) are unioned into one volume: parts that touch
are sunk 0.5 mm into each other so that the union is one solid and not two shells touching.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any

import numpy as np
import trimesh
from manifold3d import CrossSection, Manifold

from models.data.csg import (
    SEGMENTS,
    along,
    box,
    cylinder,
    drop_repeated,
    extrude_polygon,
    extrude_yz,
    revolve_profile,
    rounded_rectangle,
    slot,
    subtract,
    to_trimesh,
    tube,
    union,
)
from models.errors import C2R3DError, UnknownComponent

#: overlap used wherever two solids of an assembly meet, so their union is one volume
SINK = 0.5


class PartCheckFailed(C2R3DError):
    """A generated part failed its checks (not watertight, several bodies, no volume)."""

    code = "part_check_failed"


def param(lo: float, hi: float, doc: str, unit: str = "mm") -> Any:
    """A float parameter drawn uniformly in [lo, hi]."""
    return field(metadata={"kind": "float", "range": (float(lo), float(hi)), "unit": unit, "doc": doc})


def count(lo: int, hi: int, doc: str) -> Any:
    """An integer parameter drawn uniformly in {lo, ..., hi}."""
    return field(metadata={"kind": "int", "range": (int(lo), int(hi)), "unit": "", "doc": doc})


def choice(options: tuple, doc: str) -> Any:
    """A categorical parameter drawn uniformly from ``options``."""
    return field(metadata={"kind": "choice", "options": tuple(options), "unit": "", "doc": doc})


def sample_params(cls: type, rng: np.random.Generator):
    """Draw every field of the parameter dataclass ``cls`` from its declared range, in order."""
    values = {}
    for f in fields(cls):
        meta = f.metadata
        if meta["kind"] == "float":
            lo, hi = meta["range"]
            values[f.name] = float(rng.uniform(lo, hi))
        elif meta["kind"] == "int":
            lo, hi = meta["range"]
            values[f.name] = int(rng.integers(lo, hi + 1))
        else:
            options = meta["options"]
            values[f.name] = options[int(rng.integers(len(options)))]
        assert f.default is MISSING
    return cls(**values)


def describe_params(cls: type) -> list[dict]:
    """One dict per field: name, kind, range or options, unit, doc (for docs and manifests)."""
    return [{"name": f.name, **dict(f.metadata)} for f in fields(cls)]


@dataclass(frozen=True)
class PartFamily:
    """One family of parts."""

    name: str
    """registry key, e.g. ``"flange"``"""
    params: type
    """the frozen parameter dataclass; its fields declare their ranges"""
    build: Callable[[Any], Manifold]
    """parameters -> solid in millimetres (any placement; ``make_part`` re-places it)"""
    size_mm: tuple[float, float]
    """range of the largest bounding-box extent of the placed part, checked by the tests"""
    description: str
    """one line for docs and the montage"""


# --------------------------------------------------------------------------------------------
# plates


@dataclass(frozen=True)
class PlateParams:
    length: float = param(80, 500, "plate length along x")
    width_ratio: float = param(0.35, 1.0, "width / length")
    thickness: float = param(5, 30, "plate thickness")
    corner_radius: float = param(0, 25, "corner radius of the outline")
    hole_diameter: float = param(5, 22, "diameter of the edge holes")
    holes_x: int = count(2, 6, "holes along each long edge")
    holes_y: int = count(2, 4, "holes along each short edge (corners shared)")
    slots: int = count(0, 2, "through-slots in the middle")
    slot_length_ratio: float = param(0.12, 0.3, "slot length / plate length")
    pocket_depth_ratio: float = param(0.0, 0.5, "depth of a central pocket / thickness (0: none)")


def build_plate(p: PlateParams) -> Manifold:
    w = max(40.0, p.length * p.width_ratio)
    plate = extrude_polygon(rounded_rectangle(p.length, w, p.corner_radius), p.thickness)
    d = min(p.hole_diameter, 0.18 * w, 0.8 * p.length / (p.holes_x + 1))
    margin = max(1.2 * d, p.corner_radius * 0.6 + d)
    xs = np.linspace(-p.length / 2 + margin, p.length / 2 - margin, p.holes_x)
    ys = np.linspace(-w / 2 + margin, w / 2 - margin, p.holes_y)
    cutters = []
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            if i in (0, len(xs) - 1) or j in (0, len(ys) - 1):
                cutters.append(cylinder(d / 2, 3 * p.thickness, (x, y, p.thickness / 2)))
    inner_w = w - 2 * margin - 2 * d
    if p.slots and inner_w > 2 * d:
        sl = p.slot_length_ratio * p.length
        for k in range(p.slots):
            y = (k - (p.slots - 1) / 2) * min(inner_w / max(p.slots, 1), 2.5 * d)
            cutters.append(slot(sl, d, 3 * p.thickness, (0.0, y, p.thickness / 2)))
    if p.pocket_depth_ratio > 0.1 and not p.slots:
        depth = p.pocket_depth_ratio * p.thickness
        pw, pl = w - 2 * margin - 1.5 * d, p.length - 2 * margin - 1.5 * d
        if pw > 10 and pl > 10:
            pocket = extrude_polygon(
                rounded_rectangle(pl, pw, min(8.0, pw / 4)), depth + 1, p.thickness - depth
            )
            cutters.append(pocket)
    return subtract(plate, cutters)


# --------------------------------------------------------------------------------------------
# brackets


def _gusset(run: float, rise: float, thickness: float, x0: float, z0: float, y: float) -> Manifold:
    """A triangular rib in the xz-plane with its right angle at (x0, z0), ``thickness`` along y."""
    tri = [(x0 - SINK, z0 - SINK), (x0 + run, z0 - SINK), (x0 - SINK, z0 + rise)]
    # extrude along z, then turn z -> y: (x, y, z) -> (x, -z, y)
    m = extrude_polygon(tri, thickness).rotate((90.0, 0.0, 0.0))
    return m.translate((0.0, y + thickness, 0.0))


@dataclass(frozen=True)
class LBracketParams:
    leg_a: float = param(40, 250, "horizontal leg length along x")
    leg_b: float = param(40, 250, "vertical leg height along z")
    width: float = param(30, 200, "bracket width along y")
    thickness: float = param(4, 20, "sheet thickness")
    ribs: int = count(0, 3, "triangular ribs in the inner corner")
    rib_thickness_ratio: float = param(0.6, 1.2, "rib thickness / sheet thickness")
    hole_diameter: float = param(5, 16, "bolt hole diameter")
    holes: int = count(1, 3, "holes per leg")


def _l_bracket_legs(p: LBracketParams) -> tuple[float, float]:
    return max(p.leg_a, 3 * p.thickness + 20), max(p.leg_b, 3 * p.thickness + 20)


def _l_bracket_holes(p: LBracketParams) -> tuple[float, list[float]]:
    """Hole diameter and the y of each hole; holes sit at 3/4 of each leg."""
    a, b = _l_bracket_legs(p)
    t, w = p.thickness, p.width
    d = min(p.hole_diameter, 0.6 * w / p.holes, 0.4 * (a - t), 0.4 * (b - t))
    return d, [-w / 2 + w * (i + 0.5) / p.holes for i in range(p.holes)]


def build_l_bracket(p: LBracketParams) -> Manifold:
    t, w = p.thickness, p.width
    a, b = _l_bracket_legs(p)
    base = box((a, w, t), (a / 2, 0, t / 2))
    wall = box((t, w, b), (t / 2, 0, b / 2))
    solids = [base, wall]
    rt = p.rib_thickness_ratio * t
    for i in range(p.ribs):
        y = -w / 2 + w * (i + 0.5) / p.ribs
        y = float(np.clip(y, -w / 2 + rt / 2, w / 2 - rt / 2))
        solids.append(_gusset(0.5 * (a - t), 0.5 * (b - t), rt, t, t, y - rt / 2))
    body = union(solids)
    d, ys = _l_bracket_holes(p)
    cutters = [cylinder(d / 2, 3 * t, (t + 0.75 * (a - t), y, t / 2)) for y in ys]
    cutters += [cylinder(d / 2, 3 * t, (t / 2, y, t + 0.75 * (b - t)), axis="x") for y in ys]
    return subtract(body, cutters)


@dataclass(frozen=True)
class UBracketParams:
    length: float = param(60, 300, "base length along x (outside)")
    width: float = param(30, 150, "width along y")
    height: float = param(30, 200, "wall height along z")
    thickness: float = param(3, 15, "sheet thickness")
    lip: float = param(0, 35, "outward lip at the top of each wall (0 to ~6 mm: none)")
    hole_diameter: float = param(5, 16, "bolt hole diameter")
    base_holes: int = count(1, 4, "holes in the base along x")
    wall_holes: int = count(0, 2, "holes in each wall")


def build_u_bracket(p: UBracketParams) -> Manifold:
    t, L, w, h = p.thickness, max(p.length, 4 * p.thickness + 30), p.width, p.height
    solids = [box((L, w, t), (0, 0, t / 2))]
    for s in (-1, 1):
        solids.append(box((t, w, h), (s * (L / 2 - t / 2), 0, h / 2)))
        if p.lip > 6:
            solids.append(box((p.lip + SINK, w, t), (s * (L / 2 + p.lip / 2 - SINK / 2), 0, h - t / 2)))
    body = union(solids)
    d = min(p.hole_diameter, 0.5 * w, 0.6 * (L - 2 * t) / (p.base_holes + 1), 0.4 * h)
    cutters = []
    for i in range(p.base_holes):
        x = -L / 2 + t + (L - 2 * t) * (i + 1) / (p.base_holes + 1)
        cutters.append(cylinder(d / 2, 3 * t, (x, 0, t / 2)))
    for i in range(p.wall_holes):
        z = t + (h - 2 * t) * (i + 1) / (p.wall_holes + 1)
        cutters.append(cylinder(d / 2, L + 4 * t + 2 * p.lip, (0, 0, z), axis="x"))
    return subtract(body, cutters)


# --------------------------------------------------------------------------------------------
# flanges and pipes


def _ccw(pts: list) -> list:
    area = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1]))
    return [(float(x), float(y)) for x, y in (pts if area > 0 else pts[::-1])]


def _bolt_circle(
    n: int, radius: float, hole_r: float, z0: float, z1: float, axis: str = "z"
) -> list[Manifold]:
    out = []
    for k in range(n):
        a = 2 * math.pi * (k + 0.5) / n
        c = cylinder(hole_r, (z1 - z0) + 2, (radius * math.cos(a), radius * math.sin(a), (z0 + z1) / 2))
        out.append(c)
    if axis != "z":
        out = [along(c, axis) for c in out]
    return out


@dataclass(frozen=True)
class FlangeParams:
    outer_diameter: float = param(80, 500, "flange outer diameter")
    bore_ratio: float = param(0.25, 0.5, "bore diameter / outer diameter")
    hub_wall_ratio: float = param(0.04, 0.1, "hub wall thickness / outer diameter")
    thickness_ratio: float = param(0.08, 0.16, "plate thickness / outer diameter")
    hub_length_ratio: float = param(0.0, 0.5, "hub length / outer diameter (below 0.05: slip-on plate)")
    raised_face: float = param(0, 5, "raised face height (below 1 mm: flat face)")
    bolts: int = choice((4, 8, 12, 16), "bolt holes on the bolt circle")
    bolt_hole_ratio: float = param(0.14, 0.28, "bolt hole diameter / ring width")


def flange_solid(p: FlangeParams) -> Manifold:
    """A weld-neck or slip-on flange, axis z, mating face at z = 0, hub towards +z."""
    ro = p.outer_diameter / 2
    rb = p.bore_ratio * ro
    rh = rb + p.hub_wall_ratio * p.outer_diameter
    t = max(8.0, p.thickness_ratio * p.outer_diameter)
    ring = ro - rh
    rbc = rh + 0.55 * ring
    hole_r = min(0.5 * p.bolt_hole_ratio * ring * 2, 0.35 * 2 * math.pi * rbc / p.bolts, 0.3 * ring)
    hole_r = max(hole_r, 2.0)
    profile = [(rb, 0.0), (ro, 0.0), (ro, t)]
    hub_len = p.hub_length_ratio * p.outer_diameter
    if hub_len > 0.05 * p.outer_diameter:
        profile += [(rh + 0.5 * (rh - rb), t), (rh, t + hub_len), (rb, t + hub_len)]
    else:
        profile += [(rb, t)]
    body = revolve_profile(profile)
    if p.raised_face >= 1.0:
        rf = max(rb + 2.0, rbc - hole_r - 0.15 * ring)
        body = union(
            [body, revolve_profile([(rb, -p.raised_face), (rf, -p.raised_face), (rf, SINK), (rb, SINK)])]
        )
    return subtract(body, _bolt_circle(p.bolts, rbc, hole_r, -p.raised_face - 1, t + 1))


@dataclass(frozen=True)
class PipeParams:
    outer_diameter: float = param(20, 300, "pipe outer diameter")
    wall_ratio: float = param(0.04, 0.15, "wall thickness / outer diameter")
    length: float = param(100, 500, "pipe length along x")
    bevel: float = param(0, 1, "share of a 37.5 degree weld bevel at both ends (below 0.5: square ends)")


def build_pipe(p: PipeParams) -> Manifold:
    ro = p.outer_diameter / 2
    ri = ro - max(1.5, p.wall_ratio * p.outer_diameter)
    L = max(p.length, 1.2 * p.outer_diameter)
    if p.bevel >= 0.5:
        c = min(0.6 * (ro - ri), (ro - ri) - 0.8) * math.tan(math.radians(37.5))
        c = max(c, 0.3)
        bevel_r = ro - c / math.tan(math.radians(37.5))
        profile = [
            (ri, -L / 2),
            (bevel_r, -L / 2),
            (ro, -L / 2 + c),
            (ro, L / 2 - c),
            (bevel_r, L / 2),
            (ri, L / 2),
        ]
        return along(revolve_profile(profile), "x")
    return tube(ro, ri, L, axis="x")


@dataclass(frozen=True)
class ElbowParams:
    outer_diameter: float = param(20, 250, "pipe outer diameter")
    wall_ratio: float = param(0.05, 0.15, "wall thickness / outer diameter")
    angle: float = choice((45.0, 90.0), "bend angle in degrees")
    bend_ratio: float = param(1.0, 1.5, "bend radius / outer diameter (1.5: long radius)")
    tangent_ratio: float = param(0.0, 1.0, "straight tangent length at both ends / outer diameter")


def _elbow(ro: float, ri: float, R: float, angle: float, tangent: float) -> Manifold:
    """Elbow in the xy-plane, bending about z from direction +y at (R, 0) to angle ``angle``."""

    def solid(r: float, extra: float) -> Manifold:
        disk = CrossSection.circle(r, SEGMENTS).translate((R, 0.0))
        pieces = [Manifold.revolve(disk, 2 * SEGMENTS, float(angle))]
        a = math.radians(angle)
        length = tangent + extra
        if length > 0:
            # start tangent runs along -y from (R, 0); overlap 1 mm into the bend
            pieces.append(cylinder(r, length + 1, (R, -(length - 1) / 2, 0.0), axis="y"))
            end = cylinder(r, length + 1, (0.0, (length - 1) / 2, 0.0), axis="y").rotate((0.0, 0.0, angle))
            pieces.append(end.translate((R * math.cos(a), R * math.sin(a), 0.0)))
        return union(pieces)

    if tangent > 0:
        # the bore runs 2 mm past both ends so the openings are clean cuts
        return solid(ro, 0.0) - solid(ri, 2.0)
    ring = CrossSection.circle(ro, SEGMENTS).translate((R, 0.0)) - CrossSection.circle(
        ri, SEGMENTS
    ).translate((R, 0.0))
    return Manifold.revolve(ring, 2 * SEGMENTS, float(angle))


def build_elbow(p: ElbowParams) -> Manifold:
    ro = p.outer_diameter / 2
    ri = ro - max(1.5, p.wall_ratio * p.outer_diameter)
    R = max(p.bend_ratio * p.outer_diameter, ro + 2.0)
    tangent = p.tangent_ratio * p.outer_diameter
    return _elbow(ro, ri, R, p.angle, tangent if tangent > 2.0 else 0.0)


@dataclass(frozen=True)
class TeeParams:
    outer_diameter: float = param(25, 250, "run pipe outer diameter")
    wall_ratio: float = param(0.05, 0.15, "wall thickness / outer diameter")
    branch_ratio: float = param(0.5, 1.0, "branch outer diameter / run outer diameter (1: equal tee)")
    run_ratio: float = param(1.8, 2.6, "run length / outer diameter")
    branch_length_ratio: float = param(0.8, 1.3, "branch height above the run axis / outer diameter")


def build_tee(p: TeeParams) -> Manifold:
    ro = p.outer_diameter / 2
    wall = max(1.5, p.wall_ratio * p.outer_diameter)
    rbo = max(p.branch_ratio * ro, wall + 4.0)
    run_l = p.run_ratio * p.outer_diameter
    h = max(p.branch_length_ratio * p.outer_diameter, ro + 5)
    outer = union([cylinder(ro, run_l, axis="x"), cylinder(rbo, h, (0, 0, h / 2))])
    bore = union([cylinder(ro - wall, run_l + 4, axis="x"), cylinder(rbo - wall, h + 4, (0, 0, h / 2 + 2))])
    return outer - bore


@dataclass(frozen=True)
class ReducerParams:
    large_diameter: float = param(30, 300, "large end outer diameter")
    ratio: float = param(0.4, 0.8, "small end / large end outer diameter")
    wall_ratio: float = param(0.04, 0.12, "wall thickness / large diameter")
    length_ratio: float = param(0.8, 1.6, "overall length / large diameter")
    land_ratio: float = param(0.05, 0.25, "straight land at each end / overall length")


def build_reducer(p: ReducerParams) -> Manifold:
    r1 = p.large_diameter / 2
    r2 = max(p.ratio * r1, 10.0)
    w = max(1.5, p.wall_ratio * p.large_diameter)
    L = max(p.length_ratio * p.large_diameter, 40.0)
    s = p.land_ratio * L
    profile = [(r1 - w, 0), (r1, 0), (r1, s), (r2, L - s), (r2, L), (r2 - w, L), (r2 - w, L - s), (r1 - w, s)]
    return along(revolve_profile(profile), "x")


# --------------------------------------------------------------------------------------------
# shafts and gears


@dataclass(frozen=True)
class ShaftParams:
    max_diameter: float = param(20, 120, "diameter of the largest section")
    sections: int = count(2, 5, "number of stepped sections")
    step_drop: float = param(0.1, 0.25, "diameter drop per step away from the largest section (share of max)")
    peak: float = param(0.0, 1.0, "position of the largest section along the shaft (0: first, 1: last)")
    length_ratio: float = param(0.6, 2.0, "section length / max diameter")
    chamfer_ratio: float = param(0.03, 0.1, "end chamfer / local diameter")
    keyway: bool = choice((True, False), "milled keyway on the section next to the largest")


def build_shaft(p: ShaftParams) -> Manifold:
    n = p.sections
    peak = int(round(p.peak * (n - 1)))
    diam = [p.max_diameter * max(0.35, 1 - p.step_drop * abs(i - peak)) for i in range(n)]
    lengths = [p.max_diameter * p.length_ratio * (1.3 if i == peak else 1.0) for i in range(n)]
    scale = min(1.0, 480.0 / sum(lengths))
    lengths = [max(8.0, length * scale) for length in lengths]
    z = np.concatenate([[0.0], np.cumsum(lengths)])
    c0, c1 = p.chamfer_ratio * diam[0], p.chamfer_ratio * diam[-1]
    profile = [(0.0, 0.0), (diam[0] / 2 - c0, 0.0), (diam[0] / 2, c0)]
    for i in range(1, n):
        profile += [(diam[i - 1] / 2, z[i]), (diam[i] / 2, z[i])]
    profile += [(diam[-1] / 2, z[-1] - c1), (diam[-1] / 2 - c1, z[-1]), (0.0, z[-1])]
    shaft = revolve_profile(drop_repeated(profile))  # equal neighbouring diameters repeat points
    if p.keyway and n >= 2:
        k = peak + 1 if peak + 1 < n else peak - 1
        d, length = diam[k], lengths[k]
        kw, kd = 0.25 * d, 0.12 * d
        kl = 0.6 * length
        zc = (z[k] + z[k + 1]) / 2
        # slot() lies along x; turning it about y by -90 degrees lays it along the shaft axis (z)
        key = slot(kl, kw, 2 * kd, (0.0, 0.0, 0.0)).rotate((0.0, -90.0, 0.0)).translate((d / 2, 0.0, zc))
        shaft = shaft - key
    return along(shaft, "x")


def _gear_outline(
    z: int, module: float, pressure_deg: float = 20.0, points_per_flank: int = 6
) -> list[tuple[float, float]]:
    rp = module * z / 2
    rb = rp * math.cos(math.radians(pressure_deg))
    ra = rp + module
    rf = rp - 1.25 * module
    inv = lambda a: math.tan(a) - a  # noqa: E731
    alpha_p = math.radians(pressure_deg)

    def theta(r: float) -> float:
        r = max(r, rb)
        return math.pi / (2 * z) + inv(alpha_p) - inv(math.acos(rb / r))

    r_start = max(rf, rb)
    flank = np.linspace(r_start, ra, points_per_flank)
    pts: list[tuple[float, float]] = []
    for k in range(z):
        phi = 2 * math.pi * k / z
        if rf < rb:
            pts.append((rf * math.cos(phi - theta(rb)), rf * math.sin(phi - theta(rb))))
        for r in flank:
            a = phi - theta(r)
            pts.append((r * math.cos(a), r * math.sin(a)))
        for r in flank[::-1]:
            a = phi + theta(r)
            pts.append((r * math.cos(a), r * math.sin(a)))
        if rf < rb:
            pts.append((rf * math.cos(phi + theta(rb)), rf * math.sin(phi + theta(rb))))
        # root arc towards the next tooth
        a0, a1 = phi + theta(rb), phi + 2 * math.pi / z - theta(rb)
        for a in np.linspace(a0, a1, 4)[1:-1]:
            pts.append((rf * math.cos(a), rf * math.sin(a)))
    return pts


@dataclass(frozen=True)
class GearParams:
    pitch_diameter: float = param(40, 320, "pitch circle diameter")
    teeth: int = count(14, 60, "number of teeth (module = pitch diameter / teeth)")
    face_ratio: float = param(6, 12, "face width / module")
    bore_ratio: float = param(0.15, 0.35, "bore diameter / pitch diameter")
    hub_ratio: float = param(0.0, 0.6, "hub height / face width (below 0.15: no hub)")
    lightening_holes: int = count(0, 6, "holes in the web (used when the web is wide enough; 1-2: none)")


def build_gear(p: GearParams) -> Manifold:
    module = p.pitch_diameter / p.teeth
    face = max(6.0, p.face_ratio * module)
    gear = extrude_polygon(_gear_outline(p.teeth, module), face)
    rp = p.pitch_diameter / 2
    rbore = max(3.0, p.bore_ratio * rp)
    rhub = rbore * 1.8
    if p.hub_ratio >= 0.15:
        gear = union(
            [gear, cylinder(rhub, p.hub_ratio * face + SINK, (0, 0, face + (p.hub_ratio * face - SINK) / 2))]
        )
    top = face + max(0.0, p.hub_ratio * face if p.hub_ratio >= 0.15 else 0.0)
    cutters = [cylinder(rbore, 3 * top + 10, (0, 0, top / 2))]
    kw = 0.5 * rbore
    cutters.append(box((kw, kw, 3 * top + 10), (rbore, 0, top / 2)))
    root = rp - 1.25 * module
    web_in, web_out = rhub + 0.1 * rp, root - 0.12 * rp - module
    if p.lightening_holes >= 3 and web_out - web_in > 12:
        rc = (web_in + web_out) / 2
        rh = min(0.42 * (web_out - web_in), 0.35 * 2 * math.pi * rc / p.lightening_holes)
        cutters += _bolt_circle(p.lightening_holes, rc, rh, -1, top + 1)
    return subtract(gear, cutters)


# --------------------------------------------------------------------------------------------
# beams


@dataclass(frozen=True)
class BeamParams:
    section: str = choice(("I", "H", "C"), "cross-section: I (narrow flanges), H (wide flanges), C channel")
    height: float = param(60, 300, "section height")
    flange_ratio: float = param(0.35, 0.6, "flange width / height (H sections use 0.9-1.0 instead)")
    web_ratio: float = param(0.03, 0.07, "web thickness / height")
    flange_thickness_ratio: float = param(0.05, 0.1, "flange thickness / height")
    length: float = param(150, 500, "beam length along x")
    web_holes: int = count(0, 3, "bolt holes through the web near each end")


def build_beam(p: BeamParams) -> Manifold:
    h = p.height
    b = h * (0.9 + 0.1 * p.flange_ratio / 0.6 if p.section == "H" else p.flange_ratio)
    tw = max(3.0, p.web_ratio * h)
    tf = max(4.0, p.flange_thickness_ratio * h)
    if p.section == "C":
        outline = [(0, 0), (b, 0), (b, tf), (tw, tf), (tw, h - tf), (b, h - tf), (b, h), (0, h)]
        outline = [(x - b / 2, y) for x, y in outline]
    else:
        outline = [
            (-b / 2, 0), (b / 2, 0), (b / 2, tf), (tw / 2, tf), (tw / 2, h - tf),
            (b / 2, h - tf), (b / 2, h), (-b / 2, h), (-b / 2, h - tf), (-tw / 2, h - tf),
            (-tw / 2, tf), (-b / 2, tf),
        ]  # fmt: skip
    L = max(p.length, 1.2 * h)
    beam = extrude_yz(CrossSection([_ccw(outline)]), L)
    if p.web_holes:
        d = min(0.12 * h, 22.0)
        web_x = -b / 2 + tw / 2 if p.section == "C" else 0.0
        cutters = []
        for s in (-1, 1):
            for i in range(p.web_holes):
                z = tf + (h - 2 * tf) * (i + 1) / (p.web_holes + 1)
                cutters.append(cylinder(d / 2, 4 * tw + 10, (s * (L / 2 - 1.5 * d), web_x, z), axis="y"))
        beam = subtract(beam, cutters)
    return beam


# --------------------------------------------------------------------------------------------
# housings, valve bodies, bearing blocks


@dataclass(frozen=True)
class HousingParams:
    length: float = param(60, 400, "outside length along x")
    width_ratio: float = param(0.4, 1.0, "width / length")
    height_ratio: float = param(0.2, 0.7, "height / length")
    wall: float = param(4, 20, "wall thickness")
    corner_radius_ratio: float = param(0.0, 0.2, "outline corner radius / width")
    pocket_depth_ratio: float = param(0.5, 0.9, "pocket depth / height")
    bosses: int = choice((0, 2, 4), "screw bosses in the pocket corners")
    side_boss: bool = choice((True, False), "a round boss with a bore on one side wall")
    feet: bool = choice((True, False), "mounting feet with holes at the base")


def build_housing(p: HousingParams) -> Manifold:
    L = p.length
    W = max(40.0, p.width_ratio * L)
    H = max(25.0, p.height_ratio * L)
    wall = min(p.wall, 0.2 * W, 0.2 * H)
    rc = p.corner_radius_ratio * W
    body = extrude_polygon(rounded_rectangle(L, W, rc), H)
    solids = [body]
    if p.feet:
        fh = max(4.0, 0.6 * wall)
        fl = 0.25 * W
        solids.append(extrude_polygon(rounded_rectangle(L * 0.7, W + 2 * fl, min(fl / 2, 10)), fh))
    if p.side_boss:
        rb = min(0.3 * H, 0.2 * L)
        solids.append(cylinder(rb, 0.15 * W + SINK, (0.0, W / 2 + 0.075 * W - SINK / 2, H / 2), axis="y"))
    body = union(solids)
    depth = p.pocket_depth_ratio * H
    pl, pw = L - 2 * wall, W - 2 * wall
    pocket = extrude_polygon(rounded_rectangle(pl, pw, max(0.0, rc - wall)), depth + 1, H - depth)
    cutters = [pocket]
    if p.side_boss:
        rb = min(0.3 * H, 0.2 * L)
        cutters.append(cylinder(0.55 * rb, W, (0.0, W / 2, H / 2), axis="y"))
    if p.feet:
        fl = 0.25 * W
        for sx in (-1, 1):
            for sy in (-1, 1):
                cutters.append(cylinder(min(0.3 * fl, 8.0), 50, (sx * L * 0.25, sy * (W / 2 + fl / 2), 0)))
    housing = subtract(body, cutters)
    if p.bosses:
        rbo = min(0.12 * pw, 0.12 * pl, 12.0)
        bosses, holes = [], []
        corners = [(1, 1), (-1, -1)] if p.bosses == 2 else [(1, 1), (-1, -1), (1, -1), (-1, 1)]
        for sx, sy in corners:
            c = (sx * (pl / 2 - rbo), sy * (pw / 2 - rbo))
            bosses.append(cylinder(rbo + SINK, depth + SINK, (c[0], c[1], H - depth / 2 - SINK / 2)))
            holes.append(cylinder(0.4 * rbo, depth, (c[0], c[1], H - depth / 2 + 1)))
        housing = subtract(union([housing, *bosses]), holes)
    return housing


@dataclass(frozen=True)
class ValveParams:
    nominal_diameter: float = param(20, 150, "bore (nominal) diameter")
    body_ratio: float = param(1.6, 2.4, "body diameter / bore")
    length_ratio: float = param(2.5, 4.0, "face-to-face length / bore")
    flange_ratio: float = param(1.8, 2.6, "end flange diameter / bore")
    bonnet_ratio: float = param(0.8, 1.6, "bonnet height above the axis / bore")
    bolts: int = choice((4, 8), "bolt holes per end flange")
    body_shape: str = choice(("sphere", "cylinder"), "globe (sphere) or gate (vertical cylinder) body")


def build_valve(p: ValveParams) -> Manifold:
    rb = p.nominal_diameter / 2
    wall = max(3.0, 0.2 * rb)
    R = p.body_ratio * rb
    L = p.length_ratio * p.nominal_diameter
    rf = max(p.flange_ratio * rb, rb + wall + 8)
    tf = max(6.0, 0.25 * rb)
    H = max(p.bonnet_ratio * p.nominal_diameter, R + 5)
    if p.body_shape == "sphere":
        body = Manifold.sphere(R, SEGMENTS)
    else:
        body = cylinder(R, 2 * R, (0, 0, 0))
    neck_r = 0.6 * R
    solids = [
        body,
        cylinder(rb + wall, L, axis="x"),
        cylinder(rf, tf, (L / 2 - tf / 2, 0, 0), axis="x"),
        cylinder(rf, tf, (-L / 2 + tf / 2, 0, 0), axis="x"),
        cylinder(neck_r, H, (0, 0, H / 2)),
        cylinder(neck_r * 1.35, max(6.0, 0.2 * R), (0, 0, H - max(6.0, 0.2 * R) / 2)),
    ]
    cutters = [cylinder(rb, L + 4, axis="x"), cylinder(0.45 * R, H, (0, 0, H / 2 + 1 + 0.3 * R))]
    rbc = (rb + wall + rf) / 2
    hole_r = min(0.3 * (rf - rb - wall), 0.3 * 2 * math.pi * rbc / p.bolts)
    for s in (-1, 1):
        for c in _bolt_circle(p.bolts, rbc, hole_r, -tf / 2, tf / 2):
            cutters.append(along(c, "x").translate((s * (L / 2 - tf / 2), 0, 0)))
    return subtract(union(solids), cutters)


@dataclass(frozen=True)
class BearingBlockParams:
    bore: float = param(15, 100, "shaft bore diameter")
    housing_ratio: float = param(1.7, 2.3, "housing outer diameter / bore")
    centre_ratio: float = param(0.55, 0.8, "shaft axis height / housing outer diameter")
    base_length_ratio: float = param(2.4, 3.4, "base length (along y) / housing outer diameter")
    base_thickness_ratio: float = param(0.15, 0.3, "base thickness / housing outer diameter")
    width_ratio: float = param(0.45, 0.8, "block width along the shaft (x) / housing outer diameter")
    slotted: bool = choice((True, False), "slotted (True) or round (False) bolt holes")


def build_bearing_block(p: BearingBlockParams) -> Manifold:
    ro = p.housing_ratio * p.bore / 2
    od = 2 * ro
    ch = max(p.centre_ratio * od, ro + 5)
    tb = max(6.0, p.base_thickness_ratio * od)
    Lb = p.base_length_ratio * od
    Wb = max(20.0, p.width_ratio * od)
    pedestal = CrossSection.circle(ro, SEGMENTS).translate((0.0, ch))
    foot = CrossSection.square((2.2 * ro, tb)).translate((-1.1 * ro, 0.0))
    ped = extrude_yz(CrossSection.batch_hull([pedestal, foot]), Wb)
    base = box((Wb, Lb, tb), (0, 0, tb / 2))
    block = union([ped, base])
    hole = min(0.35 * Wb, 0.12 * od, 24.0)
    y_hole = Lb / 2 - max(hole, 0.12 * Lb)
    cutters = [cylinder(p.bore / 2, 3 * Wb, (0, 0, ch), axis="x")]
    for s in (-1, 1):
        if p.slotted:
            cutters.append(slot(2.2 * hole, hole, 3 * tb, (0, s * y_hole, tb / 2), 90.0))
        else:
            cutters.append(cylinder(hole / 2, 3 * tb, (0, s * y_hole, tb / 2)))
    cutters.append(cylinder(min(4.0, 0.1 * ro), 2 * ro, (0, 0, ch + ro)))  # grease hole on top
    return subtract(block, cutters)


# --------------------------------------------------------------------------------------------
# assemblies


@dataclass(frozen=True)
class PipeRunParams:
    outer_diameter: float = param(30, 150, "pipe outer diameter")
    wall_ratio: float = param(0.05, 0.12, "wall thickness / outer diameter")
    run_length: float = param(150, 400, "horizontal run length between flange faces")
    elbow: bool = choice((True, False), "a 90 degree elbow turning the run upwards")
    rise_ratio: float = param(1.0, 2.5, "vertical leg length after the elbow / outer diameter")
    flange_ratio: float = param(1.8, 2.5, "flange diameter / pipe outer diameter")
    bolts: int = choice((4, 8), "bolt holes per flange")


def build_pipe_run(p: PipeRunParams) -> Manifold:
    ro = p.outer_diameter / 2
    wall = max(2.0, p.wall_ratio * p.outer_diameter)
    ri = ro - wall
    rf = max(p.flange_ratio * ro, ro + 12)
    tf = max(8.0, 0.25 * ro)
    L = p.run_length
    solids: list[Manifold] = []
    bores: list[Manifold] = []
    # horizontal run along x from x=0 to x=L, axis at height rf so the flanges stand on the floor
    solids.append(cylinder(ro, L, (L / 2, 0, 0), axis="x"))
    bores.append(
        cylinder(ri, L + 4, (L / 2 - 2, 0, 0), axis="x")
        if p.elbow
        else cylinder(ri, L + 8, (L / 2, 0, 0), axis="x")
    )
    solids.append(cylinder(rf, tf, (tf / 2, 0, 0), axis="x"))
    ends: list[tuple[str, tuple[float, float, float]]] = [("x", (tf / 2, 0, 0))]
    if p.elbow:
        R = 1.5 * p.outer_diameter
        # bend in the xz-plane from +x at (L, 0, 0) up to +z, centre of the bend at (L, 0, R)
        disk = CrossSection.circle(ro, SEGMENTS).translate((R, 0.0))
        disk_in = CrossSection.circle(ri, SEGMENTS).translate((R, 0.0))
        segs = SEGMENTS * 2

        def bend(cs: CrossSection) -> Manifold:
            m = Manifold.revolve(cs, segs, 90.0)  # arc about z from (R, 0, 0) to (0, R, 0)
            # Rx(90) lays the arc into the xz-plane, (R,0,0)..(0,0,R); Ry(90) turns it to
            # (0,0,-R)..(R,0,0): relative to the bend centre (L, 0, R) it leaves the run at
            # (L, 0, 0) heading +x and ends at (L + R, 0, R) heading +z
            return m.rotate((90.0, 0.0, 0.0)).rotate((0.0, 90.0, 0.0)).translate((L, 0.0, R))

        solids.append(bend(disk))
        bores.append(bend(disk_in))
        rise = max(p.rise_ratio * p.outer_diameter, 2 * tf)
        solids.append(cylinder(ro, rise + 1, (L + R, 0, R + (rise - 1) / 2)))
        bores.append(cylinder(ri, rise + 5, (L + R, 0, R + (rise + 3) / 2)))
        top = R + rise
        solids.append(cylinder(rf, tf, (L + R, 0, top - tf / 2)))
        ends.append(("z", (L + R, 0, top - tf / 2)))
        bores.append(cylinder(ri, 2, (L, 0, 0), axis="x"))
    else:
        solids.append(cylinder(rf, tf, (L - tf / 2, 0, 0), axis="x"))
        ends.append(("x", (L - tf / 2, 0, 0)))
    cutters = list(bores)
    rbc = (ro + rf) / 2 + 0.05 * (rf - ro)
    hole_r = min(0.28 * (rf - ro), 0.3 * 2 * math.pi * rbc / p.bolts)
    for axis, c in ends:
        for h in _bolt_circle(p.bolts, rbc, hole_r, -tf / 2, tf / 2):
            cutters.append((along(h, axis) if axis != "z" else h).translate(c))
    return subtract(union(solids), cutters)


@dataclass(frozen=True)
class BracketOnPlateParams:
    plate_length: float = param(120, 450, "base plate length along x")
    plate_width_ratio: float = param(0.5, 1.0, "base plate width / length")
    plate_thickness: float = param(8, 25, "base plate thickness")
    bracket_height: float = param(50, 250, "bracket vertical leg height")
    bracket_foot_ratio: float = param(0.3, 0.5, "bracket horizontal leg / plate length")
    bracket_width_ratio: float = param(0.4, 0.8, "bracket width / plate width")
    thickness: float = param(5, 16, "bracket sheet thickness")
    bolts: int = count(1, 3, "hex bolts through the bracket foot")
    bolt_diameter: float = param(6, 20, "bolt nominal diameter (M6-M20)")
    ribs: int = count(0, 2, "bracket ribs")


def build_bracket_on_plate(p: BracketOnPlateParams) -> Manifold:
    tp = p.plate_thickness
    W = max(60.0, p.plate_width_ratio * p.plate_length)
    plate = extrude_polygon(rounded_rectangle(p.plate_length, W, 6.0), tp)
    d_corner = min(18.0, 0.08 * W)
    margin = 1.5 * d_corner
    corner_holes = [
        cylinder(d_corner / 2, 3 * tp, (sx * (p.plate_length / 2 - margin), sy * (W / 2 - margin), tp / 2))
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    plate = subtract(plate, corner_holes)
    t = p.thickness
    a = max(p.bracket_foot_ratio * p.plate_length, 3 * t + 3 * p.bolt_diameter)
    bw = max(p.bracket_width_ratio * W, 2.2 * p.bolt_diameter * p.bolts)
    lp = LBracketParams(
        leg_a=a, leg_b=p.bracket_height, width=bw, thickness=t, ribs=p.ribs,
        rib_thickness_ratio=1.0, hole_diameter=0.8 * p.bolt_diameter, holes=p.bolts,
    )  # fmt: skip
    x0 = -a / 2
    bracket = build_l_bracket(lp).translate((x0, 0.0, tp - SINK))
    a_eff = _l_bracket_legs(lp)[0]
    d, ys = _l_bracket_holes(lp)
    # each bolt: a shank slightly wider than its hole (so hole and shank overlap instead of
    # touching) and a hex head (across corners ~1.85 d, height ~0.65 d) sunk into the foot
    bolts = []
    hh = 0.65 * p.bolt_diameter
    for y in ys:
        x = x0 + t + 0.75 * (a_eff - t)
        z_top = tp - SINK + t
        bolts.append(cylinder(d / 2 + 0.2, t + 2 * SINK, (x, y, z_top - t / 2)))
        head = Manifold.cylinder(hh + SINK, max(0.92 * p.bolt_diameter, d / 2 + 1.5), -1.0, 6, True)
        bolts.append(head.translate((x, y, z_top + (hh - SINK) / 2)))
    return union([plate, bracket, *bolts])


# --------------------------------------------------------------------------------------------

FAMILIES: dict[str, PartFamily] = {
    f.name: f
    for f in [
        PartFamily(
            "plate", PlateParams, build_plate, (75, 505), "plate with an edge hole pattern, slots or a pocket"
        ),
        PartFamily(
            "l_bracket", LBracketParams, build_l_bracket, (40, 260), "L-bracket with ribs and bolt holes"
        ),
        PartFamily(
            "u_bracket", UBracketParams, build_u_bracket, (30, 380), "U-bracket / hat channel with holes"
        ),
        PartFamily(
            "flange", FlangeParams, flange_solid, (75, 505), "weld-neck or slip-on flange with a bolt circle"
        ),
        PartFamily("pipe", PipeParams, build_pipe, (95, 505), "straight pipe, square or bevelled ends"),
        PartFamily("elbow", ElbowParams, build_elbow, (25, 900), "45 or 90 degree pipe elbow"),
        PartFamily("tee", TeeParams, build_tee, (40, 700), "equal or reducing pipe tee"),
        PartFamily("reducer", ReducerParams, build_reducer, (30, 500), "concentric pipe reducer"),
        PartFamily("shaft", ShaftParams, build_shaft, (30, 500), "stepped shaft with chamfers and a keyway"),
        PartFamily("gear", GearParams, build_gear, (40, 345), "spur gear with bore, keyway, hub, web holes"),
        PartFamily("beam", BeamParams, build_beam, (140, 505), "I, H or C beam with web holes"),
        PartFamily("housing", HousingParams, build_housing, (55, 610), "housing with pocket, bosses, feet"),
        PartFamily("valve_body", ValveParams, build_valve, (45, 650), "flanged globe or gate valve body"),
        PartFamily(
            "bearing_block",
            BearingBlockParams,
            build_bearing_block,
            (40, 800),
            "pillow-block bearing housing",
        ),
        PartFamily(
            "pipe_run",
            PipeRunParams,
            build_pipe_run,
            (140, 900),
            "assembly: pipe run with flanges and an elbow",
        ),
        PartFamily(
            "bracket_on_plate",
            BracketOnPlateParams,
            build_bracket_on_plate,
            (110, 460),
            "assembly: bracket bolted to a plate",
        ),
    ]
}


#: the families of the fixed synthetic test split, in its round-robin order
LEGACY_FAMILIES: tuple[str, ...] = tuple(FAMILIES)

# the solid families import this module's field helpers, so they join the registry last
from models.data.solids import SOLID_FAMILIES  # noqa: E402

FAMILIES.update(SOLID_FAMILIES)


def get_family(name: str) -> PartFamily:
    try:
        return FAMILIES[name]
    except KeyError:
        raise UnknownComponent("part family", name, list(FAMILIES)) from None


def part_params(family: str, seed: int):
    """The parameters ``make_part(family, seed)`` uses (a frozen dataclass instance).

    Builds the part, because a draw that fails the checks is replaced (see ``make_part``).
    """
    return _build(family, seed)[1]


def params_dict(params) -> dict:
    """JSON-friendly dict of a parameter dataclass."""
    return {k: (v.item() if hasattr(v, "item") else v) for k, v in asdict(params).items()}


def check_part(mesh: trimesh.Trimesh) -> None:
    """Raise PartCheckFailed unless the mesh is watertight, one body, consistently wound, volume > 0."""
    problems = []
    if not mesh.is_watertight:
        problems.append("not watertight")
    if not mesh.is_winding_consistent:
        problems.append("inconsistent winding")
    if mesh.body_count != 1:
        problems.append(f"{mesh.body_count} bodies")
    if not mesh.volume > 0:
        problems.append(f"volume {mesh.volume:.3g}")
    if problems:
        raise PartCheckFailed("generated part failed its checks: " + ", ".join(problems))


#: draws tried per seed before giving up; a draw is replaced only when its part fails the checks
MAX_ATTEMPTS = 5


def _attempt(fam: PartFamily, family: str, seed: int, attempt: int) -> tuple[trimesh.Trimesh, Any]:
    # attempt 0 draws from default_rng(seed) itself, so a part that passes first time never changes
    rng = np.random.default_rng(seed if attempt == 0 else [seed, attempt])
    params = sample_params(fam.params, rng)
    solid = fam.build(params)
    if solid.status().name != "NoError" or solid.is_empty():
        raise PartCheckFailed(f"{family} seed {seed}: CSG failed ({solid.status().name})")
    mesh = to_trimesh(solid)
    lo, hi = mesh.bounds
    mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    check_part(mesh)
    return mesh, params


def _build(family: str, seed: int) -> tuple[trimesh.Trimesh, Any]:
    fam = get_family(family)
    errors = []
    for attempt in range(MAX_ATTEMPTS):
        try:
            mesh, params = _attempt(fam, family, seed, attempt)
        except PartCheckFailed as e:
            errors.append(e.message)
            continue
        mesh.metadata.update(
            {"family": family, "seed": int(seed), "params": params_dict(params), "attempt": attempt}
        )
        return mesh, params
    raise PartCheckFailed(
        f"{family} seed {seed}: no valid part in {MAX_ATTEMPTS} draws", details={"errors": errors}
    )


def make_part(family: str, seed: int) -> trimesh.Trimesh:
    """Build part ``seed`` of ``family``: (V, 3) float64 vertices in mm, resting on z = 0, centred in x, y.

    Deterministic: the same (family, seed) gives bit-identical vertices and faces. Parameters are
    drawn with ``np.random.default_rng(seed)``; in the rare case (about 1 in 150 plates, where
    large holes cut an island free) that the part fails its checks, the draw is replaced by one
    from ``default_rng([seed, attempt])``, up to ``MAX_ATTEMPTS`` draws.
    ``mesh.metadata`` holds ``family``, ``seed``, ``params`` (a dict) and ``attempt``.
    Raises UnknownComponent for an unknown family and PartCheckFailed if every draw fails.
    """
    return _build(family, seed)[0]
