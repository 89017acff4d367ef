"""The robot's poses in `map`: the odometry as read, composed with rtabmap's optimised keyframe poses.

The math is in `realim.converters.poses`; this module joins the odometry messages and the database to it and
says what was assumed (odometry in another child frame, rtabmap without its optimised poses).
"""

from dataclasses import dataclass

import numpy as np

from realim.converters.poses import KeyframePoses, keyframe_poses, robot_track
from realim.converters.stream import OdometryLog
from realim.errors import ConvertError
from realim.format.sequence import RobotTrack
from realim.raw.rosmsgs import transforms_from_quaternions
from realim.raw.rtabmap.reader import RtabmapDatabase

__all__ = ["RobotPoses", "database_keyframes", "robot_poses"]


def database_keyframes(db: RtabmapDatabase) -> tuple[KeyframePoses, bool]:
    """rtabmap's keyframes with their optimised poses, or their odometry poses (False) without Admin.opt_*.

    Raises:
        ConvertError: the database has no node with a pose.
    """
    nodes = db.nodes()
    if nodes.ids.size == 0:
        msg = f"{db.path}: the rtabmap database has no nodes with a pose"
        raise ConvertError(msg)
    opt = db.optimized_poses()
    if opt is None:
        return KeyframePoses(nodes.ids, nodes.stamp_s, nodes.T_odom_base), False
    return keyframe_poses(nodes.ids, nodes.stamp_s, *opt), True


@dataclass(frozen=True)
class RobotPoses:
    """The robot track and how it was made.

    Attributes:
        track: poses at the odometry stamps, with their sources.
        optimised: rtabmap's optimised keyframe poses were used (False: odometry only).
        warnings: what was assumed.
    """

    track: RobotTrack
    optimised: bool
    warnings: tuple[str, ...]


def robot_poses(odometry: OdometryLog, db: RtabmapDatabase, *, base_frame: str, odometry_topic: str) -> RobotPoses:
    """Robot poses from the odometry and the database's keyframes.

    Args:
        odometry: the odometry messages as read (stamp order; repeated stamps keep the first).
        db: the rtabmap database.
        base_frame: the rig's robot base frame.
        odometry_topic: the odometry topic (for messages).

    Raises:
        ConvertError: no odometry, no node with a pose, or no keyframe within the odometry's span.
    """
    if odometry.stamp_ns.size == 0:
        msg = f"{odometry_topic}: no odometry messages; robot poses need them"
        raise ConvertError(msg)
    warnings = []
    if odometry.child_frame and odometry.child_frame != base_frame:
        warnings.append(
            f"odometry child frame is '{odometry.child_frame}', not the rig's base '{base_frame}'; used as the base"
        )
    stamps = odometry.stamp_ns
    keep = np.concatenate([[True], np.diff(stamps) > 0])  # strictly increasing stamps
    pose = odometry.pose[keep]
    T_odom_base = transforms_from_quaternions(pose[:, :3], pose[:, 3:], odometry_topic)
    keyframes, optimised = database_keyframes(db)
    if not optimised:
        warnings.append(
            f"{db.path.name}: no optimised poses (Admin.opt_* empty: rtabmap did not shut down "
            "cleanly); robot poses are odometry only and drift"
        )
    track = robot_track(stamps[keep] * 1e-9, T_odom_base, keyframes if optimised else None)
    return RobotPoses(track, optimised, tuple(warnings))
