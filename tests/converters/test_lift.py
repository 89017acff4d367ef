import numpy as np
import pytest
from realim.converters.lift import (
    JOINT_SURFACE_DEPTH_M,
    LiftParams,
    bone_lengths_of,
    depth_windows,
    fill_gaps,
    lift_keypoints,
    refine_with_bones,
    reject_jumps,
    self_occluded,
    surface_depth,
)

from realim.format.camera import PinholeCamera
from realim.format.skeleton import Joint

CAM = PinholeCamera(640, 360, 455.0, 455.0, 319.75, 179.75, (0.04, -0.06, 0.0002, -0.0004, 0.015))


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
