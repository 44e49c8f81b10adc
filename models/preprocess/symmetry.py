"""Mirror symmetry of a partial scan, checked against the space the scanners saw empty.

Most machined and cast parts have a plane of mirror symmetry; on a one-sided scan, reflecting the
seen surface about such a plane predicts the unseen side (Thrun & Wegbreit, "Shape from Symmetry",
ICCV 2005; Mitra et al., "Partial and Approximate Symmetry Detection for 3D Geometry", SIGGRAPH
2006). A plane is a hypothesis, so it is scored the way Thrun & Wegbreit score it: a reflected
point that lands on the seen surface with a matching normal supports it, one that lands in space
a scanner looked through contradicts it, and one that lands where no scanner could see is
neutral (that is the prediction). Without lines of sight only the support is measured.

The search is exhaustive over a small candidate set: plane normals from the principal axes of the
points and of their normals (a box's face normals) and an even spread over the half sphere, each
at offsets spanning the points' extent, then the best offset refined. A second plane nearly
orthogonal to those before is kept when it scores too, up to three (a box seen on two faces needs
the two planes between its faces; the third, along the faces, adds nothing but costs nothing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

from models.ops.knn import KnnIndex


@dataclass(frozen=True)
class SymmetryConfig:
    """Search and acceptance settings (the distance tolerance is the caller's)."""

    sample: int = 600
    """points reflected per candidate plane"""
    spread_directions: int = 24
    """plane normals spread evenly over the half sphere, beside the principal axes"""
    offsets: int = 24
    """plane offsets per normal across the points' extent"""
    min_support: float = 0.3
    """share of reflected points that must land on the seen surface with a matching normal"""
    max_violation: float = 0.03
    """share of reflected points that may land in space a scanner saw empty"""
    normal_agreement: float = 0.7
    """cosine between a reflected normal and the nearest seen point's normal to count as support"""
    orthogonal: float = 0.25
    """|cos| between a further plane's normal and those before at most this"""
    max_planes: int = 3
    """planes kept at most"""


@dataclass(frozen=True)
class MirrorPlane:
    """The plane ``x . normal = offset`` (unit normal) and how well the scan agrees with it."""

    normal: np.ndarray
    offset: float
    support: float
    violation: float

    def reflect(self, points: Float[np.ndarray, "N 3"]) -> np.ndarray:
        """(N, 3) points mirrored about the plane."""
        p = np.asarray(points, dtype=np.float32)
        d = p @ self.normal - self.offset
        return (p - 2.0 * d[:, None] * self.normal[None]).astype(np.float32)

    def reflect_directions(self, vectors: Float[np.ndarray, "N 3"]) -> np.ndarray:
        """(N, 3) direction vectors (normals) mirrored about the plane."""
        v = np.asarray(vectors, dtype=np.float32)
        return (v - 2.0 * (v @ self.normal)[:, None] * self.normal[None]).astype(np.float32)


def _merit(support: float, violation: float) -> float:
    """How candidate planes are ranked: a contradiction by seen-empty space outweighs support."""
    return support - 3.0 * violation


def _half_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = i / n  # z in (0, 1]: one of each antipodal pair
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _principal_axes(v: np.ndarray) -> np.ndarray:
    c = v - v.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    return vecs.T


def _second_moment_axes(v: np.ndarray) -> np.ndarray:
    _, vecs = np.linalg.eigh(v.T @ v)
    return vecs.T


def candidate_normals(points: np.ndarray, normals: np.ndarray, spread: int) -> np.ndarray:
    """(K, 3) unit plane normals: principal axes of the points and of the normals, then an even
    spread over the half sphere.
    """
    dirs = np.concatenate([_principal_axes(points), _second_moment_axes(normals), _half_sphere(spread)])
    return (dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).astype(np.float32)


class _Scorer:
    def __init__(
        self,
        points,
        normals,
        index: KnnIndex,
        index_normals,
        free_test,
        tolerance: float,
        config: SymmetryConfig,
    ):
        self.points, self.normals, self.index, self.index_normals = points, normals, index, index_normals
        self.free_test, self.tolerance, self.config = free_test, tolerance, config

    def __call__(self, plane_normal: np.ndarray, offset: float) -> tuple[float, float]:
        plane = MirrorPlane(plane_normal, offset, 0.0, 0.0)
        mirrored = plane.reflect(self.points)
        result = self.index.query(mirrored, 1)
        close = result.dists[:, 0] < self.tolerance
        agree = np.einsum(
            "ij,ij->i", plane.reflect_directions(self.normals), self.index_normals[result.idx[:, 0]]
        )
        support = float(np.mean(close & (agree > self.config.normal_agreement)))
        violation = float(np.mean(self.free_test(mirrored))) if self.free_test is not None else 0.0
        return support, violation


def find_mirror_planes(
    points: Float[np.ndarray, "N 3"],
    normals: Float[np.ndarray, "N 3"],
    tolerance: float,
    free_test=None,
    config: SymmetryConfig = SymmetryConfig(),
    seed: int = 0,
) -> list[MirrorPlane]:
    """Up to ``config.max_planes`` mirror planes of a scan, best first; empty when none is supported.

    points: (N, 3) float32; normals: (N, 3) unit, outward; tolerance: distance (points' units) at
    which a reflected point lies on the seen surface; free_test: callable (M, 3) -> (M,) bool, True
    where a scanner saw the space empty (``None``: no lines of sight).
    """
    p = np.asarray(points, dtype=np.float32)
    n = np.asarray(normals, dtype=np.float32)
    if len(p) < 20:
        return []
    index = KnnIndex(p)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(p), min(config.sample, len(p)), replace=False)
    score = _Scorer(p[pick], n[pick], index, n, free_test, tolerance, config)

    candidates = []
    for m in candidate_normals(p, n, config.spread_directions):
        s = p @ m
        lo, hi = float(s.min()), float(s.max())
        step = (hi - lo) / config.offsets
        for offset in lo + step * (np.arange(config.offsets) + 0.5):
            candidates.append((_merit(*score(m, float(offset))), m, float(offset), step))
    candidates.sort(key=lambda c: -c[0])

    planes: list[MirrorPlane] = []
    for _, m, offset, step in candidates:
        if planes and any(abs(float(m @ q.normal)) > config.orthogonal for q in planes):
            continue
        best = max(
            (score(m, float(o)) + (float(o),) for o in offset + step * np.linspace(-0.5, 0.5, 9)),
            key=lambda r: _merit(r[0], r[1]),
        )
        support, violation, offset = best
        if support < config.min_support or violation > config.max_violation:
            break
        planes.append(MirrorPlane(m, offset, support, violation))
        if len(planes) == config.max_planes:
            break
    return planes


def mirrored_points(
    points: Float[np.ndarray, "N 3"],
    normals: Float[np.ndarray, "N 3"],
    planes: list[MirrorPlane],
    free_test=None,
) -> tuple[np.ndarray, np.ndarray]:
    """The scan reflected about each plane and each combination of them, points a scanner saw
    empty dropped -> (M, 3) points, (M, 3) normals, float32.
    """
    p = np.asarray(points, dtype=np.float32)
    n = np.asarray(normals, dtype=np.float32)
    out_p, out_n = [], []
    images = [(p, n)]
    for plane in planes:
        images += [(plane.reflect(q), plane.reflect_directions(v)) for q, v in images]
    for q, v in images[1:]:
        keep = ~free_test(q) if free_test is not None else np.ones(len(q), dtype=bool)
        out_p.append(q[keep])
        out_n.append(v[keep])
    if not out_p:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32)
    return np.concatenate(out_p), np.concatenate(out_n)
