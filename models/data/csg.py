"""Small constructive-solid-geometry vocabulary over manifold3d, in millimetres.

Every helper returns a ``manifold3d.Manifold``; booleans stay exact and manifold, so every part
built from these is watertight by construction (``make_part`` still checks it). Axis
conventions: z is up (parts rest on z = 0 once placed), cylinders are built along z and turned
with ``along``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import trimesh
from manifold3d import CrossSection, Manifold

#: facets per full circle for round features; 48 keeps a 500 mm flange within 0.3 mm of a true
#: circle while a part stays a few thousand triangles (fast to scan and to sample)
SEGMENTS = 48


def box(size: Sequence[float], center: Sequence[float] = (0.0, 0.0, 0.0)) -> Manifold:
    """An axis-aligned box of ``size`` (x, y, z) centred on ``center``."""
    return Manifold.cube(tuple(float(s) for s in size), center=True).translate(tuple(map(float, center)))


def cylinder(
    radius: float,
    height: float,
    center: Sequence[float] = (0.0, 0.0, 0.0),
    axis: str = "z",
    radius_top: float | None = None,
    segments: int = SEGMENTS,
) -> Manifold:
    """A cylinder (or frustum when ``radius_top`` is given) of ``height`` along ``axis``, centred on ``center``."""
    top = -1.0 if radius_top is None else float(radius_top)
    c = Manifold.cylinder(float(height), float(radius), top, segments, True)
    return along(c, axis).translate(tuple(map(float, center)))


def ellipsoid(
    radii: Sequence[float] | np.ndarray, center: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0)
) -> Manifold:
    """An axis-aligned ellipsoid with semi-axes ``radii`` (x, y, z), centred on ``center``."""
    sphere = Manifold.sphere(1.0, SEGMENTS).scale(tuple(float(r) for r in radii))
    return sphere.translate(tuple(float(c) for c in center))


def tube(
    outer: float, inner: float, height: float, center: Sequence[float] = (0.0, 0.0, 0.0), axis: str = "z"
) -> Manifold:
    """A hollow cylinder (outer and inner radius) of ``height`` along ``axis``."""
    m = revolve_profile(
        [(inner, -height / 2), (outer, -height / 2), (outer, height / 2), (inner, height / 2)]
    )
    return along(m, axis).translate(tuple(map(float, center)))


def along(m: Manifold, axis: str) -> Manifold:
    """Turn a z-aligned solid so that its axis becomes ``axis`` ("x", "y" or "z")."""
    rotations = {"z": (0.0, 0.0, 0.0), "x": (0.0, 90.0, 0.0), "y": (-90.0, 0.0, 0.0)}
    r = rotations[axis]
    return m if axis == "z" else m.rotate(r)


def revolve_profile(
    profile: Sequence[tuple[float, float]], segments: int = SEGMENTS, degrees: float = 360.0
) -> Manifold:
    """Revolve a closed (r, z) polygon (counter-clockwise, r >= 0) about the z axis."""
    pts = [(float(r), float(z)) for r, z in profile]
    if _signed_area(pts) < 0:
        pts = pts[::-1]
    return Manifold.revolve(CrossSection([pts]), segments, float(degrees))


def drop_repeated(points: Sequence[tuple[float, float]], tol: float = 1e-6) -> list[tuple[float, float]]:
    """``points`` without a point that repeats its predecessor within ``tol`` in both coordinates
    (a profile with equal neighbouring radii), which a polygon must not hold.
    """
    kept = [points[0]]
    for q in points[1:]:
        if abs(q[0] - kept[-1][0]) > tol or abs(q[1] - kept[-1][1]) > tol:
            kept.append(q)
    return kept


def extrude_polygon(polygon: Sequence[tuple[float, float]], height: float, z0: float = 0.0) -> Manifold:
    """Extrude a closed (x, y) polygon from ``z0`` to ``z0 + height``."""
    pts = [(float(x), float(y)) for x, y in polygon]
    if _signed_area(pts) < 0:
        pts = pts[::-1]
    return Manifold.extrude(CrossSection([pts]), float(height)).translate((0.0, 0.0, float(z0)))


def extrude_yz(section: CrossSection, length: float) -> Manifold:
    """Extrude a cross-section drawn in world (y, z) along x, centred on x = 0."""
    m = Manifold.extrude(section, float(length)).translate((0.0, 0.0, -float(length) / 2))
    # (a, b, w) -Rx(90)-> (a, -w, b) -Rz(90)-> (w, a, b): section coordinates become (y, z)
    return m.rotate((90.0, 0.0, 0.0)).rotate((0.0, 0.0, 90.0))


def union(parts: Iterable[Manifold]) -> Manifold:
    items = list(parts)
    return Manifold.batch_boolean(items, _op("Add")) if len(items) > 1 else items[0]


def subtract(base: Manifold, cutters: Iterable[Manifold]) -> Manifold:
    items = list(cutters)
    if not items:
        return base
    return base - union(items)


def rounded_rectangle(w: float, h: float, r: float, segments: int = SEGMENTS) -> list[tuple[float, float]]:
    """(x, y) outline of a ``w`` x ``h`` rectangle centred on the origin with corner radius ``r``."""
    r = min(r, 0.49 * min(w, h))
    pts: list[tuple[float, float]] = []
    quarter = max(2, segments // 4)
    corners = [
        (w / 2 - r, h / 2 - r, 0.0),
        (-w / 2 + r, h / 2 - r, 90.0),
        (-w / 2 + r, -h / 2 + r, 180.0),
        (w / 2 - r, -h / 2 + r, 270.0),
    ]
    for cx, cy, a0 in corners:
        for i in range(quarter + 1):
            a = math.radians(a0 + 90.0 * i / quarter)
            pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
    return pts


def slot(
    length: float, width: float, height: float, center: Sequence[float], angle_deg: float = 0.0
) -> Manifold:
    """A through-slot cutter (stadium outline) of overall ``length`` along x, rotated about z."""
    r = width / 2
    outline = rounded_rectangle(max(length, width + 1e-3), width, r * 0.999)
    m = extrude_polygon(outline, height, -height / 2).rotate((0.0, 0.0, float(angle_deg)))
    return m.translate(tuple(map(float, center)))


def to_trimesh(m: Manifold) -> trimesh.Trimesh:
    """Convert a manifold to a trimesh (vertices float64, shared vertices merged, normals outward)."""
    mesh = m.to_mesh()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    return trimesh.Trimesh(vertices, faces, process=True)


def _signed_area(pts: Sequence[tuple[float, float]]) -> float:
    a = 0.0
    for (x0, y0), (x1, y1) in zip(pts, list(pts[1:]) + [pts[0]]):
        a += x0 * y1 - x1 * y0
    return 0.5 * a


def _op(name: str):
    from manifold3d import OpType

    return getattr(OpType, name)
