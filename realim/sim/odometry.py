"""Drifting odometry of the Sim-IM robot: the UKF's /odometry/filtered and rtabmap's visual odometry.

The robot's true planar motion is cut into per-frame increments in its own frame; each increment's length is
scaled by (1 + scale error) and its turn gets a yaw-rate bias plus slowly varying noise, and the increments
are integrated again from the start pose. The odometry frame is the map frame at the start, so the error
grows with the distance driven, smoothly, as wheel/visual odometry drifts.
"""

from dataclasses import dataclass

import numpy as np

from realim.geometry import planar_pose, yaw_of
from realim.sim.params import check_finite_nonnegative
from realim.sim.walker import smooth_noise
from realim.typing import NDArrayF64, NDArrayFloat

__all__ = ["UKF_DRIFT", "VISUAL_DRIFT", "Odometry", "OdometryDrift", "simulate_odometry"]


@dataclass(frozen=True)
class OdometryDrift:
    """Odometry error model.

    Attributes:
        scale_sd: spread of the constant scale error of distances (0.01 = 1 %).
        yaw_bias_sd_rad_s: spread of the constant yaw-rate bias.
        yaw_noise_rad_s: amplitude of the slowly varying yaw-rate error.
        noise_time_s: correlation time of that error.
        jitter_m: white position noise on each published pose (the filter's residual jitter).
    """

    scale_sd: float = 0.01
    yaw_bias_sd_rad_s: float = 0.002
    yaw_noise_rad_s: float = 0.003
    noise_time_s: float = 5.0
    jitter_m: float = 0.001

    def __post_init__(self) -> None:
        check_finite_nonnegative(self)


UKF_DRIFT = OdometryDrift()
VISUAL_DRIFT = OdometryDrift(scale_sd=0.02, yaw_bias_sd_rad_s=0.004, yaw_noise_rad_s=0.006, jitter_m=0.003)


@dataclass(frozen=True)
class Odometry:
    """Odometry poses and twists.

    Attributes:
        t: (N,) stamps, seconds.
        T_odom_base: (N, 4, 4) base pose in the odometry frame.
        twist: (N, 3) forward speed (m/s), lateral speed (m/s) and yaw rate (rad/s) in base.
    """

    t: NDArrayF64
    T_odom_base: NDArrayF64
    twist: NDArrayF64


def simulate_odometry(
    t: NDArrayFloat, T_map_base: NDArrayFloat, rng: np.random.Generator, drift: OdometryDrift = UKF_DRIFT
) -> Odometry:
    """Drifting odometry along a planar trajectory.

    Args:
        t: (N,) uniformly spaced stamps, seconds.
        T_map_base: (N, 4, 4) true base poses on the floor plane.
        rng: randomness of the errors.
        drift: the error model.

    Returns:
        Odometry at `t`, starting at the true first pose.
    """
    t_s = np.asarray(t, dtype=np.float64)
    n = t_s.size
    dt = float(np.median(np.diff(t_s))) if n > 1 else 1.0
    yaw = np.unwrap(yaw_of(T_map_base))
    xy = T_map_base[:, :2, 3]
    step = np.diff(xy, axis=0)
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    fwd, left = c * step[:, 0] + s * step[:, 1], -s * step[:, 0] + c * step[:, 1]
    scale = 1.0 + rng.normal(0.0, drift.scale_sd)
    wander = smooth_noise(n - 1, dt, drift.noise_time_s, rng) if n > 1 else np.zeros(0)
    yaw_err = (rng.normal(0.0, drift.yaw_bias_sd_rad_s) + drift.yaw_noise_rad_s * wander) * dt
    odom_yaw = yaw[0] + np.concatenate([[0.0], np.cumsum(np.diff(yaw) + yaw_err)])
    co, so = np.cos(odom_yaw[:-1]), np.sin(odom_yaw[:-1])
    move = scale * np.column_stack([co * fwd - so * left, so * fwd + co * left])
    odom_xy = xy[0] + np.concatenate([np.zeros((1, 2)), np.cumsum(move, axis=0)])
    odom_xy += rng.normal(0.0, drift.jitter_m, odom_xy.shape)
    inc = np.concatenate([np.column_stack([fwd, left]), np.zeros((1, 2))]) * scale / dt
    rate = np.gradient(odom_yaw, t_s) if n > 1 else np.zeros(n)
    return Odometry(
        t=t_s, T_odom_base=planar_pose(odom_xy[:, 0], odom_xy[:, 1], odom_yaw), twist=np.column_stack([inc, rate])
    )
