"""rtabmap's occupancy grids: its `Grid/*` settings, local grids of keyframes, and a map from floor/obstacle cells.

What rtabmap computes from depth and stores per node (Data.ground_cells / obstacle_cells, and empty_cells where
`Grid/RayTracing` adds the free cells between the sensor and what it saw), so the simulator that writes databases
and the converter that reads them share one definition.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.errors import ConvertError
from realim.format.maps import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from realim.geometry import transform_points
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat

__all__ = [
    "OBSTACLE_SHARE",
    "GridParams",
    "backproject",
    "cell_means",
    "grid_from_cells",
    "height_classes",
    "local_grid",
    "local_grid_in_map",
    "map_from_local_grids",
]

MAP_MARGIN_CELLS: Final = 5
OBSTACLE_SHARE: Final = 0.5  # a cell is occupied when at least half the keyframes that saw it saw an obstacle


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


def local_grid_in_map(
    T_map_base: NDArrayF64,
    ground_base: NDArrayFloat,
    obstacle_base: NDArrayFloat,
    empty_base: NDArrayFloat | None = None,
) -> tuple[NDArrayF64, NDArrayF64]:
    """A keyframe's local grid placed in `map` at its pose: (F, 2) free and (O, 2) obstacle cell xy, metres.

    Free cells are the floor cells and, where the node has them, its ray-traced empty cells: rtabmap's map
    counts both as free (a miss).

    Args:
        T_map_base: (4, 4) the keyframe's pose.
        ground_base: (G, 3) floor cells in its base frame, metres.
        obstacle_base: (O, 3) obstacle cells, metres.
        empty_base: (E, 3) empty cells, metres, or None.
    """
    free_base = np.asarray(ground_base).reshape(-1, 3)
    if empty_base is not None:
        free_base = np.concatenate([free_base, np.asarray(empty_base).reshape(-1, 3)])
    return transform_points(T_map_base, free_base)[:, :2], transform_points(T_map_base, obstacle_base)[:, :2]


def map_from_local_grids(cells_map: Sequence[tuple[NDArrayFloat, NDArrayFloat]], cell_m: float) -> OccupancyGrid:
    """rtabmap's assembled 2D map: every keyframe's local grid in `map` (`local_grid_in_map`), voted per cell.

    Args:
        cells_map: per keyframe, (F, 2) free (floor and empty) and (O, 2) obstacle cell xy in `map`, metres.
        cell_m: cell size, metres.

    Raises:
        ConvertError: no cell at all.
    """
    ground = np.concatenate([np.reshape(g, (-1, 2)) for g, _ in cells_map] or [np.zeros((0, 2))])
    obstacles = np.concatenate([np.reshape(o, (-1, 2)) for _, o in cells_map] or [np.zeros((0, 2))])
    return grid_from_cells(ground, obstacles, cell_m, min_obstacle_share=OBSTACLE_SHARE)
