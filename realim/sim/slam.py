"""A model of the robot's localisation stack: drifting odometry, rtabmap's keyframes and their optimised poses.

The UKF's /odometry/filtered and rtabmap's visual odometry drift (`realim.sim.odometry`). rtabmap adds a node
on a front frame at its keyframe rate, but only after enough motion (`RGBD/LinearUpdate`, `RGBD/AngularUpdate`),
and its graph optimisation leaves each node's pose a few millimetres off the truth, smoothly along the graph.
The correction map <- odom it publishes is that of the last node it has processed, `PROCESSING_DELAY_S` after
the node's frame. Loop closures join nodes that revisit a place after `LOOP_MIN_GAP_S`.
"""

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Final

import numpy as np

from realim.format.sequence import RobotTrack
from realim.geometry import interpolate_poses, invert, planar_pose, wrap_angle, yaw_of
from realim.raw.rig import RigProfile
from realim.sim.odometry import UKF_DRIFT, VISUAL_DRIFT, Odometry, simulate_odometry
from realim.sim.schedule import Schedule
from realim.sim.walker import smooth_noise
from realim.typing import NDArrayF64, NDArrayInt

__all__ = ["PROCESSING_DELAY_S", "SlamRun", "loop_closures", "simulate_slam"]

PROCESSING_DELAY_S: Final = 0.1  # rtabmap's node processing: a node enters the map this long after its frame
LOOP_MIN_GAP_S: Final = 20.0
LOOP_MAX_M: Final = 1.0
LOOP_MAX_TURN_RAD: Final = 0.5
# Error of rtabmap's optimised keyframe poses (smooth over the graph).
OPT_SD_M: Final = 0.004
OPT_SD_RAD: Final = math.radians(0.08)
# rtabmap 0.20's defaults of RGBD/LinearUpdate (m) and RGBD/AngularUpdate (rad), where the rig sets none.
DEFAULT_KEYFRAME_MOVE: Final = (0.1, 0.1)


@dataclass(frozen=True, eq=False)
class SlamRun:
    """What the localisation stack produced over one recording.

    Attributes:
        odom: /odometry/filtered at the schedule's odometry times (the UKF).
        visual_odom: rtabmap's visual odometry at the front frames.
        T_odom_base_front: (F, 4, 4) the UKF's odometry at each front frame, metres.
        keyframes: (K,) indices of the front frames that became rtabmap nodes (node id = index + 1).
        keyframe_t: (K,) their frame times, seconds.
        T_map_base_key: (K, 4, 4) the nodes' optimised poses in `map`, metres.
    """

    odom: Odometry
    visual_odom: Odometry
    T_odom_base_front: NDArrayF64
    keyframes: NDArrayInt
    keyframe_t: NDArrayF64
    T_map_base_key: NDArrayF64

    @property
    def T_odom_base_key(self) -> NDArrayF64:
        """(K, 4, 4) the odometry at each node (its Node.pose), metres."""
        return self.T_odom_base_front[self.keyframes]

    @cached_property
    def T_map_odom_key(self) -> NDArrayF64:
        """(K, 4, 4) the correction map <- odom rtabmap computes at each node."""
        return self.T_map_base_key @ invert(self.T_odom_base_key)

    def keyframe_index(self, front_frame: int) -> int | None:
        """The node index of a front frame, or None if it is not a keyframe."""
        i = int(np.searchsorted(self.keyframes, front_frame))
        return i if i < self.keyframes.size and int(self.keyframes[i]) == front_frame else None

    def T_map_odom_at(self, t_s: float) -> NDArrayF64:
        """(4, 4) map <- odom as rtabmap publishes it at time `t_s`: the correction of the last node processed."""
        n = int(np.searchsorted(self.keyframe_t + PROCESSING_DELAY_S, t_s, side="right"))
        return self.T_map_odom_key[n - 1] if n else np.eye(4)


def _keyframe_move(rig: RigProfile) -> tuple[float, float]:
    """(metres, radians) of motion rtabmap needs before it adds a node, from the rig's rtabmap parameters."""
    params = rig.rtabmap_parameters
    try:
        return (
            float(params.get("RGBD/LinearUpdate", DEFAULT_KEYFRAME_MOVE[0])),
            float(params.get("RGBD/AngularUpdate", DEFAULT_KEYFRAME_MOVE[1])),
        )
    except ValueError:  # rtabmap falls back to its defaults on a parameter it cannot parse
        return DEFAULT_KEYFRAME_MOVE


def _select_keyframes(T_odom_base: NDArrayF64, step: int, move: tuple[float, float]) -> NDArrayInt:
    """Every `step`-th frame that moved at least `move` (m, rad) from the last node, by odometry."""
    keep, last = [], None
    for k in range(0, T_odom_base.shape[0], step):
        T = T_odom_base[k]
        if last is not None:
            rel = invert(last) @ T
            if np.linalg.norm(rel[:2, 3]) < move[0] and abs(yaw_of(rel)) < move[1]:
                continue
        keep.append(k)
        last = T
    return np.array(keep, dtype=np.int64)


def simulate_slam(robot: RobotTrack, schedule: Schedule, rig: RigProfile, seed: tuple[int, ...]) -> SlamRun:
    """Run the localisation model along the robot's true track.

    Args:
        robot: the truth robot track (`T_map_base` on the floor plane).
        schedule: the recording's sample times.
        rig: keyframe rate and rtabmap parameters.
        seed: the recording's seed; each error has its own stream of it.

    Returns:
        Odometry, keyframes and optimised poses.
    """
    odom = simulate_odometry(
        schedule.odom_t,
        interpolate_poses(schedule.odom_t, robot.t, robot.T_map_base),
        np.random.default_rng([*seed, 0x0D0]),
        UKF_DRIFT,
    )
    front_t = schedule.front_t
    visual = simulate_odometry(
        front_t,
        interpolate_poses(front_t, robot.t, robot.T_map_base),
        np.random.default_rng([*seed, 0x0D1]),
        VISUAL_DRIFT,
    )
    T_odom_base_front = interpolate_poses(front_t, odom.t, odom.T_odom_base)
    step = max(1, round(rig.front.rate_hz / rig.keyframe_rate_hz))
    keyframes = _select_keyframes(T_odom_base_front, step, _keyframe_move(rig))
    key_t = front_t[keyframes]
    truth = interpolate_poses(key_t, robot.t, robot.T_map_base)
    rng = np.random.default_rng([*seed, 0x0B7])
    n = key_t.size
    err = np.stack([smooth_noise(n, 1.0, 3.0, rng) for _ in range(3)], axis=1) if n else np.zeros((0, 3))
    err *= [OPT_SD_M, OPT_SD_M, OPT_SD_RAD]
    T_map_base_key = planar_pose(truth[:, 0, 3] + err[:, 0], truth[:, 1, 3] + err[:, 1], yaw_of(truth) + err[:, 2])
    return SlamRun(
        odom=odom,
        visual_odom=visual,
        T_odom_base_front=T_odom_base_front,
        keyframes=keyframes,
        keyframe_t=key_t,
        T_map_base_key=T_map_base_key,
    )


def loop_closures(slam: SlamRun) -> list[tuple[int, int]]:
    """Loop closures rtabmap finds: (new, old) node indices, the old one the nearest node seen at least
    `LOOP_MIN_GAP_S` earlier within `LOOP_MAX_M` and `LOOP_MAX_TURN_RAD` of the new one's optimised pose."""
    opt, key_t = slam.T_map_base_key, slam.keyframe_t
    out = []
    for b in range(key_t.size):
        old = np.flatnonzero(key_t < key_t[b] - LOOP_MIN_GAP_S)
        if old.size == 0:
            continue
        dist = np.linalg.norm(opt[old, :2, 3] - opt[b, :2, 3], axis=1)
        turn = np.abs(wrap_angle(yaw_of(opt[old]) - yaw_of(opt[b])))
        near = (dist < LOOP_MAX_M) & (turn < LOOP_MAX_TURN_RAD)
        if near.any():
            out.append((b, int(old[near][np.argmin(dist[near])])))
    return out
