import itertools
import math

import numpy as np
import pytest

from realim.errors import SimError
from realim.format.maps import FREE, OCCUPIED, OccupancyGrid
from realim.sim.planner import (
    build_planning_graph,
    demo_floor,
    drop_collinear,
    grid_from_boxes,
    heading_and_curvature,
    node_path,
    resample_polyline,
    segment_min_clearance,
    shortcut_path,
    smooth_polyline,
    smooth_within_clearance,
)

# An L: a 2 m corridor east along y in [0, 2], then north along x in [8, 10].
L_BOXES = [(0.0, 10.0, 0.0, 2.0), (8.0, 10.0, 0.0, 10.0)]


def test_grid_from_boxes_draws_free_boxes_then_pillars() -> None:
    grid = grid_from_boxes([(0.0, 4.0, 0.0, 2.0)], [(1.0, 1.5, 0.5, 1.0)], resolution_m=0.1, pad_m=0.5)
    assert grid.origin_xy_m == (-0.5, -0.5) and grid.shape == (30, 50)
    assert grid.value_at(np.array([[0.05, 0.05], [3.95, 1.95]])).tolist() == [FREE, FREE]
    assert grid.value_at(np.array([[-0.05, 1.0], [4.05, 1.0], [1.25, 0.75]])).tolist() == [OCCUPIED] * 3
    assert grid.free.sum() == 40 * 20 - 5 * 5


def test_grid_from_boxes_rejects_empty_boxes() -> None:
    with pytest.raises(SimError, match="must be non-empty"):
        grid_from_boxes([(2.0, 1.0, 0.0, 1.0)])


def test_planning_graph_keeps_clearance_and_neighbour_edges() -> None:
    grid = grid_from_boxes(L_BOXES)
    graph = build_planning_graph(grid, cell_m=0.1, min_clearance_m=0.35)
    assert graph.num_nodes > 0
    assert (grid.clearance_at(graph.xy_m) >= 0.35).all()
    # Every node of the 2 m corridor's walkable band is present: 2 - 2 * 0.35 wide, minus cell rounding.
    mid = np.abs(graph.xy_m[:, 0] - 3.05) < 1e-6
    assert 12 <= mid.sum() <= 14
    a, b = graph.adjacency.nonzero()
    length = np.linalg.norm(graph.xy_m[a] - graph.xy_m[b], axis=1)
    assert length.max() <= math.sqrt(2) * 0.1 + 1e-9
    assert (np.asarray(graph.adjacency[a, b]).ravel() >= length).all()  # costs never undercut length


def test_planning_graph_rejects_a_floor_without_room() -> None:
    with pytest.raises(SimError, match="no walkable cell"):
        build_planning_graph(grid_from_boxes([(0.0, 0.6, 0.0, 10.0)]), min_clearance_m=0.35)


def _path_between(grid: OccupancyGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float],
                  **kwargs: float) -> np.ndarray:  # fmt: skip
    graph = build_planning_graph(grid, **kwargs)
    (start, goal), _ = graph.nearest_node(np.array([start_xy, goal_xy]))
    cost, pred = graph.shortest_paths(int(start))
    assert np.isfinite(cost[goal])
    return graph.xy_m[node_path(pred, int(goal))]


def test_shortest_path_turns_the_l_and_keeps_to_the_middle() -> None:
    grid = grid_from_boxes(L_BOXES)
    xy = _path_between(grid, (1.0, 1.0), (9.0, 9.0))
    # Lattice points sit every 0.1 m: the snapped ends are within half a cell diagonal of those asked for.
    assert np.linalg.norm(xy[0] - [1.0, 1.0]) < 0.075 and np.linalg.norm(xy[-1] - [9.0, 9.0]) < 0.075
    # Down the corridor's middle: the clearance-weighted cost keeps both legs near y = 1 and x = 9.
    east = xy[(xy[:, 0] > 2.0) & (xy[:, 0] < 7.0)]
    north = xy[(xy[:, 1] > 3.0) & (xy[:, 1] < 8.0)]
    assert np.abs(east[:, 1] - 1.0).max() < 0.15 and np.abs(north[:, 0] - 9.0).max() < 0.15
    length = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
    assert 15.0 < length < 16.5  # the L's centreline is 8 + 8 m, with its corner cut on a diagonal


def test_clearance_weight_pulls_paths_off_the_wall() -> None:
    grid = grid_from_boxes([(0.0, 12.0, 0.0, 4.0)])
    hugging = _path_between(grid, (1.0, 0.6), (11.0, 0.6), clearance_weight=0.0)
    centred = _path_between(grid, (1.0, 0.6), (11.0, 0.6), clearance_weight=1.0)
    middle = slice(len(centred) // 3, 2 * len(centred) // 3)
    assert np.abs(hugging[:, 1] - 0.6).max() < 0.06  # plain shortest path: straight along the wall
    assert centred[middle, 1].mean() > 1.2  # weighted: well out toward the middle (y = 2)


def test_shortcut_straightens_a_lattice_path_in_the_open() -> None:
    grid = grid_from_boxes([(0.0, 10.0, 0.0, 6.0)])
    xy = _path_between(grid, (1.0, 1.0), (9.0, 4.0))
    assert len(drop_collinear(xy)) >= 3  # 8-connected lattice moves: diagonals and straight runs
    short = shortcut_path(xy, grid, min_clearance_m=0.45)
    assert np.array_equal(short, xy[[0, -1]])


def test_shortcut_around_a_corner_stays_in_sight() -> None:
    grid = grid_from_boxes(L_BOXES)
    xy = _path_between(grid, (1.0, 1.0), (9.0, 9.0))
    short = shortcut_path(xy, grid, min_clearance_m=0.45)
    assert np.array_equal(short[0], xy[0]) and np.array_equal(short[-1], xy[-1]) and len(short) <= 4
    dense = [np.linspace(a, b, 200) for a, b in itertools.pairwise(short)]
    assert grid.clearance_at(np.concatenate(dense)).min() >= 0.45 - 1e-9


def test_segment_min_clearance_matches_dense_sampling() -> None:
    grid = demo_floor()
    rng = np.random.default_rng(3)
    a, b = rng.uniform([0, 2], [32, 16], (20, 2)), rng.uniform([0, 2], [32, 16], (20, 2))
    dense = np.array([grid.clearance_at(np.linspace(p, q, 2000)).min() for p, q in zip(a, b, strict=True)])
    assert np.allclose(segment_min_clearance(grid, a, b, step_m=0.01), dense, atol=0.02)


def test_drop_collinear_keeps_corners_and_ends() -> None:
    xy = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2]], dtype=float)
    assert drop_collinear(xy).tolist() == [[0, 0], [2, 0], [2, 2], [1, 2]]


def test_resample_polyline_is_even_and_keeps_ends() -> None:
    xy = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    pts, s = resample_polyline(xy, 0.3)
    assert np.allclose(pts[[0, -1]], xy[[0, -1]]) and s[-1] == pytest.approx(7.0)
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert step.max() <= 0.3 + 1e-9 and np.allclose(np.diff(s), s[1])
    assert np.allclose(step[np.abs(pts[1:, 0] - 3.0) > 1e-9], s[1])  # exact along straight stretches


def test_smoothing_pins_ends_keeps_lines_and_rounds_corners() -> None:
    line, _ = resample_polyline(np.array([[0.0, 0.0], [5.0, 2.0]]), 0.05)
    assert np.allclose(smooth_polyline(line, 8.0), line)
    corner, _ = resample_polyline(np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]]), 0.05)
    smooth = smooth_polyline(corner, 8.0)
    assert np.allclose(smooth[[0, -1]], corner[[0, -1]], atol=1e-12, rtol=0.0)
    _, k_raw = heading_and_curvature(corner, 0.05)
    _, k_smooth = heading_and_curvature(smooth, 0.05)
    assert np.abs(k_smooth).max() < 0.2 * np.abs(k_raw).max()
    assert np.abs(k_smooth).max() < 3.0  # a corner radius of a few tenths of a metre


def test_smoothing_within_clearance_never_goes_closer_than_asked() -> None:
    grid = grid_from_boxes(L_BOXES)
    # A polyline hugging the inner corner of the L at 0.35 m, where free smoothing would cut into the wall.
    raw, _ = resample_polyline(np.array([[1.0, 1.0], [7.65, 1.65], [7.65, 1.65], [8.35, 9.0]]), 0.05)
    assert grid.clearance_at(smooth_polyline(raw, 20.0)).min() < 0.3
    out = smooth_within_clearance(raw, grid, sigma_samples=20.0, min_clearance_m=0.3)
    assert grid.clearance_at(out).min() >= min(0.3, grid.clearance_at(raw).min())
    assert np.allclose(out[[0, -1]], raw[[0, -1]], atol=1e-12, rtol=0.0)


def test_curvature_of_a_circle() -> None:
    phi = np.linspace(0.0, math.pi, 400)
    xy = 2.0 * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    yaw, k = heading_and_curvature(xy, 2.0 * (phi[1] - phi[0]))
    assert np.allclose(k[5:-5], 0.5, rtol=1e-3)
    assert np.allclose(yaw[5:-5], phi[5:-5] + math.pi / 2, atol=1e-3)
