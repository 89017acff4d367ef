import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from realim.geometry import (
    interpolate_poses,
    invert,
    planar_pose,
    rot_z,
    rotation_error,
    se3,
    transform_points,
    wrap_angle,
    yaw_of,
)
from realim.typing import NDArrayF64

finite = st.floats(-50, 50, allow_nan=False)


def random_T(seed: int) -> NDArrayF64:
    rng = np.random.default_rng(seed)
    return se3(Rotation.random(random_state=seed).as_matrix(), rng.uniform(-10, 10, 3))


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 2**31 - 1))
def test_group_axioms(seed_a: int, seed_b: int) -> None:
    A, B = random_T(seed_a), random_T(seed_b)
    assert np.allclose(A @ invert(A), np.eye(4), atol=1e-12)
    assert np.allclose(invert(A @ B), invert(B) @ invert(A), atol=1e-10)
    p = np.random.default_rng(seed_a).normal(size=(5, 3))
    assert np.allclose(transform_points(A @ B, p), transform_points(A, transform_points(B, p)), atol=1e-10)
    assert rotation_error((A @ B)[:3, :3]) < 1e-12


def test_batched_transform_matches_loop() -> None:
    Ts = np.stack([random_T(i) for i in range(4)])
    pts = np.random.default_rng(0).normal(size=(4, 7, 3))
    batched = transform_points(Ts, pts)
    for i in range(4):
        assert np.allclose(batched[i], (Ts[i, :3, :3] @ pts[i].T).T + Ts[i, :3, 3])


@given(finite)
def test_yaw_round_trip(yaw: float) -> None:
    assert np.isclose(wrap_angle(yaw_of(rot_z(yaw)) - yaw), 0.0, atol=1e-9)


def test_wrap_angle_range() -> None:
    a = wrap_angle(np.linspace(-20, 20, 1001))
    assert a.min() >= -np.pi and a.max() < np.pi


def test_planar_pose_moves_origin() -> None:
    T = planar_pose(np.array([1.0]), np.array([2.0]), np.array([np.pi / 2]))
    assert np.allclose(transform_points(T[0], np.array([1.0, 0.0, 0.0])), [1.0, 3.0, 0.0])


def test_rotation_error_flags_non_rotations() -> None:
    assert rotation_error(np.eye(3)) == 0
    assert rotation_error(np.diag([1.0, 1.0, -1.0])) == pytest.approx(2.0)
    assert rotation_error(1.01 * np.eye(3)) > 1e-3


def test_interpolate_poses_midpoint() -> None:
    T = planar_pose(np.array([0.0, 2.0]), np.array([0.0, 0.0]), np.array([0.0, np.pi / 2]))
    mid = interpolate_poses(np.array([0.5]), np.array([0.0, 1.0]), T)[0]
    assert np.allclose(mid[:3, 3], [1.0, 0.0, 0.0])
    assert np.isclose(yaw_of(mid), np.pi / 4)
