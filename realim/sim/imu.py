"""The front RealSense's IMU as realsense-ros publishes it (united gyro + accel): no orientation, noisy rates.

Angular velocity and specific force come from the robot's true motion (cubic splines through the truth
poses) expressed in the IMU's optical frame, plus white noise and a constant bias. The orientation is unset:
a zero quaternion and orientation_covariance[0] = -1, as the driver writes it.
"""

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from realim.sim.params import check_finite_nonnegative
from realim.typing import NDArrayF64, NDArrayFloat

__all__ = ["GRAVITY_MPS2", "ImuNoise", "ImuSamples", "simulate_imu"]

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class ImuNoise:
    """IMU errors (typical of the BMI055 in D435i/D455).

    Attributes:
        gyro_sd_rad_s: white noise of each rate axis.
        accel_sd_mps2: white noise of each acceleration axis.
        gyro_bias_sd_rad_s: spread of the constant gyro bias per axis.
        accel_bias_sd_mps2: spread of the constant accelerometer bias per axis.
    """

    gyro_sd_rad_s: float = 0.003
    accel_sd_mps2: float = 0.03
    gyro_bias_sd_rad_s: float = 0.002
    accel_bias_sd_mps2: float = 0.05

    def __post_init__(self) -> None:
        check_finite_nonnegative(self)


@dataclass(frozen=True)
class ImuSamples:
    """IMU readings.

    Attributes:
        t: (K,) sample times, seconds (the camera clock).
        gyro_rad_s: (K, 3) angular velocity in the IMU frame.
        accel_mps2: (K, 3) specific force (acceleration minus gravity) in the IMU frame.
    """

    t: NDArrayF64
    gyro_rad_s: NDArrayF64
    accel_mps2: NDArrayF64


def simulate_imu(
    t_imu: NDArrayFloat,
    t_truth: NDArrayFloat,
    T_map_base: NDArrayFloat,
    T_base_imu: NDArrayFloat,
    rng: np.random.Generator,
    noise: ImuNoise = ImuNoise(),
) -> ImuSamples:
    """IMU readings along a planar robot trajectory.

    Args:
        t_imu: (K,) sample times inside the truth span, seconds.
        t_truth: (M,) truth times, seconds.
        T_map_base: (M, 4, 4) truth base poses (on the floor plane).
        T_base_imu: (4, 4) IMU frame in base.
        rng: randomness of noise and biases.
        noise: the error model.

    Returns:
        The readings at `t_imu`.
    """
    t_s = np.asarray(t_imu, dtype=np.float64)
    yaw = np.unwrap(np.arctan2(T_map_base[:, 1, 0], T_map_base[:, 0, 0]))
    xy = CubicSpline(t_truth, T_map_base[:, :2, 3], axis=0)
    heading = CubicSpline(t_truth, yaw)
    acc_xy = xy(t_s, 2)
    yaw_i, rate = heading(t_s), heading(t_s, 1)
    c, s = np.cos(yaw_i), np.sin(yaw_i)
    # Specific force in base: rotate the map-frame acceleration into base and add the reaction to gravity.
    f_base = np.column_stack(
        [c * acc_xy[:, 0] + s * acc_xy[:, 1], -s * acc_xy[:, 0] + c * acc_xy[:, 1], np.full(t_s.size, GRAVITY_MPS2)]
    )
    w_base = np.column_stack([np.zeros(t_s.size), np.zeros(t_s.size), rate])
    R_imu_base = np.asarray(T_base_imu)[:3, :3].T
    k = t_s.size
    gyro = np.einsum("ij,kj->ki", R_imu_base, w_base) + rng.normal(0, noise.gyro_bias_sd_rad_s, 3)
    accel = np.einsum("ij,kj->ki", R_imu_base, f_base) + rng.normal(0, noise.accel_bias_sd_mps2, 3)
    gyro += rng.normal(0, noise.gyro_sd_rad_s, (k, 3))
    accel += rng.normal(0, noise.accel_sd_mps2, (k, 3))
    return ImuSamples(t=t_s, gyro_rad_s=gyro, accel_mps2=accel)
