import numpy as np
import pytest

from realim.benchmark.localmap import (
    REDUCE_M,
    cell_centers_actor,
    local_maps_from_cloud,
    local_maps_from_grid,
    obstacle_points,
    partial_map,
    unknown_map,
)
from realim.benchmark.protocol import MapValues, load_protocol
from realim.format.maps import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from realim.format.sequence import PointCloud
from realim.geometry import planar_pose
from realim.typing import NDArrayF64, NDArrayFloat

SPEC = load_protocol("realim-v1").local_map


def wall_cloud(y_m: float) -> PointCloud:
    """A dense wall along x at y = y_m, 0-2.5 m high, plus a floor that must be ignored."""
    x, z = np.meshgrid(np.arange(-10, 10, 0.02), np.arange(0.0, 2.5, 0.02))
    wall = np.stack([x.ravel(), np.full(x.size, y_m), z.ravel()], -1)
    fx, fy = np.meshgrid(np.arange(-10, 10, 0.05), np.arange(-10, 10, 0.05))
    floor = np.stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)], -1)
    points = np.concatenate([wall, floor]).astype(np.float32)
    return PointCloud(points_map=points, colors=np.zeros(points.shape, np.uint8))


def brute_force_counts(points_map: NDArrayFloat, T: NDArrayF64) -> NDArrayF64:
    """Count each cell's occupied voxels with a plain loop over points."""
    n_z = round((SPEC.z_band_m[1] - SPEC.z_band_m[0]) / SPEC.voxel_m)
    occupied = set()
    for p in points_map:
        x, y, z = T[:3, :3].T @ (p - T[:3, 3])
        c, r = int(np.floor((x + 4.0) / 0.2)), int(np.floor((y + 4.0) / 0.2))
        k = int(np.floor((z - SPEC.z_band_m[0]) / SPEC.voxel_m))
        if 0 <= c < 40 and 0 <= r < 40 and 0 <= k < n_z:
            occupied.add((r, c, k))
    out = np.zeros((40, 40))
    for r, c, _ in occupied:
        out[r, c] += 1
    return out


def test_reduction_keeps_one_point_per_occupied_voxel_above_the_floor() -> None:
    cloud = wall_cloud(1.5)
    obstacles = obstacle_points(cloud, SPEC)
    assert obstacles.points_map[:, 2].min() >= SPEC.exclude_below_z_m
    keys = np.floor(cloud.points_map[cloud.points_map[:, 2] >= SPEC.exclude_below_z_m] / REDUCE_M)
    assert len(obstacles.points_map) == len(np.unique(keys, axis=0))


def test_counts_match_a_brute_force_lattice_query() -> None:
    cloud = wall_cloud(1.5)
    T = planar_pose(np.array([0.3]), np.array([0.1]), np.array([0.4]), z=0.9)
    obstacles = obstacle_points(cloud, SPEC)
    maps = local_maps_from_cloud(obstacles, SPEC, T)
    assert maps[0].max() > 0
    assert np.array_equal(maps[0], brute_force_counts(obstacles.points_map, T[0]))


def test_row_is_actor_y_and_column_is_actor_x() -> None:
    cloud = wall_cloud(2.0)  # a wall 2 m to the actor's left (+y) when facing +x
    T = planar_pose(np.array([0.0]), np.array([0.0]), np.array([0.0]), z=0.9)
    m = local_maps_from_cloud(obstacle_points(cloud, SPEC), SPEC, T)[0]
    rows = np.flatnonzero(m.sum(1) > 0)
    assert rows.tolist() == [30]  # y = 2.0 m falls in row floor((2.0 + 4.0) / 0.2) = 30
    assert (m[30] == 6).all()  # the band 0.2-1.4 m (root 0.9 m - 0.7 .. + 0.5) holds six 0.2 m voxels of wall
    turned = planar_pose(np.array([0.0]), np.array([0.0]), np.array([np.pi / 2]), z=0.9)  # facing +y: wall ahead
    m2 = local_maps_from_cloud(obstacle_points(cloud, SPEC), SPEC, turned)[0]
    assert np.flatnonzero(m2.sum(0) > 0).tolist() == [30]


def test_grid_variant_reads_the_global_map() -> None:
    data = np.full((200, 200), FREE, dtype=np.int8)
    data[150:, :] = UNKNOWN
    data[120, :] = OCCUPIED  # y in [1.0, 1.05)
    grid = OccupancyGrid(data=data, resolution_m=0.05, origin_xy_m=(-5.0, -5.0))
    T = planar_pose(np.array([0.0]), np.array([0.0]), np.array([0.0]), z=0.9)
    m = local_maps_from_grid(grid, SPEC, T)[0]
    centres_y = cell_centers_actor(SPEC)[:, 0, 1]
    assert set(np.unique(m)) == {0.0, 1.0, -1.0}
    assert (m[centres_y > 2.6] == -1).all() and (m[centres_y < 0.9] == 0).all()
    assert (m[(centres_y > 1.0) & (centres_y < 1.2)] == 1).all()  # a 5 cm wall fills its 0.2 m cell


def test_partial_and_unknown_ablations() -> None:
    maps = np.ones((2, SPEC.size, SPEC.size), dtype=np.float32)
    unknown = unknown_map(maps, SPEC)
    assert (unknown == -1).all()
    partial = partial_map(maps, SPEC)
    xy = cell_centers_actor(SPEC)
    angle = np.degrees(np.abs(np.arctan2(xy[..., 1], xy[..., 0])))
    assert (partial[:, xy[..., 0] < 0] == 1).all()  # the rear half is kept
    assert (partial[:, (xy[..., 0] > 0) & (angle < 40)] == 1).all()
    assert (partial[:, (xy[..., 0] > 0) & (angle > 50)] == -1).all()
    assert partial.dtype == np.float32 and np.array_equal(maps, np.ones_like(maps))  # input untouched


@pytest.mark.parametrize("values", [MapValues.COUNTS, MapValues.BINARY])
def test_empty_cloud_gives_free_maps(values: MapValues) -> None:
    from dataclasses import replace

    spec = replace(SPEC, values=values)
    empty = PointCloud(points_map=np.zeros((0, 3), np.float32), colors=np.zeros((0, 3), np.uint8))
    T = planar_pose(np.zeros(3), np.zeros(3), np.zeros(3), z=0.9)
    assert (local_maps_from_cloud(obstacle_points(empty, spec), spec, T) == 0).all()
