"""The rear camera's view, checked against independent computations from the rig profile's numbers."""

import math

import numpy as np
import pytest
from followahead_worlds import floor, pose_facing, skeleton

from realim.followahead.body import BodyParams, _raster, view_figures
from realim.followahead.view import ViewModel
from realim.format.maps import OCCUPIED
from realim.raw.rig import load_rig

RIG = load_rig("jiang2024")
REAR = RIG.rear  # x -0.25 m, z 1.0 m, facing back, 5 deg up, portrait; fx = fy = 910, 1280 x 720


def open_floor() -> ViewModel:
    return ViewModel(REAR.mounted, floor((20.0, 20.0), [(0.5, 0.5, 19.5, 19.5)]))


def camera_centre_and_axis(pose: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """From the profile's mount numbers alone: optical centre and axis in `map`."""
    x, y, yaw = pose
    mx, my, mz = REAR.mount.xyz_m
    centre = np.array([x + math.cos(yaw) * mx - math.sin(yaw) * my, y + math.sin(yaw) * mx + math.cos(yaw) * my, mz])
    look = yaw + math.radians(REAR.mount.yaw_deg)
    up = math.radians(REAR.mount.tilt_up_deg)
    return centre, np.array([math.cos(look) * math.cos(up), math.sin(look) * math.cos(up), math.sin(up)])


@pytest.mark.parametrize("distance_m", [0.8, 2.0, 5.5])
def test_a_point_on_the_optical_axis_images_at_the_principal_point(distance_m: float) -> None:
    view = open_floor()
    pose = (10.0, 9.0, 0.7)
    centre, axis = camera_centre_and_axis(pose)
    uv, seen = view.project(np.array([pose]), (centre + distance_m * axis)[None, None])
    k = REAR.intrinsics
    assert uv[0, 0] == pytest.approx([k.cx, k.cy], abs=1e-6)
    assert seen[0, 0]
    behind = centre - distance_m * axis
    assert not view.project(np.array([pose]), behind[None, None])[1][0, 0]


def test_portrait_mount_turns_the_image_long_side_vertical() -> None:
    view = open_floor()
    pose = (10.0, 9.0, 0.0)
    centre, axis = camera_centre_and_axis(pose)
    up = centre + 3.0 * axis + np.array([0.0, 0.0, 0.5])  # above the axis: along image u (rolled +90 deg)
    uv, _ = view.project(np.array([pose]), up[None, None])
    k = REAR.intrinsics
    assert abs(uv[0, 0, 0] - k.cx) > 100 and abs(uv[0, 0, 1] - k.cy) < 20
    # the floor-plane half field of view is the short side's: atan(360 / 910) = 21.6 deg, less the distortion's edge
    assert math.degrees(view.half_fov_rad) == pytest.approx(math.degrees(math.atan(360 / 910)), abs=1.0)


def test_a_wall_cell_between_camera_and_person_occludes_them() -> None:
    grid = floor((20.0, 20.0), [(0.5, 0.5, 19.5, 19.5)])
    view = ViewModel(REAR.mounted, grid)
    person = np.array([[8.0, 10.0]])
    pose = pose_facing(view.axis_yaw_rad, 11.0, 10.0, (8.0, 10.0))  # 3 m away, looking straight at them
    joints = skeleton(person, np.array([0.0]))[None, 0][None][0]
    figs = view_figures(pose[None], joints, view, BodyParams())
    assert figs.detected[0] and figs.keypoints[0] == 17
    grid.data[195:205, 190] = OCCUPIED  # one cell thick, 0.5 m wide, at x = 9.5 m across the line of sight
    blocked = view_figures(pose[None], joints, ViewModel(REAR.mounted, grid), BodyParams())
    assert not blocked.detected[0] and blocked.keypoints[0] == 0 and blocked.area[0] == 0.0
    assert np.isnan(blocked.distance[0])


def test_a_person_facing_the_camera_on_its_axis_is_centred_and_fills_a_plausible_share() -> None:
    view = open_floor()
    pose = pose_facing(view.axis_yaw_rad, 12.0, 10.0, (10.0, 10.0))
    near = view_figures(pose[None], skeleton(np.array([[10.0, 10.0]]), np.array([0.0])), view, BodyParams())
    far = view_figures(pose[None], skeleton(np.array([[8.0, 10.0]]), np.array([0.0])), view, BodyParams())
    # the box centre near the image centre: the body's middle (0.9 m) sits 0.25 m below the axis at 1.75 m
    assert near.detected[0] and near.distance[0] == pytest.approx(0.25 / 1.75 * 910 / 1280, abs=0.03)
    assert 0.05 < near.area[0] < 0.4
    # camera 1.75 m then 3.75 m away: area scales with the inverse square (pinhole), within raster and distortion
    assert far.area[0] / near.area[0] == pytest.approx((1.75 / 3.75) ** 2, rel=0.15)


def test_capsule_raster_matches_the_analytic_area() -> None:
    a, b, r = np.array([[300.0, 200.0]]), np.array([[700.0, 500.0]]), np.array([60.0])
    covered, box = _raster(a, b, r, 1280, 720, 2)
    length = float(np.linalg.norm(b - a))
    assert covered * 1280 * 720 == pytest.approx(2 * 60 * length + math.pi * 60**2, rel=0.01)
    assert box is not None and box == pytest.approx([240, 140, 760, 560], abs=2.0)
