import math

import numpy as np
import pytest

from realim.format.camera import PinholeCamera
from realim.format.maps import OccupancyGrid
from realim.format.skeleton import DRAW_BONES, ROOT
from realim.geometry import planar_pose, se3
from realim.palette import (
    FREE_SHADE,
    OCCUPIED_SHADE,
    UNKNOWN_SHADE,
    height_colors,
    occupancy_shades,
    prediction_name,
    prediction_rgb,
)
from realim.typing import NDArrayF32, NDArrayFloat
from realim.viewer.scene import (
    bone_segments,
    decimate_path,
    fill_missing,
    forecast_segments,
    frustum_fov_aspect,
    ground_texture,
    polyline_segments,
    scene_origin,
    viewpoint,
    wxyz_position,
)


def skeleton(rng: np.random.Generator, n: int = 1) -> NDArrayF32:
    return rng.normal(size=(n, 18, 3)).astype(np.float32) + np.array([40.0, 20.0, 1.0], dtype=np.float32)


def test_bones_follow_the_drawing_skeleton_and_collapse_missing_joints_onto_the_root() -> None:
    j = skeleton(np.random.default_rng(0))[0]
    j[3] = np.nan  # left ear missing
    seg = bone_segments(j)
    assert seg.shape == (len(DRAW_BONES), 2, 3) and seg.dtype == np.float32 and np.isfinite(seg).all()
    for k, (a, b) in enumerate(DRAW_BONES):
        want_a = j[ROOT] if a == 3 else j[a]
        want_b = j[ROOT] if b == 3 else j[b]
        np.testing.assert_array_equal(seg[k, 0], want_a)
        np.testing.assert_array_equal(seg[k, 1], want_b)
    batched = bone_segments(np.stack([j, j]))
    assert batched.shape == (2, len(DRAW_BONES), 2, 3)
    np.testing.assert_array_equal(fill_missing(j)[3], j[ROOT])


def test_path_only_skeletons_draw_nothing_but_the_root() -> None:
    j = np.full((18, 3), np.nan, dtype=np.float32)
    j[ROOT] = (1.0, 2.0, 0.9)
    seg = bone_segments(j)
    np.testing.assert_array_equal(seg, np.broadcast_to(j[ROOT], seg.shape))


def test_decimated_paths_keep_both_ends_and_roughly_the_spacing() -> None:
    s = np.linspace(0.0, 10.0, 1001)
    pts = np.stack([s, np.zeros_like(s), np.zeros_like(s)], axis=1)
    kept = decimate_path(pts, 0.5)
    np.testing.assert_allclose(kept[[0, -1]], pts[[0, -1]])
    steps = np.diff(kept[:, 0])
    assert len(kept) == 21 and np.allclose(steps, 0.5, atol=1e-5)
    segs = polyline_segments(kept)
    assert segs.shape == (20, 2, 3)
    np.testing.assert_array_equal(segs[1:, 0], segs[:-1, 1])


def test_forecast_segments_hold_the_path_from_the_present_then_the_chosen_skeletons() -> None:
    rng = np.random.default_rng(1)
    fut = skeleton(rng, 15)
    start = np.array([40.0, 20.0, 1.0], dtype=np.float32)
    seg = forecast_segments(start, fut, (4, 9, 14))
    assert seg.shape == (15 + 3 * len(DRAW_BONES), 2, 3)
    np.testing.assert_array_equal(seg[0, 0], start)
    np.testing.assert_array_equal(seg[14, 1], fut[14, ROOT])
    np.testing.assert_array_equal(seg[15:], bone_segments(fut[[4, 9, 14]]).reshape(-1, 2, 3))
    history = forecast_segments(np.full(3, np.nan), fut, (14,))
    assert history.shape == (14 + len(DRAW_BONES), 2, 3)
    np.testing.assert_array_equal(history[0, 0], fut[0, ROOT])


def test_the_ground_texture_keeps_cells_where_the_map_has_them() -> None:
    data = np.zeros((30, 50), dtype=np.int8)
    data[0, 49] = 100  # smallest y, largest x
    data[29, 0] = -1  # largest y, smallest x
    grid = OccupancyGrid(data=data, resolution_m=0.1, origin_xy_m=(-2.0, 3.0))
    tex = ground_texture(grid)
    assert tex.image.shape == (30, 50, 3) and tex.cells_per_px == 1
    assert tuple(tex.image[0, 49]) == (OCCUPIED_SHADE,) * 3
    assert tuple(tex.image[29, 0]) == (UNKNOWN_SHADE,) * 3
    assert tuple(tex.image[10, 10]) == (FREE_SHADE,) * 3
    assert tex.size_xy_m == pytest.approx((5.0, 3.0))
    assert tex.center_xy_m == pytest.approx((0.5, 4.5))


def test_big_maps_are_block_reduced_and_an_occupied_cell_survives() -> None:
    data = np.zeros((10, 25), dtype=np.int8)
    data[9, 24] = 100
    grid = OccupancyGrid(data=data, resolution_m=0.05, origin_xy_m=(0.0, 0.0))
    tex = ground_texture(grid, max_px=10)
    assert tex.cells_per_px == 3 and tex.image.shape == (4, 9, 3)
    assert tuple(tex.image[3, 8]) == (OCCUPIED_SHADE,) * 3
    assert (tex.image[:3, :8] == FREE_SHADE).all()
    assert tex.size_xy_m == pytest.approx((9 * 3 * 0.05, 4 * 3 * 0.05))


def quat_rotate(wxyz: NDArrayFloat, v: NDArrayFloat) -> NDArrayFloat:
    w, xyz = wxyz[0], wxyz[1:]
    return v + 2.0 * np.cross(xyz, np.cross(xyz, v) + w * v)


def test_node_poses_rotate_like_the_transforms() -> None:
    T = planar_pose(np.array([1.0, -3.0]), np.array([2.0, 5.0]), np.array([0.3, -2.9]), 0.4)
    T[1, :3, :3] = T[1, :3, :3] @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    wxyz, xyz = wxyz_position(T)
    assert wxyz.shape == (2, 4) and xyz.shape == (2, 3)
    np.testing.assert_allclose(np.linalg.norm(wxyz, axis=1), 1.0)
    v = np.array([0.2, -0.7, 1.3])
    for k in range(2):
        np.testing.assert_allclose(quat_rotate(wxyz[k], v), T[k, :3, :3] @ v, atol=1e-12)
        np.testing.assert_allclose(xyz[k], T[k, :3, 3])
    single, _ = wxyz_position(se3(np.eye(3), np.zeros(3)))
    np.testing.assert_allclose(single, [1.0, 0.0, 0.0, 0.0])


def test_frustum_fov_is_vertical_and_aspect_width_over_height() -> None:
    cam = PinholeCamera(width=1280, height=720, fx=910.0, fy=910.0, cx=640.0, cy=360.0)
    fov, aspect = frustum_fov_aspect(cam)
    assert fov == pytest.approx(2 * math.atan(360 / 910)) and aspect == pytest.approx(1280 / 720)


def test_the_origin_is_the_cloud_centroid_on_the_floor() -> None:
    pts = np.array([[10.0, 20.0, 0.0], [12.0, 24.0, 3.0]])
    np.testing.assert_allclose(scene_origin(pts, np.zeros((1, 3))), [11.0, 22.0, 0.0])
    np.testing.assert_allclose(scene_origin(np.zeros((0, 3)), np.array([[1.0, 2.0, 0.9]])), [1.0, 2.0, 0.0])


def test_height_colours_run_from_the_first_to_the_last_viridis_stop() -> None:
    z = np.linspace(0.0, 3.0, 101)
    rgb = height_colors(z)
    assert rgb.shape == (101, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[0]) == (68, 1, 84) and tuple(rgb[-1]) == (253, 231, 37)
    assert (np.diff(rgb[:, 1].astype(int)) >= 0).all()  # green rises monotonically along viridis
    assert height_colors(np.zeros(0)).shape == (0, 3)


def test_occupancy_shades_and_prediction_colours() -> None:
    shades = occupancy_shades(np.array([[-1, 0, 50, 100]], dtype=np.int8))
    assert shades.tolist() == [[UNKNOWN_SHADE, FREE_SHADE, (FREE_SHADE + OCCUPIED_SHADE) // 2, OCCUPIED_SHADE]]
    assert prediction_rgb(0) == (225, 25, 25) and prediction_name(0) == "red"
    assert prediction_rgb(5) == prediction_rgb(0) and prediction_name(6) == prediction_name(1)


def test_the_viewpoint_stands_on_the_robots_side_of_the_person() -> None:
    person, robot = np.array([1.0, 1.0, 0.9]), np.array([4.0, 5.0, 0.0])
    np.testing.assert_allclose(viewpoint(person, robot, distance_m=5.0, height_m=2.0), [4.0, 5.0, 2.9])
    south_west = viewpoint(person, person, distance_m=math.sqrt(2.0), height_m=1.0)
    np.testing.assert_allclose(south_west, [0.0, 0.0, 1.9], atol=1e-12)
