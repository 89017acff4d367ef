"""Local occupancy maps around the actor, as the authors build them, and the paper's ablation variants.

Layout: (size, size) float32, row = actor y, column = actor x, cell (i, j) centred at
(x, y) = (-extent + (j + 0.5) * cell, -extent + (i + 0.5) * cell) in the actor frame; 0 free, > 0 occupied
(occupied-voxel counts, or 1), `unknown_value` unknown.
"""

from dataclasses import dataclass

import numpy as np

from realim.maps import OccupancyGrid
from realim.protocol import LocalMapSpec
from realim.sequence import PointCloud
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat

_CHUNK = 256  # windows per batch of voxel queries


@dataclass(frozen=True)
class VoxelOccupancy:
    """A dense boolean voxel grid of the environment in `map`, built once per sequence from its cloud.

    Attributes:
        occupied: (X, Y, Z) True where at least one cloud point falls in the voxel.
        origin_m: map-frame corner of voxel (0, 0, 0), metres.
        voxel_m: voxel edge, metres.
    """

    occupied: NDArrayBool
    origin_m: NDArrayF64
    voxel_m: float

    def lookup(self, points_map: NDArrayFloat) -> NDArrayBool:
        """(...,) True where points (..., 3) in `map` fall in an occupied voxel; False outside the grid."""
        idx = np.floor((points_map - self.origin_m) / self.voxel_m).astype(np.int64)
        shape = np.array(self.occupied.shape)
        inside = ((idx >= 0) & (idx < shape)).all(-1)
        out = np.zeros(idx.shape[:-1], dtype=bool)
        ok = idx[inside]
        out[inside] = self.occupied[ok[:, 0], ok[:, 1], ok[:, 2]]
        return out


def voxelize(cloud: PointCloud, spec: LocalMapSpec) -> VoxelOccupancy:
    """Occupied voxels of a cloud above the floor (points below `exclude_below_z_m` in `map` are floor)."""
    points = cloud.points_map.astype(np.float64)
    points = points[np.isfinite(points).all(-1) & (points[:, 2] >= spec.exclude_below_z_m)]
    if points.shape[0] == 0:
        return VoxelOccupancy(np.zeros((1, 1, 1), dtype=bool), np.zeros(3), spec.voxel_m)
    origin = np.floor(points.min(0) / spec.voxel_m) * spec.voxel_m
    idx = np.floor((points - origin) / spec.voxel_m).astype(np.int64)
    occupied = np.zeros(idx.max(0) + 1, dtype=bool)
    occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return VoxelOccupancy(occupied=occupied, origin_m=origin, voxel_m=spec.voxel_m)


def cell_centers_actor(spec: LocalMapSpec) -> NDArrayF64:
    """(size, size, 2) actor-frame (x, y) of each cell centre, metres, indexed [row = y, column = x]."""
    c = -spec.extent_m + (np.arange(spec.size) + 0.5) * spec.cell_m
    x, y = np.meshgrid(c, c, indexing="xy")
    return np.stack([x, y], axis=-1)


def _to_map_xy(spec: LocalMapSpec, T_map_actor: NDArrayFloat) -> NDArrayF64:
    """(W, size, size, 2) map-frame (x, y) of each window's cell centres."""
    xy = cell_centers_actor(spec)
    R = T_map_actor[:, :2, :2]
    return np.einsum("wij,rcj->wrci", R, xy) + T_map_actor[:, None, None, :2, 3]


def local_maps_from_voxels(voxels: VoxelOccupancy, spec: LocalMapSpec, T_map_actor: NDArrayFloat) -> NDArrayF32:
    """Occupied-voxel counts per column in the band around the root (the authors' `pcd2occmap`).

    Each cell's column is queried at heights root_z + z_band_m[0] .. root_z + z_band_m[1] in steps of the
    voxel edge; the value is the number of occupied queries ("counts") or 1 if any ("binary").

    Args:
        voxels: the sequence's occupancy.
        spec: local map spec.
        T_map_actor: (W, 4, 4) actor frames (origin at the root, z up).

    Returns:
        (W, size, size) float32 maps.
    """
    lo, hi = spec.z_band_m
    dz = np.arange(lo + 0.5 * spec.voxel_m, hi, spec.voxel_m)
    counts = np.empty((T_map_actor.shape[0], spec.size, spec.size), dtype=np.float32)
    for start in range(0, T_map_actor.shape[0], _CHUNK):  # bounded memory: one chunk of query points at a time
        T = T_map_actor[start : start + _CHUNK]
        xy = _to_map_xy(spec, T)
        points = np.empty((*xy.shape[:3], dz.size, 3))
        points[..., :2] = xy[:, :, :, None, :]
        points[..., 2] = (T[:, 2, 3, None] + dz[None, :])[:, None, None, :]
        counts[start : start + _CHUNK] = voxels.lookup(points).sum(-1)
    return (counts > 0).astype(np.float32) if spec.values == "binary" else counts


def local_maps_from_grid(grid: OccupancyGrid, spec: LocalMapSpec, T_map_actor: NDArrayFloat) -> NDArrayF32:
    """The global 2D map sampled at each cell centre: 1 occupied, 0 free, `unknown_value` unknown.

    Returns:
        (W, size, size) float32 maps.
    """
    xy = _to_map_xy(spec, T_map_actor)
    values = grid.value_at(xy)
    out = grid.occupied_at(xy).astype(np.float32)
    out[values < 0] = spec.unknown_value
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
