"""Robot poses: rtabmap's optimised keyframe poses, with odometry interpolated between them.

rtabmap optimises only its keyframes (nodes) and writes their map poses to Admin.opt_poses on a clean
shutdown; Node.pose is odometry. At each node the correction map <- odom is C = T_map_base(opt) *
inv(T_odom_base(t_node)), with the odometry the converter composes with, interpolated at the node's stamp.
Between nodes C is interpolated (it changes slowly, as odometry drifts); at any odometry stamp
T_map_base = C(t) * T_odom_base(t). Without opt_* the odometry alone is used, in the odom frame.
"""

from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.errors import ConvertError
from realim.format.sequence import PoseSource, RobotTrack
from realim.geometry import interpolate_poses, invert
from realim.typing import NDArrayF64, NDArrayInt

__all__ = ["KEYFRAME_MATCH_S", "KeyframePoses", "keyframe_poses", "robot_track"]

KEYFRAME_MATCH_S: Final = 1e-3  # an odometry stamp this close to a node stamp is that keyframe's pose


@dataclass(frozen=True)
class KeyframePoses:
    """Optimised poses of rtabmap's nodes.

    Attributes:
        ids: (K,) node ids.
        stamp_s: (K,) node stamps, seconds, increasing.
        T_map_base: (K, 4, 4) optimised poses.
    """

    ids: NDArrayInt
    stamp_s: NDArrayF64
    T_map_base: NDArrayF64


def keyframe_poses(
    node_ids: NDArrayInt, node_stamp_s: NDArrayF64, opt_ids: NDArrayInt, opt_T_map_base: NDArrayF64
) -> KeyframePoses:
    """Join Admin.opt_* with the Node table by id (nodes missing from either side are left out), in stamp order."""
    common, in_nodes, in_opt = np.intersect1d(node_ids, opt_ids, return_indices=True)
    order = np.argsort(node_stamp_s[in_nodes], kind="stable")
    return KeyframePoses(common[order], node_stamp_s[in_nodes][order], opt_T_map_base[in_opt][order])


def robot_track(odom_t: NDArrayF64, T_odom_base: NDArrayF64, keyframes: KeyframePoses | None) -> RobotTrack:
    """Robot poses in `map` at the odometry stamps.

    Args:
        odom_t: (M,) odometry stamps, seconds, increasing.
        T_odom_base: (M, 4, 4) odometry poses.
        keyframes: rtabmap's optimised keyframes, or None to keep the odometry as it is.

    Returns:
        The track; `source` marks keyframe poses, interpolated ones between keyframes, and odometry-only ones
        before the first and after the last keyframe (or everywhere without keyframes).

    Raises:
        ConvertError: fewer than two odometry poses.
    """
    if odom_t.size < 2:
        msg = f"the odometry topic has {odom_t.size} message(s); at least 2 are needed for robot poses"
        raise ConvertError(msg)
    if keyframes is None or keyframes.stamp_s.size == 0:
        return RobotTrack(t=odom_t, T_map_base=T_odom_base, source=np.full(odom_t.size, PoseSource.ODOMETRY, np.uint8))
    node_t = keyframes.stamp_s
    inside = (node_t >= odom_t[0]) & (node_t <= odom_t[-1])
    node_t, T_opt = node_t[inside], keyframes.T_map_base[inside]
    if node_t.size == 0:
        msg = "no rtabmap keyframe stamp lies within the odometry's time span; do the database and bags match?"
        raise ConvertError(msg)
    correction = T_opt @ invert(interpolate_poses(node_t, odom_t, T_odom_base))
    if node_t.size == 1:
        C = np.broadcast_to(correction[0], T_odom_base.shape)
    else:
        C = interpolate_poses(odom_t, node_t, correction)
    source = np.full(odom_t.size, PoseSource.INTERPOLATED, dtype=np.uint8)
    source[(odom_t < node_t[0]) | (odom_t > node_t[-1])] = PoseSource.ODOMETRY
    nearest = np.clip(np.searchsorted(node_t, odom_t), 1, max(node_t.size - 1, 1))
    gap = np.minimum(
        np.abs(odom_t - node_t[nearest - 1]), np.abs(odom_t - node_t[np.minimum(nearest, node_t.size - 1)])
    )
    source[gap <= KEYFRAME_MATCH_S] = PoseSource.OPTIMISED_KEYFRAME
    # einsum, not matmul: BLAS threads contend with open3d's on two cores
    return RobotTrack(t=odom_t, T_map_base=np.einsum("nij,njk->nik", C, T_odom_base), source=source)
