"""The environment of a recording: point cloud from rtabmap's keyframes, and the 2D occupancy map.

The cloud back-projects each keyframe's depth (decimated, within range) with its calibration, moves it into
`map` with the keyframe's optimised pose, and averages it into 5 cm voxels; voxels supported by a single
depth point are dropped as isolated noise. The map is
rtabmap's own (Admin.opt_map) when the database has it. Without it (an older rtabmap, or no clean shutdown)
the map is assembled as rtabmap assembles it, from the keyframes' local grids at their poses
(`realim.raw.rtabmap.grid.map_from_local_grids`); only where no keyframe has a local grid is it rasterised
from the cloud like rtabmap's `Grid/FromDepth` grids: points below `Grid/MaxGroundHeight` are free floor,
points between it and `Grid/MaxObstacleHeight` obstacles; an obstacle wins over floor in the same cell
(`MapFallback` forces either).
"""

from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum, unique
from typing import Final

import numpy as np

from realim.errors import ConvertError
from realim.format.maps import OccupancyGrid
from realim.format.sequence import PointCloud
from realim.raw.rtabmap.codecs import Calibration
from realim.raw.rtabmap.grid import GridParams, backproject, grid_from_cells, height_classes
from realim.typing import NDArrayF32, NDArrayF64, NDArrayU8

__all__ = ["CloudParams", "MapFallback", "OccupancyMapSource", "VoxelGrid", "keyframe_cloud", "map_from_cloud"]


class OccupancyMapSource(StrEnum):
    """Where a converted sequence's occupancy map came from."""

    OPT_MAP = "opt_map"  # rtabmap's own (Admin.opt_map, written on a clean shutdown)
    LOCAL_GRIDS = "local_grids"  # assembled from the keyframes' local grids at their poses, as rtabmap does
    CLOUD = "cloud"  # rasterised from the environment cloud (`map_from_cloud`)


@unique
class MapFallback(StrEnum):
    """Where the occupancy map comes from when the database has no Admin.opt_map (`--map-fallback`).

    On simulated databases with opt_map removed the local grids' map agrees better with the truth than the
    cloud's, knowing far more free space (docs/convert.md gives the figures), so they are the default.
    """

    AUTO = "auto"  # the keyframes' local grids where any has one, else the cloud
    LOCAL_GRIDS = "local_grids"  # the local grids; refused when no keyframe has one
    CLOUD = "cloud"  # rasterised from the cloud, even where local grids exist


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
