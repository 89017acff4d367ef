"""Procedural buildings: plan geometry measured on the grid, grid/mesh agreement, places, cloud, determinism."""

import itertools

import numpy as np
import open3d as o3d
import pytest
import trimesh
from scipy import ndimage

from realim.errors import SimError
from realim.format.maps import OCCUPIED, OccupancyGrid
from realim.sim.building import (
    DEFAULT_BUILDINGS,
    Building,
    BuildingParams,
    SurfacePart,
    default_building,
    face_rgb,
    make_building,
    mask_boxes,
    surface_cloud,
    voxel_downsample,
)
from realim.sim.floorplan import PlaceKind, PlanParams, rect_mask

SMALL = BuildingParams(
    plan=PlanParams(span_m=(30.0, 20.0), lattice_shape=(3, 3), n_halls=1, hall_side_m=(8.0, 9.0)),
)
JUNCTION_ARMS = {PlaceKind.DEAD_END: 1, PlaceKind.JUNCTION_L: 2, PlaceKind.JUNCTION_T: 3, PlaceKind.JUNCTION_X: 4}


@pytest.fixture(scope="module")
def defaults() -> list[Building]:
    return [default_building(i) for i in range(len(DEFAULT_BUILDINGS))]


def _plan_mask(b: Building, rects: np.ndarray) -> np.ndarray:
    origin = (round(b.grid.origin_xy_m[0] / b.plan.cell_m), round(b.grid.origin_xy_m[1] / b.plan.cell_m))
    return rect_mask(rects, origin, b.grid.shape)


def _raycaster(b: Building) -> o3d.t.geometry.RaycastingScene:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor.from_numpy(b.mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor.from_numpy(b.mesh.faces.astype(np.uint32)))  # fmt: skip
    return scene


def test_walkable_area_is_building_scale(defaults: list[Building]) -> None:
    for b in defaults:
        xy = b.grid.cell_centers(np.argwhere(b.grid.free))
        size = xy.max(axis=0) - xy.min(axis=0) + b.grid.resolution_m
        assert size[0] >= 60.0 and size[1] >= 40.0, b.code


def test_corridor_widths_measured_on_the_grid(defaults: list[Building]) -> None:
    for b in defaults:
        widths = b.plan.corridor_width_m
        assert widths.min() >= 1.6 - 1e-9 and widths.max() <= 3.5 + 1e-9, b.code
        # Clearance to walls only (clutter cleared), on the cells either side of each centre line.
        walls_only = b.grid.data.copy()
        walls_only[_plan_mask(b, np.concatenate([b.plan.pillar_rects_cells, b.plan.bench_rects_cells]))] = 0
        clear = OccupancyGrid(walls_only, b.grid.resolution_m, b.grid.origin_xy_m).clearance_field()
        for (a, c), width in zip(b.plan.corridor_ends_xy_m, widths, strict=True):
            n = round(float(np.abs(c - a).sum()) / b.grid.resolution_m) + 1
            line = a + np.linspace(0, 1, n)[:, None] * (c - a)
            side = np.array([[0, 1], [1, 0]])[int(a[1] == c[1])] * b.grid.resolution_m / 2
            rc = np.stack([b.grid.cell_of(line - side), b.grid.cell_of(line + side)])
            c_min = clear[rc[..., 0], rc[..., 1]].max(axis=0).min()
            assert 2 * c_min + b.grid.resolution_m == pytest.approx(width, abs=1e-6), b.code


def test_free_space_is_one_component_sealed_by_thin_walls(defaults: list[Building]) -> None:
    for b in defaults:
        assert ndimage.label(b.grid.free)[1] == 1, b.code
        clutter = _plan_mask(b, np.concatenate([b.plan.pillar_rects_cells, b.plan.bench_rects_cells]))
        to_free = ndimage.distance_transform_cdt(~(b.grid.free | clutter), metric="chessboard")
        walls = (b.grid.data == OCCUPIED) & ~clutter
        assert np.all(to_free[walls] <= b.plan.wall_cells), b.code  # walls hug free space
        assert np.all(to_free[b.grid.data < 0] > b.plan.wall_cells), b.code  # free space never sees unknown


def test_rooms_are_reached_through_their_doors(defaults: list[Building]) -> None:
    for b in defaults:
        doors = _plan_mask(b, b.plan.door_rects_cells)
        n_parts = ndimage.label(b.grid.free & ~doors)[1]
        assert n_parts == 1 + len(b.plan.room_rects_cells), b.code
        door_w = np.sort(b.plan.door_rects_cells[:, 2:] - b.plan.door_rects_cells[:, :2], axis=1)
        assert np.all(door_w[:, 0] == b.plan.wall_cells)
        assert np.all((door_w[:, 1] * b.plan.cell_m >= 0.9 - 1e-9) & (door_w[:, 1] * b.plan.cell_m <= 1.2 + 1e-9))


def test_features_present(defaults: list[Building]) -> None:
    for b in defaults:
        kinds = {pl.kind for pl in b.places}
        assert {PlaceKind.HALL, PlaceKind.ROOM, PlaceKind.DOOR, PlaceKind.DEAD_END} <= kinds, b.code
        assert len(b.plan.pillar_rects_cells) > 0 and len(b.plan.bench_rects_cells) > 0, b.code
        sides = (b.plan.hall_rects_cells[:, 2:] - b.plan.hall_rects_cells[:, :2]) * b.plan.cell_m
        assert np.all((sides >= 8.0 - 1e-9) & (sides <= 16.0 + 1e-9)), b.code
    every = {pl.kind for b in defaults for pl in b.places}
    assert {PlaceKind.JUNCTION_L, PlaceKind.JUNCTION_T, PlaceKind.JUNCTION_X} <= every


def test_junction_types_match_the_open_arms_on_the_grid(defaults: list[Building]) -> None:
    steps = np.arange(0.0, 3.0, 0.05)
    dirs = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    for b in defaults:
        corridor_free = b.grid.free & ~_plan_mask(b, b.plan.door_rects_cells)  # rooms are not arms
        for pl in b.places_of(*JUNCTION_ARMS):
            rc = b.grid.cell_of(np.asarray(pl.xy_m) + dirs[:, None, :] * steps[None, :, None])  # (4, S, 2)
            open_arm = np.all(corridor_free[rc[..., 0], rc[..., 1]], axis=1)
            assert open_arm.sum() == JUNCTION_ARMS[pl.kind], (b.code, pl)
            if pl.kind == PlaceKind.JUNCTION_L:  # one arm along x, one along y
                assert open_arm[:2].sum() == 1


def test_places_lie_on_free_discs(defaults: list[Building]) -> None:
    for b in defaults:
        xy = np.array([pl.xy_m for pl in b.places])
        assert np.all(b.grid.value_at(xy) == 0), b.code
        radius = np.array([pl.radius_m for pl in b.places])
        np.testing.assert_allclose(radius, b.grid.clearance_at(xy))
        assert radius.min() >= 0.35, b.code


def test_vertical_rays_hit_the_mesh_where_the_grid_says(defaults: list[Building]) -> None:
    rng = np.random.default_rng(0)
    for b in defaults:
        scene = _raycaster(b)
        rc = np.stack([rng.integers(0, n, 20000) for n in b.grid.shape], axis=1)
        xy = b.grid.cell_centers(rc)
        top = b.wall_height_m + 1.0
        rays = np.concatenate([xy, np.full((len(xy), 1), top), np.tile([0.0, 0.0, -1.0], (len(xy), 1))], axis=1)
        hit = scene.cast_rays(o3d.core.Tensor.from_numpy(rays.astype(np.float32)))
        z = top - hit["t_hit"].numpy()
        part = b.face_part[np.minimum(hit["primitive_ids"].numpy(), len(b.face_part) - 1)]
        value = b.grid.data[rc[:, 0], rc[:, 1]]
        bench = _plan_mask(b, b.plan.bench_rects_cells)[rc[:, 0], rc[:, 1]]
        free, high = value == 0, (value == OCCUPIED) & ~bench
        np.testing.assert_allclose(z[free], 0.0, atol=1e-4)
        assert np.all(part[free] == SurfacePart.FLOOR)
        np.testing.assert_allclose(z[high], b.wall_height_m, atol=1e-4)
        assert np.all(np.isin(part[high], [SurfacePart.WALL, SurfacePart.PILLAR]))
        np.testing.assert_allclose(z[bench], b.params.bench_height_m, atol=1e-4)
        assert np.all(part[bench] == SurfacePart.BENCH)
        assert np.all(z[value < 0] < 1e-4), b.code  # the unknown interior holds no wall, only floor or nothing


def test_side_faces_stand_on_occupied_cells(defaults: list[Building]) -> None:
    b = defaults[3]
    mesh, cell = b.mesh, b.grid.resolution_m
    side = np.flatnonzero(np.abs(mesh.face_normals[:, 2]) < 0.5)
    assert set(np.unique(b.face_part[side])) == {SurfacePart.WALL, SurfacePart.PILLAR, SurfacePart.BENCH}
    tri = mesh.triangles[side]
    points = tri.mean(axis=1)[:, :2]
    inward = points - mesh.face_normals[side, :2] * cell / 2
    assert np.all(b.grid.value_at(inward) == OCCUPIED)


def test_mesh_is_compact(defaults: list[Building]) -> None:
    for b in defaults:
        clutter = _plan_mask(b, np.concatenate([b.plan.pillar_rects_cells, b.plan.bench_rects_cells]))
        wall_cells = int(((b.grid.data == OCCUPIED) & ~clutter).sum())
        wall_boxes = int((b.face_part == SurfacePart.WALL).sum()) // 12
        assert wall_boxes * 100 < wall_cells and len(b.mesh.faces) < 20000, b.code


def test_mask_boxes_cover_a_mask_exactly() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        mask = ndimage.binary_dilation(rng.random((40, 50)) < 0.05, iterations=int(rng.integers(0, 3)))
        boxes = mask_boxes(mask)
        cover = np.zeros(mask.shape, dtype=np.int64)
        for c0, r0, c1, r1 in boxes:
            cover[r0:r1, c0:c1] += 1
        np.testing.assert_array_equal(cover, mask.astype(np.int64))  # union is the mask, boxes disjoint
        runs = int((np.diff(np.pad(mask, ((0, 0), (1, 0))).astype(np.int8), axis=1) == 1).sum())
        assert len(boxes) <= runs


def test_same_seed_same_building_other_seed_other_building() -> None:
    one, two = make_building("s", 5, params=SMALL), make_building("s", 5, params=SMALL)
    assert one.grid.data.tobytes() == two.grid.data.tobytes()
    np.testing.assert_array_equal(one.mesh.vertices, two.mesh.vertices)
    np.testing.assert_array_equal(one.mesh.faces, two.mesh.faces)
    np.testing.assert_array_equal(face_rgb(one.mesh), face_rgb(two.mesh))
    assert one.places == two.places
    c1, c2 = surface_cloud(one, seed=3), surface_cloud(two, seed=3)
    np.testing.assert_array_equal(c1.points_map, c2.points_map)
    np.testing.assert_array_equal(c1.colors, c2.colors)
    assert not np.array_equal(c1.points_map, surface_cloud(one, seed=4).points_map)
    other = make_building("s", 6, params=SMALL)
    assert one.grid.shape != other.grid.shape or not np.array_equal(one.grid.data, other.grid.data)


def test_five_defaults_differ(defaults: list[Building]) -> None:
    assert [b.code for b in defaults] == ["ha", "hb", "hc", "hd", "he"]
    assert default_building("hc").grid.data.tobytes() == defaults[2].grid.data.tobytes()
    for one, two in itertools.combinations(defaults, 2):
        assert one.grid.shape != two.grid.shape or not np.array_equal(one.grid.data, two.grid.data)
    junctions = [len(b.places_of(PlaceKind.JUNCTION_T, PlaceKind.JUNCTION_X)) for b in defaults]
    halls = [len(b.plan.hall_rects_cells) for b in defaults]
    assert len(set(zip(junctions, halls, strict=True))) == len(defaults)


def test_surface_cloud_lies_on_visible_surfaces(defaults: list[Building]) -> None:
    b, voxel, density = defaults[3], 0.05, 40.0
    cloud = surface_cloud(b, voxel_m=voxel, density_per_m2=density)
    pts = cloud.points_map
    assert pts.dtype == np.float32 and cloud.colors.dtype == np.uint8 and pts.shape == cloud.colors.shape
    assert 100_000 < len(pts) < 1_000_000
    scene = _raycaster(b)
    dist = scene.compute_distance(o3d.core.Tensor.from_numpy(np.ascontiguousarray(pts[::10]))).numpy()
    assert np.median(dist) < 1e-4 and dist.max() < voxel
    # Nothing from inside walls or the solid interior: every point is over or beside floor (free or clutter).
    clutter = _plan_mask(b, np.concatenate([b.plan.pillar_rects_cells, b.plan.bench_rects_cells]))
    near_free = ndimage.binary_dilation(b.grid.free | clutter, structure=np.ones((3, 3), bool))
    rc = b.grid.cell_of(pts[:, :2].astype(np.float64))
    assert np.all(near_free[rc[:, 0], rc[:, 1]])
    assert pts[:, 2].max() < b.wall_height_m
    # The floor is sampled at the requested density (a few voxels merge two draws).
    floor_pts = int((pts[:, 2] < 1e-4).sum())
    assert 0.85 < floor_pts / (b.grid.free.sum() * b.grid.resolution_m**2 * density) < 1.02


def test_voxel_downsample_matches_a_direct_computation() -> None:
    rng = np.random.default_rng(2)
    points = rng.uniform(-0.3, 0.3, (500, 3))
    colors = rng.integers(0, 256, (500, 3)).astype(np.uint8)
    out_pts, out_rgb = voxel_downsample(points, colors, 0.1)
    groups: dict[tuple[int, ...], list[int]] = {}
    for i, key in enumerate(map(tuple, np.floor(points / 0.1).astype(int))):
        groups.setdefault(key, []).append(i)
    ref = {key: points[idx].mean(axis=0) for key, idx in groups.items()}
    assert len(out_pts) == len(ref)
    for p, rgb in zip(out_pts, out_rgb, strict=True):
        key = tuple(np.floor(p / 0.1).astype(int))
        np.testing.assert_allclose(p, ref[key], atol=1e-6)
        np.testing.assert_array_equal(rgb, np.rint(colors[groups[key]].mean(axis=0)))


def test_bad_requests_raise() -> None:
    with pytest.raises(SimError, match="corridor_width_m must be"):
        PlanParams(corridor_width_m=(3.0, 2.0))
    with pytest.raises(SimError, match="too small for a door"):
        PlanParams(room_side_m=(1.0, 4.0))
    with pytest.raises(SimError, match=r"too dense for 3\.5 m corridors; use fewer nodes"):
        PlanParams(span_m=(20.0, 20.0), lattice_shape=(6, 3))
    with pytest.raises(SimError, match="bench_height_m < wall_height_m"):
        BuildingParams(bench_height_m=3.0)
    with pytest.raises(SimError, match="no default building 'zz'; choose one of ha"):
        default_building("zz")
    with pytest.raises(SimError, match="no default building #7"):
        default_building(7)
    with pytest.raises(SimError, match="mesh has no per-face colours"):
        face_rgb(trimesh.creation.box())
    with pytest.raises(SimError, match="voxel_m and density_per_m2 must be > 0"):
        surface_cloud(make_building("s", 1, params=SMALL), voxel_m=0.0)
