import numpy as np
import pytest

from realim.converters.lift import (
    JOINT_SURFACE_DEPTH_M,
    LiftParams,
    bone_lengths_of,
    depth_windows,
    fill_gaps,
    lift_keypoints,
    lift_person,
    refine_with_bones,
    reject_jumps,
    self_occluded,
    surface_depth,
)
from realim.format.camera import PinholeCamera
from realim.format.skeleton import ROOT, Joint

CAM = PinholeCamera(640, 360, 455.0, 455.0, 319.75, 179.75, (0.04, -0.06, 0.0002, -0.0004, 0.015))
PORTRAIT = PinholeCamera(360, 640, 400.0, 402.0, 181.0, 318.0, (0.0, 0.0, 0.0, 0.0, 0.0))
# A person standing, facing -y, in their own frame (x right, z up), metres: COCO-17 order.
STANDING = np.array(
    [
        [0.0, -0.10, 1.60],  # nose
        [-0.03, -0.08, 1.65],
        [0.03, -0.08, 1.65],  # eyes (left is +x seen from the front: the person's left)
        [-0.07, 0.0, 1.62],
        [0.07, 0.0, 1.62],  # ears
        [-0.18, 0.0, 1.42],
        [0.18, 0.0, 1.42],  # shoulders
        [-0.22, 0.0, 1.12],
        [0.22, 0.0, 1.12],  # elbows
        [-0.24, -0.05, 0.85],
        [0.24, -0.05, 0.85],  # wrists
        [-0.10, 0.0, 0.95],
        [0.10, 0.0, 0.95],  # hips
        [-0.10, -0.02, 0.50],
        [0.10, -0.02, 0.50],  # knees
        [-0.10, 0.0, 0.08],
        [0.10, 0.0, 0.08],  # ankles
    ]
)
# A camera 2.5 m in front of the person at 1 m height, looking at them along +y (optical z), y down.
R_MAP_OPTICAL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def test_windows_keep_the_person_and_drop_background_and_holes() -> None:
    depth = np.full((100, 100), 4.0, dtype=np.float32)  # a wall behind
    depth[:, :50] = 2.0  # the person on the left half
    depth[40:60, 40:50] = 0.0  # a hole at the silhouette edge
    uv = np.array([[50.0, 35.0], [20.0, 20.0], [46.0, 58.0]] + [[20.0, 80.0]] * 14)
    valid = np.ones(17, dtype=bool)
    valid[3] = False  # a dropped keypoint is never sampled
    w = depth_windows(depth, uv, valid, radius_px=3)
    assert w.shape == (17, 49) and not w[3].any()
    z = surface_depth(w[None])
    assert z[0, 0] == 2.0 and z[0, 2] == 2.0  # edge windows mixing wall and holes: the person's depth
    assert np.isnan(z[0, 3])


def test_lift_inverts_the_projection_with_distortion() -> None:
    rng = np.random.default_rng(0)
    joints = np.column_stack([rng.uniform(-0.6, 0.6, 17), rng.uniform(-0.4, 0.4, 17), rng.uniform(1.5, 4.0, 17)])
    unit = joints / np.linalg.norm(joints, axis=1, keepdims=True)
    surface = joints - unit * JOINT_SURFACE_DEPTH_M[:, None]  # what the camera sees in front of each joint
    uv, seen = CAM.project(surface)
    assert seen.all()
    lifted, rays = lift_keypoints(uv[None], surface[None, :, 2], CAM)
    assert np.abs(lifted[0] - joints).max() < 1e-6
    assert np.allclose(np.linalg.norm(rays, axis=-1), 1.0)


def test_a_hidden_hip_is_put_back_at_the_pelvis_width() -> None:
    f = 20
    left = np.tile([0.07, 0.0, 2.0], (f, 1))
    right = np.tile([-0.02, 0.0, 2.11], (f, 1))  # seen from the side: the right hip is behind the left
    joints = np.full((f, 17, 3), np.nan)
    joints[:, Joint.LEFT_HIP], joints[:, Joint.RIGHT_HIP] = left, right
    conf = np.zeros((f, 17))
    conf[:, [Joint.LEFT_HIP, Joint.RIGHT_HIP]] = 0.9
    rays = joints / np.linalg.norm(joints, axis=-1, keepdims=True)
    bad = joints.copy()
    bad[5, Joint.RIGHT_HIP] = rays[5, Joint.RIGHT_HIP] * (np.linalg.norm(right[5]) - 0.12)  # depth of the left hip
    conf[5, Joint.RIGHT_HIP] = 0.6
    lengths = bone_lengths_of(bad, conf)
    assert lengths[0] == pytest.approx(np.linalg.norm(left[0] - right[0]))
    fixed, moved = refine_with_bones(bad, rays, conf, lengths, LiftParams())
    assert moved[5, Joint.RIGHT_HIP] and moved.sum() == 1
    assert np.linalg.norm(fixed[5, Joint.RIGHT_HIP] - right[5]) < 1e-3


def test_a_keypoint_on_another_limb_with_its_depth_is_hidden() -> None:
    uv = np.zeros((1, 17, 2))
    z = np.full((1, 17), 2.0)
    conf = np.full((1, 17), 0.9)
    uv[0, Joint.LEFT_HIP], uv[0, Joint.LEFT_SHOULDER] = (100, 200), (100, 100)
    uv[0, Joint.RIGHT_WRIST] = (102, 150)  # behind the left torso side, reading its depth
    uv[0, Joint.LEFT_WRIST] = (160, 150)  # beside the torso
    conf[0, [Joint.RIGHT_WRIST, Joint.LEFT_WRIST]] = 0.6
    for j in range(17):
        if j not in (Joint.LEFT_HIP, Joint.LEFT_SHOULDER, Joint.RIGHT_WRIST, Joint.LEFT_WRIST):
            uv[0, j] = (600, 20 * j)
    hidden = self_occluded(uv, z, conf, 455.0)
    assert hidden[0, Joint.RIGHT_WRIST] and not hidden[0, Joint.LEFT_WRIST] and hidden.sum() == 1


def test_short_gaps_are_filled_and_flagged_long_ones_kept() -> None:
    t = np.array([0.0, 1 / 15, 2 / 15, 5 / 15, 6 / 15, 25 / 15])
    joints = np.zeros((6, 18, 3))
    joints[:, :, 0] = np.arange(6)[:, None]
    conf = np.ones((6, 18), dtype=np.float32)
    t2, j2, _, filled = fill_gaps(t, joints, conf, 1 / 15, 0.4)
    assert filled.sum() == 2 and t2.size == 8  # two frames in the 0.2 s gap, none in the 1.3 s one
    assert np.allclose(t2[filled], [3 / 15, 4 / 15])
    assert np.allclose(j2[filled, 0, 0], [2 + 1 / 3, 2 + 2 / 3])


def test_jumps_are_dropped() -> None:
    joints = np.zeros((15, 18, 3))
    joints[:, :, 0] = np.linspace(0, 1.4, 15)[:, None]  # walking at 1.5 m/s
    joints[7, Joint.LEFT_WRIST] += [0.0, 0.8, 0.0]
    joints[10, :] += [0.0, 0.0, 0.9]  # the whole person jumps: a wrong frame
    out, dropped = reject_jumps(joints)
    assert np.isnan(out[7, Joint.LEFT_WRIST]).all() and np.isfinite(out[7, Joint.NOSE]).all()
    assert dropped.tolist() == [i == 10 for i in range(15)]


def _seen(joints_map: np.ndarray, T_map_optical: np.ndarray, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints and the z-depth of the body surface in front of each joint, as an RGB-D camera sees them."""
    T_optical_map = np.linalg.inv(T_map_optical)
    joints_cam = joints_map @ T_optical_map[:3, :3].T + T_optical_map[:3, 3]
    unit = joints_cam / np.linalg.norm(joints_cam, axis=1, keepdims=True)
    surface = joints_cam - unit * JOINT_SURFACE_DEPTH_M[:, None]
    uv, inside = camera.project(surface)
    assert inside.all()
    return uv, surface[:, 2]


def test_lift_person_recovers_the_joints_in_map_from_arrays_alone() -> None:
    """Keypoints and depth rendered from a known skeleton and camera poses, two camera models: lifted back exactly.

    Frame 3 has no depth (NaN throughout), frame 5's nose is below the confidence cut-off (NaN), and frame 7's
    left wrist has a depth hole: it is placed on its ray at the person's forearm length, where it truly is.
    """
    f, cameras = 12, (CAM, PORTRAIT)
    truth = np.zeros((f, 17, 3))
    uv, windows = np.zeros((f, 17, 2)), np.zeros((f, 17, 9), np.float32)
    T_map_optical = np.tile(np.eye(4), (f, 1, 1))
    camera_index = np.arange(f) % 2
    for i in range(f):
        walk = np.array([0.05 * i, 0.1 * i, 0.0])
        truth[i] = STANDING + walk
        T_map_optical[i, :3, :3] = R_MAP_OPTICAL
        T_map_optical[i, :3, 3] = walk + np.array([0.02 * i, -2.5, 1.0])  # the camera keeps ahead, drifting sideways
        uv[i], z = _seen(truth[i], T_map_optical[i], cameras[camera_index[i]])
        windows[i] = z[:, None]
    conf = np.full((f, 17), 0.9, np.float32)
    conf[5, Joint.NOSE] = 0.3
    windows[7, Joint.LEFT_WRIST] = 0.0
    observed = np.arange(f) != 3

    lifted = lift_person(uv, conf, windows, observed, camera_index, cameras, T_map_optical)

    want = np.concatenate([truth, truth[:, [Joint.LEFT_HIP, Joint.RIGHT_HIP]].mean(axis=1, keepdims=True)], axis=1)
    known = np.isfinite(lifted.joints_map).all(axis=-1)
    expect_known = np.ones((f, 18), dtype=bool)
    expect_known[3] = False
    expect_known[5, Joint.NOSE] = False
    assert (known == expect_known).all()
    assert np.abs(lifted.joints_map[known] - want[known]).max() < 1e-6
    assert lifted.moved.sum() == 1 and lifted.moved[7, Joint.LEFT_WRIST]
    assert np.isfinite(lifted.joints_map[7, ROOT]).all() and not lifted.hidden.any()
    assert lifted.no_depth_share == pytest.approx(1 / (11 * 17 - 1))  # the hole, of the confident observed keypoints
