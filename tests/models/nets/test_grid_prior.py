import numpy as np
import pytest
import torch

from models.nets.grid_prior import (
    GRID_CHANNELS,
    QUERY_TERMS,
    GridPriorConfig,
    GridPriorNet,
    LocalTerms,
    cell_centres,
    get_grid_config,
    grid_inputs,
    query_terms,
    widen_state,
)

from .conftest import sphere_points

SMALL = GridPriorConfig(resolution=16, widths=(4, 8, 8), hidden=16)
SYMMETRY = GridPriorConfig(resolution=16, widths=(4, 8, 8), hidden=16, input_channels=len(GRID_CHANNELS))


def _sphere(n=4000, radius=0.6, seed=0):
    p = sphere_points(n, seed)
    return (p * radius).astype(np.float32), p.astype(np.float32)


def test_grid_inputs_have_one_channel_per_name_and_the_grid_shape():
    points, normals = _sphere()
    grid = grid_inputs(points, normals, None, SMALL)
    assert grid.shape == (len(GRID_CHANNELS), 16, 16, 16) and grid.dtype == np.float32


def test_grid_hoppe_channel_is_negative_inside_a_sphere_and_positive_outside():
    points, normals = _sphere()
    grid = grid_inputs(points, normals, None, SMALL)
    hoppe = grid[GRID_CHANNELS.index("hoppe")]
    centres = cell_centres(SMALL).reshape(16, 16, 16, 3)
    r = np.linalg.norm(centres, axis=-1)
    assert (hoppe[r < 0.4] < 0).all() and (hoppe[r > 0.8] > 0).all()


def test_grid_occupied_cells_are_those_holding_points():
    points, normals = _sphere()
    grid = grid_inputs(points, normals, None, SMALL)
    occupied = grid[GRID_CHANNELS.index("occupied")] > 0
    centres = cell_centres(SMALL).reshape(16, 16, 16, 3)
    r = np.linalg.norm(centres, axis=-1)
    assert not occupied[r < 0.4].any() and occupied[np.abs(r - 0.6) < 0.03].all()


def _box_scan_in_unit_sphere():
    import trimesh

    from models.data.scanner import scan_mesh_detailed
    from models.pipeline import ReconstructOptions, get_method, prepare_input

    box = trimesh.creation.box((200.0, 120.0, 80.0))
    box.apply_translation([0, 0, 40.0])
    cloud = scan_mesh_detailed(box, "tripod-2-views", 0, units="mm").cloud
    prepared = prepare_input(cloud, ReconstructOptions(method="grid-prior"), get_method("grid-prior"))
    return prepared.unit, prepared.params.sight, prepared.transform


def test_grid_sight_channels_are_zero_without_poses_and_mark_free_space_with_them():
    unit, sight, transform = _box_scan_in_unit_sphere()
    assert sight is not None
    with_sight = grid_inputs(unit.points, unit.normals, sight, SMALL)
    without = grid_inputs(unit.points, unit.normals, None, SMALL)
    free, behind = GRID_CHANNELS.index("free"), GRID_CHANNELS.index("behind")
    assert without[free : behind + 1].sum() == 0
    assert with_sight[GRID_CHANNELS.index("posed")].min() == 1.0
    # cells a little in front of the seen surface, towards its scanner, are free
    own = unit.points[unit.scan_index == 0]
    towards = unit.scanner_positions[0] - own
    front = own + 0.25 * towards / np.linalg.norm(towards, axis=1, keepdims=True)
    front = front[np.abs(front).max(axis=1) < SMALL.half_extent]
    ijk = ((front + SMALL.half_extent) / SMALL.cell).astype(int)
    # (the rest are cells whose centre lies within the margin of a seen depth, or next to a bin
    # without returns: not trusted)
    assert with_sight[free][ijk[:, 0], ijk[:, 1], ijk[:, 2]].mean() > 0.4
    # and no cell whose centre is inside the box is
    centres = transform.inverse_points(cell_centres(SMALL)).reshape(16, 16, 16, 3)
    inside = (
        (np.abs(centres[..., :2]) < [90.0, 50.0]).all(-1) & (centres[..., 2] > 10) & (centres[..., 2] < 70)
    )
    assert inside.sum() > 20 and with_sight[free][inside].max() == 0


def test_grid_behind_channel_marks_the_occluded_inside_of_a_scanned_box():
    unit, sight, transform = _box_scan_in_unit_sphere()
    grid = grid_inputs(unit.points, unit.normals, sight, SMALL)
    behind = grid[GRID_CHANNELS.index("behind")]
    centres = transform.inverse_points(cell_centres(SMALL)).reshape(16, 16, 16, 3)
    inside = (
        (np.abs(centres[..., :2]) < [80.0, 40.0]).all(-1) & (centres[..., 2] > 15) & (centres[..., 2] < 65)
    )
    assert inside.sum() > 10 and behind[inside].mean() > 0.8
    assert (behind * grid[GRID_CHANNELS.index("free")]).sum() == 0  # never both


def test_symmetry_channels_close_a_box_seen_from_one_side():
    import trimesh

    from models.data.scanner import scan_mesh_detailed
    from models.pipeline import ReconstructOptions, get_method, prepare_input

    box = trimesh.creation.box((200.0, 120.0, 80.0))
    box.apply_translation([0, 0, 40.0])
    cloud = scan_mesh_detailed(box, "single-view", 0, units="mm").cloud
    prepared = prepare_input(cloud, ReconstructOptions(method="grid-prior"), get_method("grid-prior"))
    unit = prepared.unit
    grid = grid_inputs(unit.points, unit.normals, prepared.params.sight, SYMMETRY)
    centres = prepared.transform.inverse_points(cell_centres(SMALL)).reshape(16, 16, 16, 3)
    assert grid[GRID_CHANNELS.index("mirrored")].sum() > 50
    # well outside the box: the scan's own Hoppe distance extends the seen faces' planes and
    # calls part of it inside; with the mirror image the far faces bound it
    near_box = (
        (np.abs(centres[..., :2]) < [120.0, 80.0]).all(-1) & (centres[..., 2] > -20) & (centres[..., 2] < 100)
    )
    hoppe, mirror = grid[GRID_CHANNELS.index("hoppe")], grid[GRID_CHANNELS.index("mirror_hoppe")]
    assert (mirror[~near_box] > 0).mean() > (hoppe[~near_box] > 0).mean() + 0.1


def test_networks_that_do_not_read_the_symmetry_channels_get_zeros_there():
    points, normals = _sphere()
    grid = grid_inputs(points, normals, None, SMALL)
    assert grid.shape[0] == len(GRID_CHANNELS) and grid[12:].sum() == 0
    assert grid_inputs(points, normals, None, SYMMETRY)[GRID_CHANNELS.index("mirror_hoppe")].any()


def test_a_widened_network_starts_out_computing_what_the_narrow_one_did():
    narrow_config = GridPriorConfig.from_dict(
        {**SMALL.to_dict(), "input_channels": 11, "global_context": False}
    )
    torch.manual_seed(0)
    narrow = GridPriorNet(narrow_config).eval()
    wide = GridPriorNet(SMALL).eval()
    wide.load_state_dict(widen_state(narrow.state_dict(), wide))
    grid = torch.rand(1, len(GRID_CHANNELS), 16, 16, 16)
    queries = torch.rand(1, 50, 3) * 2 - 1
    terms = torch.rand(1, 50, len(QUERY_TERMS))
    with torch.no_grad():
        assert torch.allclose(narrow(grid, queries, terms), wide(grid, queries, terms), atol=1e-5)


def test_records_without_the_new_fields_describe_the_first_release():
    record = {k: v for k, v in SMALL.to_dict().items() if k not in ("input_channels", "global_context")}
    config = GridPriorConfig.from_dict(record)
    assert config.input_channels == 11 and config.global_context is False


def test_query_terms_are_clipped_cell_distances():
    points, normals = _sphere()
    terms = LocalTerms(points, normals, SMALL.hoppe_k, SMALL.hoppe_bandwidth)
    t = query_terms(terms, np.array([[0, 0, 0], [1.0, 0, 0], [0.6, 0, 0]], np.float32), SMALL)
    assert t.shape == (3, len(QUERY_TERMS))
    hoppe, distance, box = (QUERY_TERMS.index(n) for n in ("hoppe", "distance", "box"))
    assert t[0, hoppe] == -SMALL.clip and t[0, distance] == SMALL.clip and t[0, box] == -SMALL.clip
    assert 0 < t[1, hoppe] <= SMALL.clip and abs(t[2, hoppe]) < 0.5 and t[2, distance] < 0.5
    # the box of a sphere of radius 0.6 ends one spacing beyond 0.6 on the x axis
    assert 0 < t[1, box] <= SMALL.clip and -0.5 < t[2, box] < 0


def test_net_maps_grids_and_queries_to_one_logit_per_query():
    net = GridPriorNet(SMALL)
    out = net(
        torch.zeros(2, len(GRID_CHANNELS), 16, 16, 16),
        torch.zeros(2, 7, 3),
        torch.zeros(2, 7, len(QUERY_TERMS)),
    )
    assert out.shape == (2, 7)


def test_decode_samples_the_feature_of_the_cell_that_holds_the_query():
    # a feature grid whose value is the cell's x index (then y, z): the decoder must read the
    # cell under each query, in the same (x, y, z) order as grid_inputs writes them
    net = GridPriorNet(SMALL)
    r = SMALL.resolution
    idx = torch.arange(r, dtype=torch.float32)
    full = torch.zeros(1, SMALL.widths[0], r, r, r)
    full[0, :3] = torch.stack(torch.meshgrid(idx, idx, idx, indexing="ij"))
    half = torch.zeros(1, SMALL.widths[1], r // 2, r // 2, r // 2)
    captured = {}
    net.head.register_forward_hook(lambda module, args, out: captured.setdefault("x", args[0]))
    centres = torch.from_numpy(cell_centres(SMALL)).reshape(r, r, r, 3)
    q = torch.stack([centres[3, 7, 11], centres[12, 0, 5]])[None]
    net.decode((full, half), q, torch.zeros(1, 2, len(QUERY_TERMS)))
    assert torch.allclose(captured["x"][0, :, :3], torch.tensor([[3.0, 7.0, 11.0], [12.0, 0.0, 5.0]]))


def test_unknown_grid_preset_is_a_typed_error():
    from models.errors import UnknownComponent

    with pytest.raises(UnknownComponent):
        get_grid_config("huge")


def test_config_round_trips_through_its_dict():
    assert GridPriorConfig.from_dict(SMALL.to_dict()) == SMALL
