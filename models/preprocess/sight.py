"""Lines of sight: the space a scanner saw empty, as a constraint on every reconstruction.

A return at range ``r`` along a ray from a scanner means nothing was in front of it: the ray
passed through empty space from the scanner up to ``r`` (Curless-Levoy space carving; Kazhdan et
al., "Poisson Surface Reconstruction with Envelope Constraints", SGP 2020). Per scanner view the
returns are binned into a spherical range image around the scanner (azimuth x elevation, bins a
couple of the view's own angular steps wide); a query point is

- ``FREE`` when, in some view, its direction falls in an observed bin and it is nearer to the
  scanner than that bin's depth minus a margin;
- ``NEAR`` (near surface) when it lies within the margin of an observed depth;
- ``BEHIND`` when it lies behind a bin's own returns (occluded by the seen surface: inside the
  part or behind it, no scanner can tell);
- ``UNKNOWN`` otherwise (a direction no scanner had a return in: never looked at).

A gridded scan records the directions it fired into without a return
(``PointCloud.no_return_directions``); with ``SightConfig.no_return_rays`` (``sight_lines=misses``)
those farther than ``no_return_gap_bins`` from every return are empty along the whole ray, a
visual hull per view. Without a grid, ``SightConfig.empty_rays`` infers them from the gaps
between returns. Both are off by default: grazing-incidence dropouts are no-returns on the part
itself (docs/adr/0003-lines-of-sight.md).

Conservative by construction, because carving the true object is the one error that cannot be
undone: a bin's depth is the smallest range among its own returns and those of its neighbours
(so at a silhouette or a depth step the nearer surface wins); bins without a return are unknown
(a dropout at grazing incidence or on a dark surface says nothing); the margin is a few times the
view's measured ranging noise plus a few point spacings.

Poses are trusted only where they can be a viewpoint, by the rule the normals use
(``models.pipeline.estimate_oriented_normals``): no scanner position inside the points' bounding
box (a placeholder such as PCD's ``VIEWPOINT 0 0 0`` on a cloud centred at the origin), not
several views at one position, and a per-point scan index when there is more than one position
(``metrics.sight_lines`` says why a scan was not used). A single depth camera at the origin of
its own frame, outside the points, is a real viewpoint. The channels (``classify``) are
what a learned prior takes as input.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from jaxtyping import Float

from models.modes import SightMode
from models.ops.knn import KnnIndex
from models.preprocess.normals import noise_estimate
from models.structures import PointCloud

UNKNOWN, NEAR, FREE, BEHIND = 0, 1, 2, 3

#: the depth of a direction that returned nothing: farther than anything a query can be
EMPTY_RAY = np.float32(3.0e38)


@dataclass(frozen=True)
class SightConfig:
    """How conservative the free-space test is."""

    bin_steps: float = 2.0
    """range-image bin width in the view's median spacing between returns on the image (so a bin
    on a surface holds about ``bin_steps``^2 returns)"""
    min_bin_returns: int = 2
    """a bin with fewer returns than this is unknown (a stray outlier is alone in its bin)"""
    dilate_bins: int = 1
    """a bin's depth is the minimum over this many neighbouring bins each way"""
    hole_bins: int = 1
    """a bin within this many bins of one without returns says nothing about free space (the hole
    may be a nearer surface that returned nothing: a wall seen at grazing incidence in front of the
    floor seen through a bore)"""
    noise_sigmas: float = 3.0
    """margin in front of the observed depth: this many times the view's ranging noise ..."""
    spacing_margin: float = 3.0
    """... plus this many point spacings"""
    empty_rays: bool = False
    """directions inside a view's window with no return near them are empty along the whole ray
    (what the scanner saw beside the part: a visual hull per view). Off by default: grazing
    dropout leaves holes many bins wide on the part itself, which no gap threshold tells from the
    part's silhouette (docs/adr/0003-lines-of-sight.md)"""
    gap_bins: float = 3.0
    """with ``empty_rays`` or ``no_return_rays``: only bins farther than this many bins from every
    return count"""
    no_return_rays: bool = False
    """a gridded scan's no-return directions (``PointCloud.no_return_directions``: the scanner
    fired there and nothing came back) that lie more than ``no_return_gap_bins`` from every
    return are empty along the whole ray"""
    no_return_gap_bins: float = 10.0
    """with ``no_return_rays``: the bins nearer a return than this may be a grazing dropout on the
    part (docs/adr/0003-lines-of-sight.md)"""
    no_return_models: tuple[str, ...] = ("spherical",)
    """whose no-returns count (``meta["no_return_model"]``): a scanner's sweep, whose beam leaves
    and returns on one axis; not a structured-light camera's (``pinhole``), whose no-returns are
    also the projector's shadows on surfaces the camera sees"""
    no_return_pad_bins: int = 8
    """the range image reaches this many bins beyond ``no_return_gap_bins`` from the returns when
    no-return directions are known (the space beside the part's silhouette they say is empty)"""
    min_view_points: int = 50
    """a view with fewer returns is not used"""
    spacing_sample: int = 4096
    """points used per view to measure its spacing, angular step and noise"""
    gnomonic_max_deg: float = 35.0
    """a view whose returns all lie within this angle of their mean direction is binned on its
    tangent plane (cheaper per query than azimuth and elevation); wider views spherically"""
    max_layered_share: float = 0.15
    """a pose is no viewpoint when more than this share of its returns lie far behind another
    return of their own bin (``layered_share``): a scanner sees only the first surface along a ray"""


@dataclass
class _View:
    origin: np.ndarray  # (3,) float64
    azimuth: float  # centre azimuth (radians) the spherical bins are measured from
    basis: np.ndarray | None  # (3, 3) float32 rows: view axis and image axes (gnomonic), or None
    az0: float
    el0: float
    step: float  # bin width (radians)
    depth: np.ndarray  # (H, W) float32 dilated minimum range; inf where no return
    own_depth: np.ndarray  # (H, W) float32 the bin's own farthest return; inf where none
    margin: float
    no_return_bins: int = 0  # bins the scanner fired into without a return
    empty_ray_bins: int = 0  # bins whose whole ray counts as empty


@dataclass
class SightLines:
    """Per-view range images of one scan (frame and units of the points it was built from)."""

    views: list[_View]
    config: SightConfig

    def transformed(self, center: np.ndarray, scale: float) -> SightLines:
        """The same lines of sight in the frame ``(x - center) * scale`` (a uniform scale and a
        shift keep every direction: only origins, depths and margins change).
        """
        c = np.asarray(center, dtype=np.float64)
        views = [
            replace(
                view,
                origin=(view.origin - c) * scale,
                depth=(view.depth * np.float32(scale)).astype(np.float32),
                own_depth=(view.own_depth * np.float32(scale)).astype(np.float32),
                margin=view.margin * scale,
            )
            for view in self.views
        ]
        return SightLines(views=views, config=self.config)

    def classify(self, query: Float[np.ndarray, "M 3"]) -> np.ndarray:
        """(M,) int8: ``FREE`` (2), ``NEAR`` (1), ``BEHIND`` (3) or ``UNKNOWN`` (0), the most
        informative over views (free wins over near, near over behind: a point seen through by one
        scanner is empty whatever another saw).
        """
        q = np.asarray(query, dtype=np.float32).reshape(-1, 3)
        label = np.zeros(len(q), dtype=np.int8)
        for view in self.views:
            r, depth, own = self._lookup(view, q, view.depth, view.own_depth)
            seen = np.isfinite(depth)
            free = seen & (r < depth - view.margin)
            # between the conservative free boundary and the bin's own farthest return
            near = seen & ~free & (r <= own + view.margin)
            # behind a bin's own returns, trusted for free space or not (a bin beside a dropout
            # still has a surface in front of what lies behind it)
            behind = np.isfinite(own) & (r > own + view.margin)
            label = np.where(behind & (label == UNKNOWN), BEHIND, label)
            label = np.where(near & ((label == UNKNOWN) | (label == BEHIND)), NEAR, label)
            label = np.where(free, FREE, label)
        return label

    def free(self, query: Float[np.ndarray, "M 3"]) -> np.ndarray:
        """(M,) bool: some scanner looked through this point."""
        q = np.asarray(query, dtype=np.float32).reshape(-1, 3)
        out = np.zeros(len(q), dtype=bool)
        todo = np.arange(len(q))
        for view in self.views:
            r, depth = self._lookup(view, q[todo], view.depth)
            hit = np.isfinite(depth) & (r < depth - view.margin)
            out[todo[hit]] = True
            todo = todo[~hit]
        return out

    @staticmethod
    def _lookup(view: _View, q: np.ndarray, *images: np.ndarray) -> tuple[np.ndarray, ...]:
        """(M,) range of each query from the view's scanner, then (M,) the query's bin value in
        each of ``images`` ((H, W) range images of the view; inf outside the window).
        """
        # float32 is ample for a bin of a few milliradians and halves the cost of the trig
        d = q - view.origin.astype(np.float32)
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        az, el = _image_coords(d, r, view.azimuth, view.basis)
        h, w = view.depth.shape
        i = ((el - np.float32(view.el0)) / np.float32(view.step)).astype(np.int64)
        j = ((az - np.float32(view.az0)) / np.float32(view.step)).astype(np.int64)
        # truncation equals floor for the non-negative indices that are kept
        # NaN coordinates (behind a narrow view's scanner) fail both comparisons
        inside = (el >= view.el0) & (i < h) & (az >= view.az0) & (j < w) & (r > 0)
        i, j = i[inside], j[inside]
        values = []
        for image in images:
            value = np.full(len(q), np.inf, dtype=np.float32)
            value[inside] = image[i, j]
            values.append(value)
        return (r, *values)


def _image_coords(
    d: np.ndarray, r: np.ndarray, centre_azimuth: float, basis: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Range-image coordinates of directions ``d`` (M, 3) float32: the tangent-plane (gnomonic)
    coordinates of a narrow view (no trigonometry per query; directions behind the scanner map
    to NaN, which no bin holds), else relative azimuth and elevation.
    """
    if basis is None:
        return _angles(d, r, centre_azimuth)
    ahead = d @ basis[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(ahead > 0, 1.0 / ahead, np.nan).astype(np.float32)
    return (d @ basis[1]) * inv, (d @ basis[2]) * inv


def _angles(d: np.ndarray, r: np.ndarray, centre_azimuth: float) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth relative to ``centre_azimuth`` in (-pi, pi] and elevation of directions ``d``."""
    az = np.arctan2(d[:, 1], d[:, 0]) - d.dtype.type(centre_azimuth)
    az = (az + np.pi) % (2 * np.pi) - np.pi
    el = np.arcsin(np.clip(d[:, 2] / np.maximum(r, 1e-30), -1.0, 1.0))
    return az, el


def usable_poses(cloud: PointCloud, inside_allowed: bool = False) -> tuple[bool, str]:
    """Whether the cloud's scanner poses can be lines of sight, and why not. ``inside_allowed``:
    a pose inside the points' bounding box is no reason to refuse (a scanner standing in the room
    it scanned; the layered-returns test still refuses a pose that is no viewpoint).
    """
    poses = cloud.scanner_positions
    if poses is None or len(poses) == 0:
        return False, "no scanner poses"
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(poses).all():
        return False, "non-finite scanner poses"
    if len(poses) > 1 and np.allclose(poses, poses[0]):
        return False, "placeholder scanner poses (several views at one position)"
    lo, hi = cloud.points.min(axis=0), cloud.points.max(axis=0)
    if not inside_allowed and ((poses >= lo) & (poses <= hi)).all(axis=1).any():
        return False, "a scanner pose lies inside the points' bounding box (not a viewpoint)"
    if len(poses) > 1 and cloud.scan_index is None:
        return False, "several scanner poses but no per-point scan index"
    if cloud.scan_index is not None:
        si = np.asarray(cloud.scan_index)
        if len(si) != len(cloud) or si.min(initial=0) < 0 or si.max(initial=0) >= len(poses):
            return False, "scan index does not match the scanner poses"
    reason = implausible_viewpoint(cloud)
    if reason is not None:
        return False, reason
    return True, "scanner poses"


def implausible_viewpoint(cloud: PointCloud, config: SightConfig | None = None) -> str | None:
    """Why one of the cloud's scanner poses cannot be where its returns were seen from
    (``layered_share`` above ``max_layered_share``), or None. The cloud has poses; several poses
    need a scan index (views without one are not checked).
    """
    config = config or SightConfig()
    poses = np.asarray(cloud.scanner_positions, dtype=np.float64).reshape(-1, 3)
    if len(poses) > 1 and cloud.scan_index is None:
        return None
    points = np.asarray(cloud.points, dtype=np.float64)
    scan_index = np.zeros(len(points), np.int64) if cloud.scan_index is None else np.asarray(cloud.scan_index)
    for s, origin in enumerate(poses):
        own = points[scan_index == s]
        if len(own) >= config.min_view_points and (share := layered_share(own, origin, config)) > (
            config.max_layered_share
        ):
            return (
                f"scanner pose {s} sees {share:.0%} of its returns behind nearer ones along the same "
                "ray (not a viewpoint: a placeholder pose?)"
            )
    return None


def layered_share(points: np.ndarray, origin: np.ndarray, config: SightConfig | None = None) -> float:
    """Share of a view's returns (N, 3) that lie behind another return of their own range-image
    bin by more than a tenth of the view's extent. A scanner returns the first surface along each
    ray, so a genuine view has almost none (a few at silhouette edges); a pose that is no viewpoint
    (an identity pose under the part, say) bins front and back surfaces together.
    """
    config = config or SightConfig()
    p = np.asarray(points, dtype=np.float64)
    d32 = (p - np.asarray(origin, np.float64)).astype(np.float32)
    r = np.sqrt(np.einsum("ij,ij->i", d32, d32))
    centre = d32.mean(axis=0)
    basis = _narrow_view_basis(d32, r, config.gnomonic_max_deg)
    az, el = _image_coords(d32, r, float(np.arctan2(centre[1], centre[0])), basis)
    pick = np.random.default_rng(0).choice(len(p), min(len(p), config.spacing_sample), replace=False)
    image = np.stack([az, el, np.zeros_like(az)], axis=1).astype(np.float32)
    r8 = KnnIndex(image).query(image[pick], min(9, len(p))).dists[:, -1].astype(np.float64)
    step = max(config.bin_steps * float(np.median(r8)) * np.sqrt(np.pi / 8.0), 1e-9)
    i = np.floor((el - el.min()) / step).astype(np.int64)
    j = np.floor((az - az.min()) / step).astype(np.int64)
    flat = i * (int(j.max()) + 1) + j
    nearest = np.full(int(flat.max()) + 1, np.inf)
    np.minimum.at(nearest, flat, r)
    extent = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    return float(np.mean(r - nearest[flat] > 0.1 * extent))


def build_sight_lines(
    cloud: PointCloud, config: SightConfig = SightConfig(), inside_allowed: bool = False
) -> SightLines | None:
    """The range images of ``cloud``'s views; None when its poses cannot be used (``usable_poses``,
    ``inside_allowed`` passed on) or no view has ``min_view_points`` returns.

    cloud: points (N, 3) with scanner_positions (S, 3) in the same frame, scan_index (N,) when S > 1.
    """
    ok, _ = usable_poses(cloud, inside_allowed)
    if not ok:
        return None
    poses = np.asarray(cloud.scanner_positions, dtype=np.float64).reshape(-1, 3)
    points = np.asarray(cloud.points, dtype=np.float64)
    scan_index = np.zeros(len(points), np.int64) if cloud.scan_index is None else np.asarray(cloud.scan_index)
    no_returns = cloud.no_return_directions
    if cloud.meta.get("no_return_model") not in config.no_return_models:
        no_returns = None
    views = []
    for s, origin in enumerate(poses):
        p = points[scan_index == s]
        if len(p) < config.min_view_points:
            continue
        missed = None if no_returns is None else no_returns[cloud.no_return_scan_index == s]
        views.append(_build_view(p, origin, config, seed=s, no_returns=missed))
    if not views:
        return None
    return SightLines(views=views, config=config)


def _build_view(
    p: np.ndarray, origin: np.ndarray, config: SightConfig, seed: int, no_returns: np.ndarray | None = None
) -> _View:
    d = p - origin
    centre = d.mean(axis=0)
    centre_az = float(np.arctan2(centre[1], centre[0]))
    # the same float32 arithmetic as the lookups, so a return falls in its own bin there too
    d32 = d.astype(np.float32)
    r = np.sqrt(np.einsum("ij,ij->i", d32, d32))
    basis = _narrow_view_basis(d32, r, config.gnomonic_max_deg)
    az, el = _image_coords(d32, r, centre_az, basis)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(p), min(len(p), config.spacing_sample), replace=False)
    sample = p[pick]
    spacing = float(np.median(KnnIndex(p.astype(np.float32)).query(sample.astype(np.float32), 2).dists[:, 1]))
    # the returns' spacing on the range image, from the radius holding 8 neighbours (a nearest
    # neighbour distance would halve it for an irregular or subsampled scan): pi r8^2 = 8 / density
    image = np.stack([az, el, np.zeros_like(az)], axis=1).astype(np.float32)
    r8 = KnnIndex(image).query(image[pick], min(9, len(p))).dists[:, -1].astype(np.float64)
    image_step = float(np.median(r8)) * np.sqrt(np.pi / 8.0)
    step = max(config.bin_steps * image_step, 1e-6)
    sigma = noise_estimate(p.astype(np.float32), sample=config.spacing_sample, seed=seed) * spacing
    margin = config.noise_sigmas * sigma + config.spacing_margin * spacing
    # one bin of slack around the returns so that lookups at the window's edge land inside; more
    # where the scan says which directions beside the returns came back empty
    known_empty = config.no_return_rays and no_returns is not None and len(no_returns) > 0
    pad = int(np.ceil(config.no_return_gap_bins)) + config.no_return_pad_bins if known_empty else 1
    az0, el0 = float(az.min()) - pad * step, float(el.min()) - pad * step
    w = int(np.floor((az.max() - az0) / step)) + 1 + pad
    h = int(np.floor((el.max() - el0) / step)) + 1 + pad
    i = ((el - np.float32(el0)) / np.float32(step)).astype(np.int64)
    j = ((az - np.float32(az0)) / np.float32(step)).astype(np.int64)
    depth = np.full((h, w), np.inf, dtype=np.float64)
    np.minimum.at(depth, (i, j), r)
    counts = np.zeros((h, w), dtype=np.int32)
    np.add.at(counts, (i, j), 1)
    # a lone return is as likely a stray outlier (inside the part, where it would carve) as a
    # surface: such a bin says nothing
    depth[counts < config.min_bin_returns] = np.inf
    observed = np.isfinite(depth)
    own = np.full((h, w), -np.inf, dtype=np.float64)
    np.maximum.at(own, (i, j), r)
    own[~observed] = np.inf
    if config.dilate_bins > 0:
        from scipy.ndimage import minimum_filter

        size = 2 * config.dilate_bins + 1
        depth = np.where(observed, minimum_filter(depth, size=size, mode="constant", cval=np.inf), np.inf)
    if config.hole_bins > 0:
        from scipy.ndimage import binary_erosion

        # a bin next to one without returns may be a dropout of a nearer surface (grazing incidence)
        # that hides part of this bin's cone: its depth is not trusted for free space
        trusted = binary_erosion(observed, np.ones((2 * config.hole_bins + 1,) * 2, bool), border_value=0)
        depth = np.where(trusted, depth, np.inf)
    fired_empty = np.zeros((h, w), dtype=bool)
    if known_empty:
        nd = np.asarray(no_returns, np.float32)
        naz, nel = _image_coords(nd, np.ones(len(nd), np.float32), centre_az, basis)
        ni = np.floor((nel - np.float32(el0)) / np.float32(step))
        nj = np.floor((naz - np.float32(az0)) / np.float32(step))
        inside = (ni >= 0) & (ni < h) & (nj >= 0) & (nj < w)
        fired_empty[ni[inside].astype(np.int64), nj[inside].astype(np.int64)] = True
        fired_empty &= counts == 0
    empty = np.zeros((h, w), dtype=bool)
    if config.empty_rays or known_empty:
        from scipy.ndimage import distance_transform_edt

        gap = distance_transform_edt(~observed)
        if known_empty:
            empty |= fired_empty & (gap > config.no_return_gap_bins)
        if config.empty_rays:
            # without a grid the window's own edge bins are padding: only bins between returns
            # count as looked at
            inferred = (~observed) & (gap > config.gap_bins)
            inferred[[0, -1], :] = False
            inferred[:, [0, -1]] = False
            empty |= inferred
        depth[empty] = EMPTY_RAY
    return _View(
        origin=np.asarray(origin, np.float64),
        azimuth=centre_az,
        basis=basis,
        az0=az0,
        el0=el0,
        step=step,
        depth=depth.astype(np.float32),
        own_depth=own.astype(np.float32),
        margin=float(margin),
        no_return_bins=int(fired_empty.sum()),
        empty_ray_bins=int(empty.sum()),
    )


def _narrow_view_basis(d: np.ndarray, r: np.ndarray, max_deg: float) -> np.ndarray | None:
    """(3, 3) float32 rows (view axis, two image axes) when every return lies within ``max_deg``
    of the mean direction, so tangent-plane bins stay within a factor cos^-2 of their angular
    width; None for a wide (panoramic) view.
    """
    unit = d / np.maximum(r, 1e-30)[:, None]
    axis = unit.mean(axis=0)
    norm = float(np.linalg.norm(axis))
    if norm < 1e-6:
        return None
    axis = axis / norm
    if float((unit @ axis).min()) < np.cos(np.radians(max_deg)):
        return None
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(helper, axis)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return np.stack([axis, e1, e2]).astype(np.float32)


class CarvedOccupancy:
    """An occupancy field with the scanners' free space forced outside.

    field: callable (M, 3) -> (M,) occupancy in [0, 1]; queries that a scanner looked through get
    0 without asking ``field`` (a network is spared their decoding) unless ``evaluate_free``, which
    also counts how many of them the field called inside (the volume the constraint removed).
    """

    def __init__(self, field, sight: SightLines, level: float = 0.5, evaluate_free: bool = False):
        self.field, self.sight, self.level, self.evaluate_free = field, sight, level, evaluate_free
        self.asked = 0
        self.asked_free = 0
        self.carved_inside = 0

    def __call__(self, query: Float[np.ndarray, "M 3"]) -> np.ndarray:
        """(M,) float32 occupancy at queries (M, 3): 0 where a scanner looked through, the field's value
        elsewhere; the counters record how many queries were asked and how many were free.
        """
        q = np.asarray(query, dtype=np.float32)
        free = self.sight.free(q)
        self.asked += len(q)
        self.asked_free += int(free.sum())
        out = np.zeros(len(q), dtype=np.float32)
        if self.evaluate_free:
            occ = np.asarray(self.field(q), dtype=np.float32)
            self.carved_inside += int((free & (occ > self.level)).sum())
            out = np.where(free, 0.0, occ).astype(np.float32)
        elif (~free).any():
            out[~free] = self.field(q[~free])
        return out

    def report(self) -> dict:
        """The counters as a JSON-ready dict: queries, free queries, and with ``evaluate_free`` the free
        queries the field called inside.
        """
        report = {"queries": self.asked, "free_queries": self.asked_free}
        if self.evaluate_free:
            report["carved_inside_queries"] = self.carved_inside
        return report


def config_for(mode: str) -> SightConfig:
    """The ``SightConfig`` of a ``models.modes.SightMode``: ``misses`` also takes a gridded scan's
    no-return directions as empty rays, ``auto`` only the space in front of the returns.
    """
    return SightConfig(no_return_rays=mode == SightMode.MISSES)


def sight_report(cloud: PointCloud, sight: SightLines | None, mode: str) -> dict:
    """What ``metrics.sight_lines`` says: whether lines of sight were used, from how many views,
    and (filled in by the method) how much they removed.
    """
    if mode == "off":
        return {"used": False, "reason": "sight_lines=off"}
    if sight is None:
        ok, reason = usable_poses(cloud)
        return {"used": False, "reason": reason if not ok else "no view with enough returns"}
    return {
        "used": True,
        "views": len(sight.views),
        "margins": [round(v.margin, 6) for v in sight.views],
        "no_return_bins": sum(v.no_return_bins for v in sight.views),
        "empty_ray_bins": sum(v.empty_ray_bins for v in sight.views),
    }


def removed_volume(field, sight: SightLines, level: float = 0.5, grid: int = 48) -> dict:
    """How much of ``field``'s solid the scanners' free space removes, on a ``grid``^3 lattice over
    [-1, 1]^3 (the unit sphere's box; for cheap classical fields, which are evaluated everywhere).

    field: callable (M, 3) float32 unit sphere -> (M,) occupancy. Returns ``removed_volume`` (in
    unit-sphere units cubed), ``removed_share`` of the unconstrained solid, and ``free_share`` of
    the box that some scanner looked through.
    """
    axis = (np.arange(grid, dtype=np.float32) + 0.5) / grid * 2.0 - 1.0
    lattice = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = np.asarray(field(lattice)) > level
    free = sight.free(lattice)
    cell = (2.0 / grid) ** 3
    removed = int((inside & free).sum())
    return {
        "removed_volume": removed * cell,
        "removed_share": removed / max(int(inside.sum()), 1),
        "free_share": float(free.mean()),
    }
