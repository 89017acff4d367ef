"""When each sensor of the rig samples during a recording: frame, IMU, odometry, tf and map times.

Times are true times, seconds since epoch, on the grid of each sensor's rate from the recording's start. The rear
camera stamps its frames with its own clock (an offset and a drift, when asked for); every other sensor's stamps
are true times.
"""

import math
from dataclasses import dataclass
from enum import IntEnum, unique
from typing import Final

import numpy as np

from realim.raw.rig import RigProfile
from realim.typing import NDArrayF64, NDArrayInt

__all__ = ["GRID_MAP_EVERY_S", "CameraId", "Schedule", "frame_times", "keypoint_stride", "make_schedule"]

GRID_MAP_EVERY_S: Final = 5.0  # rtabmap publishes its grid map this often


@unique
class CameraId(IntEnum):
    """The rig's two cameras, as indices into per-camera pairs."""

    REAR = 0
    FRONT = 1


@dataclass(frozen=True, eq=False)
class Schedule:
    """The sample times of one recording.

    Attributes:
        t0: start, seconds since epoch (the truth's first stamp).
        camera_t: (rear, front) frame times, (F_rear,) and (F_front,) seconds: index with `CameraId`.
        rear_stamp: (F_rear,) the rear camera's clock at its frames (the stamps its messages carry), seconds.
        keypoint_frames: (P,) indices of the rear frames the keypoint detector runs on.
        imu_t: (I,) IMU sample times (empty without an IMU), seconds.
        odom_t: (O,) /odometry/filtered times, seconds.
        tf_map_t: (M,) times rtabmap publishes map -> odom, seconds.
        grid_t: (G,) times rtabmap publishes its grid map (before its processing delay), seconds.
    """

    t0: float
    camera_t: tuple[NDArrayF64, NDArrayF64]
    rear_stamp: NDArrayF64
    keypoint_frames: NDArrayInt
    imu_t: NDArrayF64
    odom_t: NDArrayF64
    tf_map_t: NDArrayF64
    grid_t: NDArrayF64

    @property
    def front_t(self) -> NDArrayF64:
        """(F_front,) front frame times, seconds."""
        return self.camera_t[CameraId.FRONT]

    @property
    def rear_t(self) -> NDArrayF64:
        """(F_rear,) rear frame times, seconds."""
        return self.camera_t[CameraId.REAR]


def frame_times(t0: float, t1: float, rate_hz: float) -> NDArrayF64:
    """(N,) times t0, t0 + 1/rate, ... up to t1 (included when on the grid), seconds."""
    return t0 + np.arange(math.floor((t1 - t0) * rate_hz + 1e-9) + 1) / rate_hz


def keypoint_stride(rig: RigProfile) -> int:
    """The detector runs on every n-th rear frame (rear rate over keypoint rate, at least 1)."""
    return max(1, round(rig.rear.rate_hz / rig.keypoints.rate_hz))


def make_schedule(
    t_s: NDArrayF64, rig: RigProfile, *, clock_offset_ms: float = 0.0, clock_drift_ppm: float = 0.0
) -> Schedule:
    """The rig's sample times over a truth track.

    Args:
        t_s: (N,) the truth's stamps, seconds since epoch; the recording spans the first to the last.
        rig: rates of the cameras, IMU, odometry, keypoints and tf.
        clock_offset_ms: the rear camera's clock ahead of true time at the start, ms.
        clock_drift_ppm: the rear camera's clock running fast by this much, parts per million.

    Returns:
        The schedule.
    """
    t0, t1 = float(t_s[0]), float(t_s[-1])
    rear_t, front_t = frame_times(t0, t1, rig.rear.rate_hz), frame_times(t0, t1, rig.front.rate_hz)
    offset, drift = clock_offset_ms * 1e-3, clock_drift_ppm * 1e-6
    return Schedule(
        t0=t0,
        camera_t=(rear_t, front_t),
        rear_stamp=rear_t + offset + drift * (rear_t - t0),
        keypoint_frames=np.arange(0, rear_t.size, keypoint_stride(rig)),
        imu_t=frame_times(t0, t1, rig.front.imu_rate_hz) if rig.front.imu_topic else np.zeros(0),
        odom_t=frame_times(t0, t1, rig.odometry.rate_hz),
        tf_map_t=frame_times(t0, t1, rig.tf_rate_hz),
        grid_t=frame_times(t0 + GRID_MAP_EVERY_S, t1, 1.0 / GRID_MAP_EVERY_S),
    )
