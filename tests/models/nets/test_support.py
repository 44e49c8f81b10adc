import numpy as np
import pytest

from models.errors import ReconstructionFailed
from models.nets.support import SupportedOccupancy, support_plane

CELL = 2.0 / 64
#: four scanners around the part, above it (a tripod setup)
AROUND = np.float32([[3.0, 0.0, 1.5], [-3.0, 0.0, 1.5], [0.0, 3.0, 1.5], [0.0, -3.0, 1.5]])


def _box_walls(n: int = 4000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals of the four side walls and the top of a box from z = -0.4 to
    0.4 (what scanners above see of a box standing on a table: no underside).
    """
    rng = np.random.default_rng(seed)
    u = rng.uniform(-0.5, 0.5, size=(n, 2))
    side = rng.integers(0, 5, size=n)
    x = np.where(side == 0, -0.5, np.where(side == 1, 0.5, u[:, 0]))
    y = np.where(side == 2, -0.5, np.where(side == 3, 0.5, u[:, 1]))
    z = np.where(side == 4, 0.4, rng.uniform(-0.4, 0.4, size=n))
    normals = np.float32([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1]])[side]
    return np.column_stack([x, y, z]).astype(np.float32), normals


def _lying_cylinder(n: int = 8000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """What the scanners ``AROUND`` see of a cylinder lying along x (a pipe on the floor): every
    point that one of them sees at an incidence below 80 degrees.
    """
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 2 * np.pi, size=n)
    normals = np.column_stack([np.zeros(n), np.cos(t), np.sin(t)]).astype(np.float32)
    points = np.column_stack([rng.uniform(-0.6, 0.6, n), 0.3 * np.cos(t), 0.3 * np.sin(t)]).astype(np.float32)
    to_scanners = AROUND[None] - points[:, None]
    to_scanners /= np.linalg.norm(to_scanners, axis=2, keepdims=True)
    seen = (np.einsum("nsc,nc->ns", to_scanners, normals) > np.cos(np.radians(80))).any(axis=1)
    return points[seen], normals[seen]


def test_support_plane_finds_the_base_of_a_standing_part():
    points, normals = _box_walls()
    height, report = support_plane(points, normals, AROUND, CELL)
    assert report["applied"] and height == pytest.approx(-0.4, abs=CELL)
    assert report["rim_span"] > 0.9 and report["rim_incidence"] > 0.6


def test_support_plane_leaves_a_pipe_lying_on_its_side_alone():
    # its lowest points span the footprint too, but the scanners saw them at grazing incidence
    points, normals = _lying_cylinder()
    height, report = support_plane(points, normals, AROUND, CELL)
    assert height is None and not report["applied"]
    assert report["rim_span"] > 0.5 and report["rim_incidence"] < 0.34


def test_support_plane_needs_poses_normals_and_scanners_above_the_base():
    points, normals = _box_walls()
    assert support_plane(points, normals, None, CELL)[0] is None  # the frame need not be levelled
    assert support_plane(points, None, AROUND, CELL)[0] is None
    below = np.concatenate([AROUND, np.float32([[0.0, 0.0, -2.0]])])  # the underside was in view
    assert support_plane(points, normals, below, CELL)[0] is None


def test_support_plane_uses_each_points_own_scanner_when_known():
    points, normals = _box_walls()
    # every point attributed to the scanner at +x: the walls facing -x, -y, +y were "seen" from
    # behind or edge-on, so the rim was not in plain view
    views = np.zeros(len(points), np.int32)
    assert support_plane(points, normals, AROUND, CELL)[0] is not None
    assert support_plane(points, normals, AROUND, CELL, scan_index=views)[0] is None


def test_support_plane_ignores_a_stray_point_below_the_part():
    points, normals = _box_walls()
    points = np.concatenate([points, np.float32([[0.0, 0.0, -0.9]])])
    normals = np.concatenate([normals, np.float32([[0.0, 0.0, 1.0]])])
    height, _ = support_plane(points, normals, AROUND, CELL)
    assert height == pytest.approx(-0.4, abs=CELL)


def test_supported_field_is_cut_at_the_plane_and_keeps_the_surface_above_it():
    calls = []
    level = 0.3

    def ball(q: np.ndarray) -> np.ndarray:  # occupancy of a ball of radius 0.5 at iso-level 0.3
        calls.append(len(q))
        sdf = np.linalg.norm(q, axis=1) - 0.5
        return (1.0 / (1.0 + np.exp(sdf / 0.02 - np.log(level / (1 - level))))).astype(np.float32)

    field = SupportedOccupancy(ball, height=-0.2, cell=CELL, level=level)
    z = np.linspace(0.5, -0.9, 141, dtype=np.float32)
    q = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    occ = field(q)
    inside, plain = occ > level, ball(q) > level
    above = z > -0.2 + 1e-4
    np.testing.assert_array_equal(inside[above], plain[above])  # the ball's top is where it was
    assert not inside[~above].any()  # cut at the plane, though the ball goes on to -0.5
    at_plane = np.float32([[0.0, 0.0, -0.2]])
    assert field(at_plane)[0] == pytest.approx(level, abs=1e-5)
    # queries more than skip_cells below the plane never reached the network
    assert calls[0] == int((z >= -0.2 - 3 * CELL).sum())


def test_reconstruct_network_stops_at_the_base_of_a_standing_scan_and_reports_it(tiny_weights):
    from models.methods import NetworkOptions
    from models.nets.occupancy_method import reconstruct_network
    from models.structures import PointCloud

    points, normals = _box_walls(6000)
    cloud = PointCloud(points, normals=normals, scanner_positions=AROUND)
    meshes = {}
    for mode in ("auto", "off"):
        try:
            meshes[mode] = reconstruct_network(
                cloud, NetworkOptions(resolution=32, anchor=mode, views=1), checkpoint_dir=tiny_weights
            )
        except ReconstructionFailed:  # the untrained network alone may have no surface at all
            assert mode == "off"
    support = meshes["auto"].report["inference"]["support"]
    assert support["applied"] and support["height"] == pytest.approx(-0.4, abs=0.02)
    cell = 2 * 1.05 / 32  # the learned methods' grid spans [-1.05, 1.05]^3
    # the base is cut flat at the plane (the untrained network's own bottom bulges 0.02 below it)
    assert meshes["auto"].mesh.vertices[:, 2].min() >= support["height"] - 0.1 * cell
    if "off" in meshes:  # the network's field as the paper defines it: no prior
        assert meshes["off"].report["inference"]["support"] == {"applied": False}
