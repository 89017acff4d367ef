"""Path planning on occupancy grids: a clearance-weighted planning graph, shortest paths, shortcutting, smoothing.

The walker plans on a coarser lattice than the truth grid (`cell_m`, 0.1 m by default) whose nodes are the
lattice points with enough clearance; edges join 8-neighbours and cost their length times a penalty that grows
near walls, so shortest paths keep to the middle of corridors. Paths are then shortcut by line of sight on the
truth grid's clearance field and smoothed without giving up clearance.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from realim.errors import SimError
from realim.format.maps import FREE, OCCUPIED, OccupancyGrid
from realim.typing import NDArrayF64, NDArrayFloat, NDArrayInt

__all__ = [
    "PlanningGraph",
    "build_planning_graph",
    "demo_floor",
    "drop_collinear",
    "grid_from_boxes",
    "heading_and_curvature",
    "node_path",
    "resample_polyline",
    "segment_min_clearance",
    "shortcut_path",
    "smooth_polyline",
    "smooth_within_clearance",
]

# Forward half of the 8-neighbourhood: every undirected edge is listed once.
_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))


def grid_from_boxes(
    free_boxes_m: Sequence[tuple[float, float, float, float]],
    occupied_boxes_m: Sequence[tuple[float, float, float, float]] = (),
    *,
    resolution_m: float = 0.05,
    pad_m: float = 0.5,
) -> OccupancyGrid:
    """Draw a floor plan: free rectangles carved out of occupied space, then occupied rectangles (pillars).

    Args:
        free_boxes_m: (x_min, x_max, y_min, y_max) rectangles of free floor in `map`, metres.
        occupied_boxes_m: rectangles drawn occupied afterwards (pillars, furniture), metres.
        resolution_m: cell edge, metres.
        pad_m: occupied border kept around the free boxes, metres.

    Returns:
        The grid: free inside the boxes (cells whose centre lies inside), occupied elsewhere.

    Raises:
        SimError: no free box is given or a box is empty.
    """
    boxes = np.asarray(free_boxes_m, dtype=np.float64).reshape(-1, 4)
    if boxes.shape[0] == 0 or np.any(boxes[:, 1] <= boxes[:, 0]) or np.any(boxes[:, 3] <= boxes[:, 2]):
        msg = f"free boxes {free_boxes_m!r} must be non-empty (x_min < x_max, y_min < y_max)"
        raise SimError(msg)
    x0, y0 = boxes[:, 0].min() - pad_m, boxes[:, 2].min() - pad_m
    w = int(np.ceil((boxes[:, 1].max() + pad_m - x0) / resolution_m))
    h = int(np.ceil((boxes[:, 3].max() + pad_m - y0) / resolution_m))
    xc = x0 + (np.arange(w) + 0.5) * resolution_m
    yc = y0 + (np.arange(h) + 0.5) * resolution_m
    data = np.full((h, w), OCCUPIED, dtype=np.int8)
    for box, value in [(b, FREE) for b in boxes] + [(b, OCCUPIED) for b in occupied_boxes_m]:
        cols = (xc >= box[0]) & (xc < box[1])
        rows = (yc >= box[2]) & (yc < box[3])
        data[np.ix_(rows, cols)] = value
    return OccupancyGrid(data=data, resolution_m=resolution_m, origin_xy_m=(float(x0), float(y0)))


def demo_floor() -> OccupancyGrid:
    """A small hand-made floor (33 m x 15 m at 0.05 m) for examples and tests.

    A 2 m main corridor along y in [8, 10] m from x = 0 (a dead end) to a 8 m x 10 m hall with a 1 m pillar
    at x in [24, 32]; an X junction with a cross corridor x in [5, 7] ending in dead ends at y = 2 and 16;
    a T junction at x in [13, 15] whose branch turns right at an L into a corridor ending at x = 22.
    """
    free = [(0, 24, 8, 10), (5, 7, 2, 16), (13, 15, 8, 16), (13, 22, 14, 16), (24, 32, 4, 14)]
    return grid_from_boxes(free, [(27.5, 28.5, 8.5, 9.5)])


@dataclass(frozen=True)
class PlanningGraph:
    """The walkable lattice of a grid as a weighted graph.

    Attributes:
        xy_m: (V, 2) node positions in `map`, metres (lattice points with enough clearance).
        clearance_m: (V,) truth-grid clearance at each node, metres.
        adjacency: (V, V) sparse symmetric edge costs (metres, inflated near walls).
        cell_m: lattice spacing, metres.
    """

    xy_m: NDArrayF64
    clearance_m: NDArrayF64
    adjacency: sparse.csr_matrix
    cell_m: float

    def __post_init__(self) -> None:
        v = self.xy_m.shape[0]
        if self.xy_m.shape != (v, 2) or self.clearance_m.shape != (v,) or self.adjacency.shape != (v, v):
            msg = (f"planning graph: xy_m {self.xy_m.shape}, clearance_m {self.clearance_m.shape} and "
                   f"adjacency {self.adjacency.shape} do not agree")  # fmt: skip
            raise ValueError(msg)

    @property
    def num_nodes(self) -> int:
        """Number of walkable nodes."""
        return int(self.xy_m.shape[0])

    def nearest_node(self, xy_m: NDArrayFloat) -> tuple[NDArrayInt, NDArrayF64]:
        """Snap points to their nearest nodes.

        Args:
            xy_m: (K, 2) points in `map`, metres.

        Returns:
            (K,) node ids and (K,) distances to them, metres.
        """
        dist, node = cKDTree(self.xy_m).query(np.asarray(xy_m, dtype=np.float64).reshape(-1, 2))
        return np.asarray(node, dtype=np.int64), np.asarray(dist, dtype=np.float64)

    def shortest_paths(self, source: int) -> tuple[NDArrayF64, NDArrayInt]:
        """Dijkstra from one node to all.

        Args:
            source: node id.

        Returns:
            (V,) path costs (inf where unreachable) and (V,) predecessor ids (negative at the source and at
            unreachable nodes).
        """
        dist, pred = csgraph.dijkstra(self.adjacency, directed=False, indices=source, return_predecessors=True)
        return np.asarray(dist), np.asarray(pred, dtype=np.int64)


def _neighbour_slices(h: int, w: int, dr: int, dc: int) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """Slices of an (h, w) array pairing each cell (r, c) with its neighbour (r + dr, c + dc), dr >= 0."""
    a = (slice(0, h - dr), slice(max(0, -dc), w - max(0, dc)))
    b = (slice(dr, h), slice(max(0, dc), w - max(0, -dc)))
    return a, b


def build_planning_graph(
    grid: OccupancyGrid,
    *,
    cell_m: float = 0.1,
    min_clearance_m: float = 0.35,
    clearance_weight: float = 0.5,
    clearance_cap_m: float = 1.5,
) -> PlanningGraph:
    """Build the walkable lattice of a grid.

    An edge between neighbours a and b costs |ab| * (1 + w / c), with c the mean of the two nodes' clearances
    capped at `clearance_cap_m`: paths keep to the middle of corridors, and open halls cost their length.

    Args:
        grid: truth occupancy grid.
        cell_m: lattice spacing, metres.
        min_clearance_m: nodes need at least this clearance to the nearest non-free cell, metres.
        clearance_weight: w above, metres.
        clearance_cap_m: clearance beyond which walking is not cheaper, metres.

    Returns:
        The planning graph.

    Raises:
        SimError: no lattice point has the clearance asked for.
    """
    x0, x1, y0, y1 = grid.extent_m
    w, h = int((x1 - x0) / cell_m), int((y1 - y0) / cell_m)
    gx = x0 + (np.arange(w) + 0.5) * cell_m
    gy = y0 + (np.arange(h) + 0.5) * cell_m
    lattice_xy = np.stack(np.meshgrid(gx, gy), axis=-1)  # (h, w, 2), row = y like the grid
    clearance = grid.clearance_at(lattice_xy)
    walkable = clearance >= min_clearance_m
    if not walkable.any():
        msg = (f"no walkable cell: the grid has no point with clearance >= {min_clearance_m} m; "
               "lower min_clearance_m or widen the free space")  # fmt: skip
        raise SimError(msg)
    node_of = np.full((h, w), -1, dtype=np.int64)
    node_of[walkable] = np.arange(int(walkable.sum()))
    cost = 1.0 + clearance_weight / np.clip(clearance, min_clearance_m, clearance_cap_m)
    rows, cols, weights = [], [], []
    for dr, dc in _NEIGHBOURS:
        sa, sb = _neighbour_slices(h, w, dr, dc)
        a, b = node_of[sa], node_of[sb]
        both = (a >= 0) & (b >= 0)
        rows.append(a[both])
        cols.append(b[both])
        weights.append(np.hypot(dr, dc) * cell_m * 0.5 * (cost[sa][both] + cost[sb][both]))
    n = int(walkable.sum())
    adjacency = sparse.csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return PlanningGraph(xy_m=lattice_xy[walkable], clearance_m=clearance[walkable], adjacency=adjacency,
                         cell_m=cell_m)  # fmt: skip


def node_path(pred: NDArrayInt, target: int) -> NDArrayInt:
    """Node ids from the source to `target`, following a Dijkstra predecessor array.

    Args:
        pred: (V,) predecessors from `PlanningGraph.shortest_paths`.
        target: a node reachable from the source.

    Returns:
        (K,) node ids, source first.
    """
    path = [target]
    while pred[path[-1]] >= 0:  # a path walk, one step per node: short (a few hundred nodes)
        path.append(int(pred[path[-1]]))
    return np.asarray(path[::-1], dtype=np.int64)


def segment_min_clearance(grid: OccupancyGrid, a_xy_m: NDArrayFloat, b_xy_m: NDArrayFloat,
                          *, step_m: float = 0.05) -> NDArrayF64:  # fmt: skip
    """Smallest clearance along straight segments, sampled every `step_m` or closer.

    Args:
        grid: truth grid.
        a_xy_m: (M, 2) segment starts in `map`, metres.
        b_xy_m: (M, 2) segment ends, metres.
        step_m: sampling step, metres.

    Returns:
        (M,) minimum clearance along each segment, metres.
    """
    a = np.asarray(a_xy_m, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b_xy_m, dtype=np.float64).reshape(-1, 2)
    k = int(np.ceil(np.linalg.norm(b - a, axis=1).max(initial=0.0) / step_m)) + 1
    u = np.linspace(0.0, 1.0, max(k, 2))
    samples = a[:, None, :] + u[None, :, None] * (b - a)[:, None, :]
    return np.asarray(grid.clearance_at(samples).min(axis=1), dtype=np.float64)


def drop_collinear(xy_m: NDArrayFloat) -> NDArrayF64:
    """Remove polyline vertices where the direction does not change, (K, 2) -> (K', 2), ends kept."""
    xy = np.asarray(xy_m, dtype=np.float64)
    if xy.shape[0] < 3:
        return xy
    d = np.diff(xy, axis=0)
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    dot = np.einsum("ij,ij->i", d[:-1], d[1:])
    keep = np.concatenate([[True], (np.abs(cross) > 1e-9) | (dot <= 0), [True]])
    return np.asarray(xy[keep], dtype=np.float64)


def shortcut_path(
    xy_m: NDArrayFloat, grid: OccupancyGrid, *, min_clearance_m: float, max_lookahead: int = 40
) -> NDArrayF64:
    """Line-of-sight shortcutting: from each kept vertex, jump to the farthest vertex in sight.

    A segment is in sight when its clearance stays >= `min_clearance_m` all along; where even the next vertex is
    not (a narrow door), the original segment is kept.

    Args:
        xy_m: (K, 2) polyline in `map`, metres.
        grid: truth grid.
        min_clearance_m: clearance a shortcut must keep, metres.
        max_lookahead: vertices tried ahead of each kept one.

    Returns:
        (K', 2) polyline with the same ends, K' <= K.
    """
    xy = drop_collinear(xy_m)
    kept = [0]
    while kept[-1] < xy.shape[0] - 1:  # one step per kept vertex, each vectorised over the candidates
        i = kept[-1]
        ahead = np.arange(i + 1, min(xy.shape[0], i + 1 + max_lookahead))
        ok = segment_min_clearance(grid, np.broadcast_to(xy[i], (ahead.size, 2)), xy[ahead]) >= min_clearance_m
        kept.append(int(ahead[ok][-1]) if ok.any() else i + 1)
    return xy[kept]


def resample_polyline(xy_m: NDArrayFloat, step_m: float) -> tuple[NDArrayF64, NDArrayF64]:
    """Resample a polyline at equal arc-length spacing (at most `step_m`), keeping both ends.

    Args:
        xy_m: (K, 2) polyline, metres; consecutive duplicates are allowed.
        step_m: largest spacing, metres.

    Returns:
        (P, 2) points and (P,) their arc length from the start, metres; P >= 3.
    """
    xy = np.asarray(xy_m, dtype=np.float64)
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    xy = xy[keep]
    s = np.concatenate([[0.0], np.cumsum(seg[seg > 1e-9])])
    n = max(3, int(np.ceil(s[-1] / step_m)) + 1)
    s_new = np.linspace(0.0, s[-1], n)
    if s[-1] == 0.0:
        return np.repeat(xy[:1], n, axis=0), s_new
    return np.stack([np.interp(s_new, s, xy[:, 0]), np.interp(s_new, s, xy[:, 1])], axis=-1), s_new


def smooth_polyline(xy_m: NDArrayFloat, sigma_samples: float) -> NDArrayF64:
    """Gaussian smoothing of an evenly sampled polyline that keeps both end points fixed.

    The ends are padded by point reflection (2 p0 - p_k), which leaves the end points and straight ends exact.

    Args:
        xy_m: (P, 2) evenly sampled points, metres.
        sigma_samples: Gaussian standard deviation, in samples.

    Returns:
        (P, 2) smoothed points.
    """
    xy = np.asarray(xy_m, dtype=np.float64)
    pad = min(xy.shape[0] - 1, int(np.ceil(4 * sigma_samples)))
    if pad < 1 or sigma_samples <= 0:
        return xy.copy()
    head = 2.0 * xy[0] - xy[1 : pad + 1][::-1]
    tail = 2.0 * xy[-1] - xy[-pad - 1 : -1][::-1]
    padded = np.concatenate([head, xy, tail])
    return np.asarray(ndimage.gaussian_filter1d(padded, sigma_samples, axis=0, mode="nearest")[pad:-pad])


def smooth_within_clearance(
    xy_m: NDArrayFloat, grid: OccupancyGrid, *, sigma_samples: float, min_clearance_m: float, iterations: int = 6
) -> NDArrayF64:
    """Smooth an evenly sampled polyline, pulling it back toward the original where it would lose clearance.

    Each pass halves the smoothing displacement around the points that are too close to a wall (with a
    smooth taper, so no kink appears); after the last pass, such points take their original position.

    Args:
        xy_m: (P, 2) evenly sampled points whose clearance is >= `min_clearance_m`, metres.
        grid: truth grid.
        sigma_samples: Gaussian standard deviation, in samples.
        min_clearance_m: clearance to keep, metres.
        iterations: halving passes.

    Returns:
        (P, 2) smoothed points, clearance >= min(`min_clearance_m`, the original's).
    """
    raw = np.asarray(xy_m, dtype=np.float64)
    delta = smooth_polyline(raw, sigma_samples) - raw
    weight = np.ones(raw.shape[0])
    taper = max(1, int(2 * sigma_samples))
    for _ in range(iterations):
        bad = grid.clearance_at(raw + weight[:, None] * delta) < min_clearance_m
        if not bad.any():
            return raw + weight[:, None] * delta
        near_bad = ndimage.maximum_filter1d(bad.astype(np.float64), size=2 * taper + 1) > 0
        target = np.where(near_bad, 0.5 * weight, weight)
        weight = np.minimum(weight, ndimage.uniform_filter1d(target, size=taper, mode="nearest"))
    out = raw + weight[:, None] * delta
    bad = grid.clearance_at(out) < np.minimum(min_clearance_m, grid.clearance_at(raw))
    out[bad] = raw[bad]
    return out


def heading_and_curvature(xy_m: NDArrayFloat, step_m: float) -> tuple[NDArrayF64, NDArrayF64]:
    """Tangent direction and curvature of an evenly sampled polyline.

    Args:
        xy_m: (P, 2) points spaced `step_m` apart along the curve, metres.
        step_m: the spacing, metres.

    Returns:
        (P,) unwrapped tangent yaw in `map`, radians, and (P,) signed curvature, 1/m (left turns positive).
    """
    d = np.gradient(np.asarray(xy_m, dtype=np.float64), axis=0)
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return yaw, np.gradient(yaw) / step_m
