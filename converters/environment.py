"""The environment of a recording: point cloud from rtabmap's keyframes, and the 2D occupancy map.

The cloud back-projects each keyframe's depth (decimated, within range) with its calibration, moves it into
`map` with the keyframe's optimised pose, and averages it into 5 cm voxels; voxels supported by a single
depth point are dropped as isolated noise. The map is
rtabmap's own (Admin.opt_map) when the database has it, else rasterised from the cloud like rtabmap's
`Grid/FromDepth` grids: points below `Grid/MaxGroundHeight` are free floor, points between it and
`Grid/MaxObstacleHeight` obstacles; an obstacle wins over floor in the same cell.
"""

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Final

import numpy as np
from realim.converters.rtabmap.codecs import Calibration

from realim.errors import ConvertError
from realim.maps import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from realim.sequence import PointCloud
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayU8

MAP_MARGIN_CELLS: Final = 5


@dataclass(frozen=True)
class GridParams:
    """rtabmap's occupancy settings (Info.parameters `Grid/*`, defaults of 0.20 where absent).

    Attributes:
        cell_m: `Grid/CellSize`.
        range_min_m: `Grid/RangeMin`, nearer points are ignored.
        range_max_m: `Grid/RangeMax`, farther points are ignored (0: no limit).
        ground_max_m: `Grid/MaxGroundHeight`: points below are floor.
        obstacle_max_m: `Grid/MaxObstacleHeight`: points above are ignored (0: no limit).
    """

    cell_m: float = 0.05
    range_min_m: float = 0.0
    range_max_m: float = 5.0
    ground_max_m: float = 0.0
    obstacle_max_m: float = 0.0

    @classmethod
    def from_parameters(cls, params: dict[str, str]) -> "GridParams":
        """From rtabmap parameters; non-numbers fall back to the defaults."""

        def num(key: str, default: float) -> float:
            try:
                return float(params.get(key, default))
            except ValueError:
                return default

        d = cls()
        return cls(
            num("Grid/CellSize", d.cell_m),
            num("Grid/RangeMin", d.range_min_m),
            num("Grid/RangeMax", d.range_max_m),
            num("Grid/MaxGroundHeight", d.ground_max_m),
            num("Grid/MaxObstacleHeight", d.obstacle_max_m),
        )


def backproject(
    depth_m: NDArrayF32, K: NDArrayF64, *, decimation: int = 1, min_m: float = 0.0, max_m: float = np.inf
) -> tuple[NDArrayF32, NDArrayBool]:
    """Points of a depth image in its optical frame (pinhole, as rtabmap's cloudFromDepth).

    Args:
        depth_m: (h, w) z-depth, metres, 0 invalid.
        K: (3, 3) intrinsics of the depth image's resolution.
        decimation: take every n-th pixel in both directions.
        min_m: nearest depth kept.
        max_m: farthest depth kept.

    Returns:
        (N, 3) points (x right, y down, z forward), metres, and the (h // n, w // n)-ish mask of the
        decimated pixels they came from, row-major.
    """
    z = depth_m[::decimation, ::decimation]
    v, u = np.mgrid[0 : depth_m.shape[0] : decimation, 0 : depth_m.shape[1] : decimation]
    keep = (z > min_m) & (z <= max_m) & np.isfinite(z)
    zk = z[keep].astype(np.float32)
    x = (u[keep] - K[0, 2]) / K[0, 0] * zk
    y = (v[keep] - K[1, 2]) / K[1, 1] * zk
    return np.column_stack([x, y, zk]).astype(np.float32), keep


def height_classes(points: NDArrayFloat, p: GridParams) -> tuple[NDArrayBool, NDArrayBool]:
    """(N,) floor and (N,) obstacle masks of points in a z-up frame on the floor (base or map)."""
    z = np.asarray(points)[:, 2]
    ground = z <= p.ground_max_m
    obstacle = ~ground & ((z <= p.obstacle_max_m) if p.obstacle_max_m > 0 else True)
    return ground, obstacle


def cell_means(points: NDArrayFloat, cell_m: float) -> NDArrayF32:
    """One point per occupied (x, y) cell: the mean of the points in it, (N, 3) -> (M, 3) float32."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[0] == 0:
        return np.zeros((0, 3), np.float32)
    ij = np.floor(pts[:, :2] / cell_m).astype(np.int64)
    _, inverse, count = np.unique(ij, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    sums = np.stack([np.bincount(inverse, weights=pts[:, k], minlength=count.size) for k in range(3)], axis=1)
    return (sums / count[:, None]).astype(np.float32)


def grid_from_cells(
    ground_xy: NDArrayFloat, obstacle_xy: NDArrayFloat, cell_m: float, *, min_obstacle_share: float = 0.0
) -> OccupancyGrid:
    """A map from floor and obstacle points in `map`.

    A cell is occupied where obstacle points are at least `min_obstacle_share` of the points that fell in it
    (so a stray obstacle point among many floor sightings, from depth noise at long range, stays free, as in
    rtabmap's hit/miss grid), free where floor was seen otherwise, unknown elsewhere. The grid is aligned to
    multiples of the cell size and covers the points plus a margin of unknown cells.

    Args:
        ground_xy: (G, 2) floor points (one per keyframe and cell for rtabmap's local grids), metres.
        obstacle_xy: (O, 2) obstacle points, metres.
        cell_m: cell size, metres.
        min_obstacle_share: share of a cell's points that must be obstacles for it to be occupied.

    Raises:
        ConvertError: no points at all.
    """
    g, o = np.asarray(ground_xy).reshape(-1, 2), np.asarray(obstacle_xy).reshape(-1, 2)
    both = np.concatenate([g, o])
    if both.shape[0] == 0:
        msg = "no floor or obstacle points to build an occupancy map from; the keyframes hold no usable depth"
        raise ConvertError(msg)
    lo = np.floor(both.min(axis=0) / cell_m) - MAP_MARGIN_CELLS
    hi = np.floor(both.max(axis=0) / cell_m) + MAP_MARGIN_CELLS + 1
    w, h = (hi - lo).astype(int)

    def counts(pts: np.ndarray) -> np.ndarray:
        ij = (np.floor(pts / cell_m) - lo).astype(np.int64)
        return np.bincount(ij[:, 1] * w + ij[:, 0], minlength=w * h).reshape(h, w)

    n_ground, n_obstacle = counts(g), counts(o)
    data = np.full((h, w), UNKNOWN, dtype=np.int8)
    data[n_ground > 0] = FREE
    data[(n_obstacle > 0) & (n_obstacle >= min_obstacle_share * (n_obstacle + n_ground))] = OCCUPIED
    return OccupancyGrid(data=data, resolution_m=cell_m, origin_xy_m=(float(lo[0] * cell_m), float(lo[1] * cell_m)))


def local_grid(points_base: NDArrayFloat, p: GridParams) -> tuple[NDArrayF32, NDArrayF32]:
    """A keyframe's local grid as rtabmap stores it: floor cells and obstacle cells, one point per cell, in base.

    Args:
        points_base: (N, 3) depth points in `base_link` (z up, on the floor), metres.
        p: the grid settings (range limits apply to the horizontal distance from the base).

    Returns:
        (G, 3) floor and (O, 3) obstacle cell points, float32.
    """
    pts = np.asarray(points_base)
    r = np.linalg.norm(pts[:, :2], axis=1)
    in_range = (r >= p.range_min_m) & ((r <= p.range_max_m) if p.range_max_m > 0 else True)
    ground, obstacle = height_classes(pts, p)
    return cell_means(pts[in_range & ground], p.cell_m), cell_means(pts[in_range & obstacle], p.cell_m)


@dataclass(frozen=True)
class CloudParams:
    """How the environment cloud is made.

    Attributes:
        decimation: take every n-th depth pixel (rtabmap's export default is 4).
        max_depth_m: farthest depth used (rtabmap's export default is 4 m).
        voxel_m: voxel edge of the downsampling.
        min_points: voxels holding fewer depth points than this are dropped as isolated noise.
    """

    decimation: int = 4
    max_depth_m: float = 4.0
    voxel_m: float = 0.05
    min_points: int = 2


class VoxelGrid:
    """Points and colours accumulated into voxels: per voxel the sum of positions and colours and the count.

    Points are buffered and merged into the voxels held so far once `flush_points` are waiting, so memory grows
    with the space covered, not with the points seen.
    """

    _BITS: Final = 21  # per axis: +-2^20 voxels, +-52 km at 5 cm

    def __init__(self, voxel_m: float, *, flush_points: int = 1_000_000) -> None:
        self.voxel_m, self.flush_points = voxel_m, flush_points
        self.keys = np.zeros(0, dtype=np.int64)
        self.sums = np.zeros((0, 6))
        self.counts = np.zeros(0)
        self.pending: list[np.ndarray] = []
        self.waiting = 0

    def add(self, points: NDArrayF32, colors: NDArrayU8) -> None:
        """Accumulate (N, 3) points (metres) with their (N, 3) RGB colours."""
        self.pending.append(np.column_stack([points, colors]).astype(np.float64))
        self.waiting += len(points)
        if self.waiting >= self.flush_points:
            self._merge()

    def _merge(self) -> None:
        if not self.pending:
            return
        values = np.concatenate(self.pending)
        self.pending, self.waiting = [], 0
        ijk = np.floor(values[:, :3] / self.voxel_m).astype(np.int64) + (1 << (self._BITS - 1))
        key = (ijk[:, 0] << (2 * self._BITS)) | (ijk[:, 1] << self._BITS) | ijk[:, 2]
        keys, inverse = np.unique(np.concatenate([self.keys, key]), return_inverse=True)
        values = np.concatenate([self.sums, values])
        self.sums = np.stack([np.bincount(inverse, values[:, k], keys.size) for k in range(6)], axis=1)
        # with weights, bincount sums them as float64 (numpy's stubs say intp)
        counts = np.bincount(inverse, np.concatenate([self.counts, np.ones(len(key))]), keys.size)
        self.counts = counts.astype(np.float64, copy=False)
        self.keys = keys

    def cloud(self, min_points: int) -> PointCloud:
        """The mean point and colour of every voxel holding at least `min_points` points."""
        self._merge()
        keep = self.counts >= min_points
        mean = self.sums[keep] / self.counts[keep, None]
        return PointCloud(
            points_map=mean[:, :3].astype(np.float32), colors=np.clip(np.rint(mean[:, 3:]), 0, 255).astype(np.uint8)
        )


def keyframe_cloud(
    frames: Iterator[tuple[NDArrayF64, NDArrayF32, NDArrayU8 | None, Calibration]], p: CloudParams = CloudParams()
) -> PointCloud:
    """The environment cloud from keyframes: back-projected, in `map`, voxel-downsampled, noise dropped.

    Args:
        frames: per keyframe: (4, 4) T_map_base, (h, w) depth in metres, (H, W, 3) RGB or None, calibration.
        p: cloud settings.

    Returns:
        The cloud in `map` (float32 metres, uint8 RGB).

    Raises:
        ConvertError: no keyframe gave a point.
    """
    grid = VoxelGrid(p.voxel_m)
    for T_map_base, depth_m, rgb, cal in frames:
        K = cal.K.copy()
        if cal.width and depth_m.shape[1] != cal.width:  # depth stored smaller than the image
            K[:2] *= depth_m.shape[1] / cal.width
        pts, keep = backproject(depth_m, K, decimation=p.decimation, max_m=p.max_depth_m)
        T = T_map_base @ cal.T_base_optical
        pts_map = np.einsum("ij,nj->ni", T[:3, :3], pts).astype(np.float32) + T[:3, 3].astype(np.float32)
        if rgb is not None and rgb.shape[:2] == depth_m.shape:
            colors = rgb[:: p.decimation, :: p.decimation][keep]
        else:
            colors = np.full((pts.shape[0], 3), 200, dtype=np.uint8)
        grid.add(pts_map, colors)
    cloud = grid.cloud(p.min_points)
    if cloud.points_map.shape[0] == 0:
        msg = "no keyframe depth gave a point; the rtabmap database holds no usable depth"
        raise ConvertError(msg)
    return cloud


def map_from_cloud(cloud: PointCloud, p: GridParams) -> OccupancyGrid:
    """An occupancy map rasterised from the cloud with rtabmap-like height limits (see the module docstring).

    Raises:
        ConvertError: the cloud has no point within the height limits.
    """
    ground, obstacle = height_classes(cloud.points_map, p)
    pts = cloud.points_map[:, :2]
    return grid_from_cells(pts[ground], pts[obstacle], p.cell_m)
