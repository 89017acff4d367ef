"""Local occupancy maps around the actor, as the authors build them, and the paper's ablation variants.

Layout: (size, size) float32, row = actor y, column = actor x, cell (i, j) covering
x in [-extent + j * cell, -extent + (j + 1) * cell) and likewise y with i, in the actor frame; 0 free,
> 0 occupied (occupied-voxel counts, or 1), `unknown_value` unknown.
"""

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from realim.benchmark.protocol import LocalMapSpec, MapSource, MapValues, Protocol
from realim.errors import ProtocolError
from realim.format.maps import OccupancyGrid
from realim.format.sequence import PointCloud, SequenceReader
from realim.typing import NDArrayF32, NDArrayF64, NDArrayFloat

__all__ = [
    "REDUCE_M",
    "LocalMapper",
    "ObstaclePoints",
    "cell_centers_actor",
    "local_maps_from_cloud",
    "local_maps_from_grid",
    "obstacle_points",
    "partial_map",
    "unknown_map",
]

# The cloud is first reduced to one point per occupied voxel of this edge: occupancy at the local map's
# 0.2 m cells is unchanged by it, and each window then bins a few thousand points instead of tens of thousands.
REDUCE_M: Final = 0.05
_CHUNK: Final = 64  # windows binned together
_HELD_ENVIRONMENTS: Final = 4  # reduced clouds a LocalMapper keeps (sequences come grouped by building)


@dataclass(frozen=True)
class ObstaclePoints:
    """A sequence's environment above the floor, reduced for fast local maps (see `obstacle_points`).

    Attributes:
        points_map: (P, 3) float64 centres of occupied REDUCE_M voxels above the floor, `map`, metres.
        tree: a scipy cKDTree over their (x, y), or None when there are none.
    """

    points_map: NDArrayF64
    tree: Any


def obstacle_points(cloud: PointCloud, spec: LocalMapSpec) -> ObstaclePoints:
    """The cloud's points above `exclude_below_z_m` (the floor), one per occupied REDUCE_M voxel."""
    points = cloud.points_map.astype(np.float64)
    points = points[np.isfinite(points).all(-1) & (points[:, 2] >= spec.exclude_below_z_m)]
    from scipy.spatial import cKDTree  # imported on use: only training inputs need local maps

    keys = np.unique(np.floor(points / REDUCE_M).astype(np.int64), axis=0)
    centres = ((keys + 0.5) * REDUCE_M).astype(np.float64)
    return ObstaclePoints(points_map=centres, tree=cKDTree(centres[:, :2]) if len(centres) else None)


def local_maps_from_cloud(obstacles: ObstaclePoints, spec: LocalMapSpec, T_map_actor: NDArrayFloat) -> NDArrayF32:
    """Occupied-voxel counts per cell column in the height band around the root (the authors' `pcd2occmap`).

    Each window's obstacle points are taken into its actor frame and binned into voxels of one cell across
    and `voxel_m` high, stacked over the band root_z + z_band_m; a cell's value is its number of occupied
    voxels ("counts") or 1 if any ("binary").

    Args:
        obstacles: the sequence's reduced obstacle points.
        spec: local map spec.
        T_map_actor: (W, 4, 4) actor frames (origin at the root, z up).

    Returns:
        (W, size, size) float32 maps.
    """
    w, n = T_map_actor.shape[0], spec.size
    lo, hi = spec.z_band_m
    n_z = max(1, int(np.ceil((hi - lo) / spec.voxel_m - 1e-9)))
    out = np.zeros((w, n, n), dtype=np.float32)
    tree = obstacles.tree
    if tree is None or w == 0:
        return out
    radius = np.hypot(spec.extent_m, spec.extent_m) + REDUCE_M
    for start in range(0, w, _CHUNK):
        T = T_map_actor[start : start + _CHUNK]
        near = tree.query_ball_point(T[:, :2, 3], radius)
        owner = np.repeat(np.arange(len(near)), [len(ix) for ix in near])
        idx = np.concatenate([np.asarray(ix, dtype=np.int64) for ix in near])
        if idx.size == 0:
            continue
        rel = obstacles.points_map[idx] - T[owner, :3, 3]
        local = np.einsum("pji,pj->pi", T[owner, :3, :3], rel)  # R^T (p - origin)
        col = np.floor((local[:, 0] + spec.extent_m) / spec.cell_m).astype(np.int64)
        row = np.floor((local[:, 1] + spec.extent_m) / spec.cell_m).astype(np.int64)
        zb = np.floor((local[:, 2] - lo) / spec.voxel_m).astype(np.int64)
        ok = (col >= 0) & (col < n) & (row >= 0) & (row < n) & (zb >= 0) & (zb < n_z) & (local[:, 2] < hi)
        voxel = np.unique(((owner[ok] * n + row[ok]) * n + col[ok]) * n_z + zb[ok])
        counts = np.bincount(voxel // n_z, minlength=len(near) * n * n).reshape(len(near), n, n)
        out[start : start + len(near)] = counts
    return (out > 0).astype(np.float32) if spec.values is MapValues.BINARY else out


class LocalMapper:
    """The protocol's local maps of windows of many sequences, each environment prepared once: the cloud of an
    environment shared by several sequences is read and reduced to obstacle points once (`environment_key`).
    """

    def __init__(self, protocol: Protocol) -> None:
        self.protocol = protocol
        self._obstacles: OrderedDict[str, ObstaclePoints] = OrderedDict()

    def maps(self, reader: SequenceReader, T_map_actor: NDArrayFloat) -> NDArrayF32:
        """Local maps of windows of one sequence.

        Args:
            reader: the sequence.
            T_map_actor: (W, 4, 4) actor frames of its windows.

        Returns:
            (W, size, size) float32 maps.

        Raises:
            ProtocolError: the protocol builds local maps from a cloud and the sequence has none.
        """
        spec = self.protocol.local_map
        if spec.source is MapSource.GRID:
            return local_maps_from_grid(reader.grid, spec, T_map_actor)
        if not reader.has_cloud:
            msg = (
                f"{reader.path}: sequence '{reader.id}' has no point cloud (a map only), but protocol "
                f"'{self.protocol.name}' builds local maps from one (local_map.source 'cloud'); use a protocol "
                "whose local_map.source is 'grid'"
            )
            raise ProtocolError(msg)
        key = reader.environment_key
        if key not in self._obstacles:
            self._obstacles[key] = obstacle_points(reader.cloud, spec)
            while len(self._obstacles) > _HELD_ENVIRONMENTS:
                self._obstacles.popitem(last=False)
        return local_maps_from_cloud(self._obstacles[key], spec, T_map_actor)


def cell_centers_actor(spec: LocalMapSpec, *, sub: int = 1) -> NDArrayF64:
    """Actor-frame (x, y) of sample points in each cell, metres.

    Returns:
        (size, size, 2) cell centres for `sub` = 1; (size, size, sub * sub, 2) evenly spaced sub-cell centres
        otherwise. Indexed [row = y, column = x].
    """
    offsets = (np.arange(sub) + 0.5) / sub * spec.cell_m
    corner = -spec.extent_m + np.arange(spec.size) * spec.cell_m
    c = (corner[:, None] + offsets[None, :]).ravel()  # (size * sub,)
    x, y = np.meshgrid(c, c, indexing="xy")
    xy = np.stack([x, y], axis=-1).reshape(spec.size, sub, spec.size, sub, 2).transpose(0, 2, 1, 3, 4)
    xy = xy.reshape(spec.size, spec.size, sub * sub, 2)
    return xy[:, :, 0] if sub == 1 else xy


def local_maps_from_grid(grid: OccupancyGrid, spec: LocalMapSpec, T_map_actor: NDArrayFloat) -> NDArrayF32:
    """The global 2D map resampled into each window's cells: 1 where any part of the cell is occupied, else
    `unknown_value` where most of it is unknown, else 0. Each cell is sampled at one point per grid cell.

    Returns:
        (W, size, size) float32 maps.
    """
    sub = max(1, int(np.ceil(spec.cell_m / grid.resolution_m - 1e-9)))
    xy = cell_centers_actor(spec, sub=sub).reshape(spec.size, spec.size, sub * sub, 2)
    out = np.empty((T_map_actor.shape[0], spec.size, spec.size), dtype=np.float32)
    for start in range(0, T_map_actor.shape[0], _CHUNK):
        T = T_map_actor[start : start + _CHUNK]
        pts = np.einsum("wij,rcsj->wrcsi", T[:, :2, :2], xy) + T[:, None, None, None, :2, 3]
        values = grid.value_at(pts)
        occupied = grid.occupied_at(pts).any(-1)
        unknown = (values < 0).mean(-1) > 0.5
        out[start : start + len(T)] = np.where(occupied, 1.0, np.where(unknown, spec.unknown_value, 0.0))
    return out


def unknown_map(maps: NDArrayFloat, spec: LocalMapSpec) -> NDArrayF32:
    """The paper's "unknown map" ablation: every cell unknown."""
    return np.full(maps.shape, spec.unknown_value, dtype=np.float32)


def partial_map(maps: NDArrayFloat, spec: LocalMapSpec, *, half_angle_deg: float = 46.5) -> NDArrayF32:
    """The paper's "partial map" ablation, as eval.py builds it: ahead of the actor (x > 0) only the cells
    within `half_angle_deg` of the heading stay known; the rear half is kept (the rear camera sees it).
    """
    xy = cell_centers_actor(spec)
    ahead = xy[..., 0] > 0
    off_axis = np.abs(np.degrees(np.arctan2(xy[..., 1], xy[..., 0]))) > half_angle_deg
    out = np.array(maps, dtype=np.float32)
    out[..., ahead & off_axis] = spec.unknown_value
    return out
