import math

import numpy as np
import pytest
from scipy import ndimage

from realim.errors import SimError
from realim.format.maps import OccupancyGrid
from realim.format.sequence import PoseSource, RobotTrack
from realim.geometry import planar_pose, rotation_error, transform_points, wrap_angle, yaw_of
from realim.raw.rig import load_rig
from realim.sim.planner import demo_floor, grid_from_boxes
from realim.sim.robot import (
    SIM_IM_RIG,
    RobotParams,
    fraction_in_view,
    person_in_view,
    person_reversals,
    simulate_robot,
)
from realim.sim.walker import Walk, WalkerParams, simulate_walk, stationary


@pytest.fixture(scope="module")
def floor() -> OccupancyGrid:
    return demo_floor()


@pytest.fixture(scope="module")
def walk(floor: OccupancyGrid) -> Walk:
    return simulate_walk(floor, 150.0, np.random.default_rng(3), params=WalkerParams(pause_prob=0.4))


@pytest.fixture(scope="module")
def robot(floor: OccupancyGrid, walk: Walk) -> RobotTrack:
    return simulate_robot(walk, floor, np.random.default_rng(3))


def _xy(robot: RobotTrack) -> np.ndarray:
    return robot.T_map_base[:, :2, 3]


def _ahead(robot: RobotTrack, walk: Walk) -> np.ndarray:
    """(N,) True where the robot is 1.5-2.5 m from the person."""
    gap = np.linalg.norm(_xy(robot) - walk.root_xy_m, axis=1)
    return (gap >= 1.5) & (gap <= 2.5)


def test_track_is_truth_at_the_walk_times_on_the_floor(walk: Walk, robot: RobotTrack) -> None:
    assert np.array_equal(robot.t, walk.t_s)
    assert (robot.source == PoseSource.TRUTH).all()
    assert rotation_error(robot.T_map_base[:, :3, :3]).max() < 1e-9
    assert np.allclose(robot.T_map_base[:, 2, :], [0.0, 0.0, 1.0, 0.0])  # z = 0, yaw only


def test_footprint_stays_on_free_cells(floor: OccupancyGrid, robot: RobotTrack) -> None:
    radius = RobotParams().radius_m
    assert floor.clearance_at(_xy(robot)).min() >= radius
    phi = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
    ring = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    disc = np.concatenate([np.zeros((1, 2)), 0.5 * radius * ring, radius * ring])
    footprint = _xy(robot)[:, None, :] + disc[None]
    assert floor.free[tuple(floor.cell_of(footprint).reshape(-1, 2).T)].all()


def test_speed_turn_rate_and_acceleration_limits(robot: RobotTrack) -> None:
    p, dt = RobotParams(), float(np.diff(robot.t)[0])
    step = np.diff(_xy(robot), axis=0)
    yaw = yaw_of(robot.T_map_base)
    forward = np.einsum("ij,ij->i", step, np.stack([np.cos(yaw[:-1]), np.sin(yaw[:-1])], axis=-1))
    v = forward / dt
    assert np.linalg.norm(step, axis=1).max() / dt <= p.v_max_mps + 1e-9
    assert v.min() >= -1e-9  # forward only: the rear camera looks back at the person
    assert np.abs(wrap_angle(np.diff(yaw))).max() / dt <= p.w_max_rad_s + 1e-9
    # Speed changes within the acceleration limit, but for the rare safety stop that drops it at once.
    dv = np.diff(v) / dt
    assert np.mean(np.abs(dv) <= p.accel_max_mps2 + 0.05) > 0.99


def test_robot_keeps_ahead_of_the_walking_person(walk: Walk, robot: RobotTrack) -> None:
    moving = ~stationary(walk)
    ahead = float(_ahead(robot, walk)[moving].mean())
    # Measured 0.95 here (0.88-0.95 over seeds 0-5); the misses are the seconds around U-turns while the robot
    # goes past the person.
    assert ahead >= 0.8, f"robot 1.5-2.5 m ahead on {ahead:.1%} of moving frames"
    # Ahead means in front: on the side the person walks toward, most of the time.
    vel = np.gradient(walk.root_xy_m, walk.t_s, axis=0)
    front = np.einsum("ij,ij->i", _xy(robot) - walk.root_xy_m, vel) > 0
    assert front[moving].mean() >= 0.8


def test_person_stays_in_the_rear_camera_view(floor: OccupancyGrid, walk: Walk, robot: RobotTrack) -> None:
    seen = person_in_view(robot, walk, grid=floor)
    # Measured 0.71 here (0.58-0.72 over seeds 0-5). The portrait D435 sees only 43 deg across, so the
    # person leaves the image when the robot turns a corner ahead of them (about 1 frame in 8) and while it
    # turns round at their U-turns (this small floor's hall makes many); on straight stretches it sees them.
    assert seen.mean() >= 0.55, f"person in view on {seen.mean():.1%} of frames"
    straight = _ahead(robot, walk) & (np.abs(np.gradient(np.unwrap(yaw_of(robot.T_map_base)))) < 1e-3)
    assert straight.sum() > 300 and seen[straight].mean() > 0.97


def test_robot_never_runs_into_the_person(walk: Walk, robot: RobotTrack) -> None:
    gap = np.linalg.norm(_xy(robot) - walk.root_xy_m, axis=1)
    assert gap.min() > 0.4, f"closest approach {gap.min():.2f} m"
    assert np.mean(gap < RobotParams().keep_out_m + 0.2) < 0.01


def test_robot_stops_when_the_person_pauses(walk: Walk, robot: RobotTrack) -> None:
    robot_speed = np.linalg.norm(np.gradient(_xy(robot), robot.t, axis=0), axis=1)
    labels, n = ndimage.label(stationary(walk))
    # Pauses (over 2.4 s; shorter stops are turns on the spot, while the robot is on its way past): by their
    # last half second the robot stands too.
    pauses = [run for (run,) in ndimage.find_objects(labels)[:n] if run.stop - run.start > 2.4 * 30]
    assert len(pauses) >= 3
    for run in pauses:
        assert robot_speed[run.stop - 15 : run.stop].max() < 0.1


def test_robot_gets_back_in_front_after_each_uturn(walk: Walk, robot: RobotTrack) -> None:
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(walk.root_xy_m, axis=0), axis=1))])
    tips = person_reversals(walk)
    assert len(tips) >= 2
    ahead = _ahead(robot, walk)
    for s_tip in tips:
        after = np.flatnonzero((arc > s_tip + 1.0) & (arc < s_tip + 8.0))
        assert ahead[after].mean() > 0.7, f"after the U-turn at s = {s_tip:.1f} m"


def test_same_seed_same_track(floor: OccupancyGrid, walk: Walk, robot: RobotTrack) -> None:
    again = simulate_robot(walk, floor, np.random.default_rng(3))
    other = simulate_robot(walk, floor, np.random.default_rng(4))
    assert np.array_equal(again.T_map_base, robot.T_map_base)
    assert not np.array_equal(other.T_map_base, robot.T_map_base)


def test_sim_im_cameras_are_the_default_rig_profile() -> None:
    assert load_rig() == SIM_IM_RIG  # one definition: realim/raw/rigs/jiang2024.yaml
    rear = SIM_IM_RIG.rear.mounted
    assert rear.camera.distortion == SIM_IM_RIG.rear.intrinsics.distortion and any(rear.camera.distortion)
    assert np.array_equal(rear.T_base_optical, SIM_IM_RIG.rear.mount.T_base_optical)


def test_rear_camera_mount_is_portrait_tilted_up_facing_back() -> None:
    T = SIM_IM_RIG.rear.mount.T_base_optical
    assert rotation_error(T[:3, :3]) < 1e-12
    z, x = T[:3, 2], T[:3, 0]
    assert np.allclose(z, [-math.cos(math.radians(5)), 0.0, math.sin(math.radians(5))])  # back, 5 deg up
    assert x[2] < -0.99  # image u (the 1280-pixel side) runs down the world: portrait
    assert T[2, 3] == pytest.approx(1.0)
    assert SIM_IM_RIG.rear.camera.width == 1280 and SIM_IM_RIG.rear.camera.fx == pytest.approx(910.0)
    front = SIM_IM_RIG.front.mount.T_base_optical
    assert np.allclose(front[:3, 2], [1.0, 0.0, 0.0]) and np.allclose(front[:3, 0], [0.0, -1.0, 0.0])
    assert SIM_IM_RIG.front.camera.width == 640 and front[2, 3] == pytest.approx(1.2)


def test_fraction_in_view_against_the_field_of_view() -> None:
    robot = RobotTrack(t=np.zeros(1), T_map_base=planar_pose(np.zeros(1), np.zeros(1), np.zeros(1)),
                       source=np.zeros(1, dtype=np.uint8))  # fmt: skip
    rear = SIM_IM_RIG.rear
    cam_x, cam_z = rear.mount.xyz_m[0], rear.mount.xyz_m[2]
    half_h = math.atan(360 / 910)  # horizontal half field of view in portrait: the sensor's 720 side
    half_v = math.atan(640 / 910)
    behind = cam_x - 2.0
    points = np.array([[
        [behind, 0.0, cam_z],  # straight behind: seen
        [-behind, 0.0, cam_z],  # in front of the robot: behind the camera
        [behind, 2.0 * math.tan(half_h - 0.02), cam_z],  # just inside the side edge
        [behind, 2.0 * math.tan(half_h + 0.02), cam_z],  # just outside
        [behind, 0.0, cam_z + 2.0 * math.tan(math.radians(5) + half_v - 0.02)],  # just under the top edge
        [behind, 0.0, cam_z + 2.0 * math.tan(math.radians(5) + half_v + 0.02)],  # just above it
        [cam_x - 6.5, 0.0, cam_z],  # beyond the 6 m depth range
        [np.nan, 0.0, cam_z],
    ]])  # fmt: skip
    seen = fraction_in_view(robot, points) * points.shape[1]
    assert seen[0] == pytest.approx(3.0)
    each = [fraction_in_view(robot, points[:, [k]])[0] for k in range(points.shape[1])]
    assert each == [1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    # The same point through the camera model directly: the image centre (the lens's distortion moves it by
    # p1 r^2, a thousandth of a pixel, this near the axis).
    cam = transform_points(np.linalg.inv(rear.mount.T_base_optical), points[0, 0])
    uv, _ = rear.camera.project(cam)
    assert uv[1] == pytest.approx(360.0, abs=0.01) and uv[0] > 640.0  # level target sits below the up-tilted axis


def test_person_in_view_needs_a_clear_line_of_sight() -> None:
    floor = grid_from_boxes([(0.0, 6.0, 0.0, 2.0)], [(2.9, 3.1, 0.0, 2.0)])  # a wall across the middle
    n = 3
    walk = Walk(t_s=np.arange(n) / 30.0, root_xy_m=np.tile([1.0, 1.0], (n, 1)), torso_yaw_rad=np.zeros(n),
                head_yaw_rad=np.zeros(n), style=np.zeros(n, dtype=np.uint8), rate_hz=30.0)  # fmt: skip
    robot = RobotTrack(t=walk.t_s, T_map_base=planar_pose(np.full(n, 3.25), np.ones(n), np.zeros(n)),
                       source=np.zeros(n, dtype=np.uint8))  # fmt: skip
    assert person_in_view(robot, walk).all()
    assert not person_in_view(robot, walk, grid=floor).any()


def test_bad_requests_are_refused(floor: OccupancyGrid, walk: Walk, robot: RobotTrack) -> None:
    short = Walk(t_s=walk.t_s[:1], root_xy_m=walk.root_xy_m[:1], torso_yaw_rad=walk.torso_yaw_rad[:1],
                 head_yaw_rad=walk.head_yaw_rad[:1], style=walk.style[:1], rate_hz=walk.rate_hz)  # fmt: skip
    with pytest.raises(SimError, match="needs at least 2"):
        simulate_robot(short, floor, np.random.default_rng(0))
    with pytest.raises(SimError, match="one row per robot pose"):
        fraction_in_view(robot, np.zeros((3, 2, 3)))
    with pytest.raises(SimError, match="must be > 0"):
        RobotParams(w_max_rad_s=0.0)
