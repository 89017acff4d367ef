"""Rigid transforms as 4x4 homogeneous matrices. `T_a_b` maps points from frame b into frame a."""

import numpy as np

from realim.typing import NDArrayF64, NDArrayFloat

__all__ = [
    "interpolate_poses",
    "invert",
    "planar_pose",
    "rot_z",
    "rotation_error",
    "se3",
    "transform_points",
    "wrap_angle",
    "yaw_of",
]


def se3(R: NDArrayFloat, t: NDArrayFloat) -> NDArrayF64:
    """Assemble transforms from rotations and translations.

    Args:
        R: (..., 3, 3) rotation matrices.
        t: (..., 3) translations, metres.

    Returns:
        (..., 4, 4) homogeneous transforms.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*shape, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert(T: NDArrayFloat) -> NDArrayF64:
    """Inverse of rigid transforms, (..., 4, 4) -> (..., 4, 4), using R^T rather than a general inverse."""
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    return se3(R, -np.einsum("...ij,...j->...i", R, T[..., :3, 3]))


def transform_points(T_a_b: NDArrayFloat, points_b: NDArrayFloat) -> NDArrayF64:
    """Map points from frame b into frame a.

    Args:
        T_a_b: (4, 4) transform, or (N, 4, 4) broadcast against points' leading axis.
        points_b: (..., 3) points in frame b.

    Returns:
        (..., 3) points in frame a.
    """
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    if T_a_b.ndim == 2:
        return np.asarray(points_b, dtype=np.float64) @ T_a_b[:3, :3].T + T_a_b[:3, 3]
    R, t = T_a_b[..., :3, :3], T_a_b[..., :3, 3]
    extra = np.asarray(points_b).ndim - T_a_b.ndim + 1  # axes of points between the batch and xyz
    for _ in range(extra):
        R, t = R[:, None], t[:, None]
    return np.einsum("...ij,...j->...i", R, points_b) + t


def rot_z(yaw: NDArrayFloat | float) -> NDArrayF64:
    """Rotations about +z by `yaw` radians, (...,) -> (..., 3, 3)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((*yaw.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


def planar_pose(x: NDArrayFloat, y: NDArrayFloat, yaw: NDArrayFloat, z: NDArrayFloat | float = 0.0) -> NDArrayF64:
    """Transforms for poses on the floor plane: translation (x, y, z), rotation yaw about +z; (N,) -> (N, 4, 4)."""
    t = np.stack(np.broadcast_arrays(x, y, z), axis=-1)
    return se3(rot_z(yaw), t)


def yaw_of(T: NDArrayFloat) -> NDArrayF64:
    """Heading (yaw about +z, radians) of the x axis of transforms (..., 4, 4) or rotations (..., 3, 3)."""
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


def wrap_angle(a: NDArrayFloat | float) -> NDArrayF64:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def rotation_error(R: NDArrayFloat) -> NDArrayF64:
    """How far (..., 3, 3) matrices are from rotations: max |R^T R - I| and |det R - 1| together, per matrix."""
    R = np.asarray(R, dtype=np.float64)
    eye = np.eye(3)
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - eye).max(axis=(-1, -2))
    return np.maximum(ortho, np.abs(np.linalg.det(R) - 1.0))


def interpolate_poses(t_query: NDArrayFloat, t: NDArrayFloat, T: NDArrayFloat) -> NDArrayF64:
    """Interpolate transforms in time: linear translation, spherical-linear rotation.

    Args:
        t_query: (Q,) query times, seconds, inside [t[0], t[-1]].
        t: (M,) strictly increasing times, seconds.
        T: (M, 4, 4) transforms at those times.

    Returns:
        (Q, 4, 4) interpolated transforms.
    """
    from scipy.spatial.transform import Rotation, Slerp  # imported on use: most callers never interpolate

    slerp = Slerp(t, Rotation.from_matrix(T[:, :3, :3]))
    R = slerp(np.clip(t_query, t[0], t[-1])).as_matrix()
    trans = np.stack(
        [np.interp(t_query, t, T[:, 0, 3]), np.interp(t_query, t, T[:, 1, 3]), np.interp(t_query, t, T[:, 2, 3])],
        axis=-1,
    )
    return se3(R, trans)
