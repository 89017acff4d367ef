import numpy as np
import pytest

from realim.geometry import planar_pose, se3
from realim.sim.imu import GRAVITY_MPS2, ImuNoise, simulate_imu
from realim.sim.odometry import OdometryDrift, simulate_odometry

NO_IMU_NOISE = ImuNoise(0.0, 0.0, 0.0, 0.0)
R_IMU = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical: z forward, x right, y down


def test_imu_of_a_robot_turning_on_the_spot() -> None:
    t = np.arange(0, 10, 1 / 30)
    T = planar_pose(np.zeros_like(t), np.zeros_like(t), 0.5 * t)
    T_base_imu = se3(R_IMU, np.array([0.2, 0.0, 1.0]))
    imu = simulate_imu(np.arange(1, 9, 1 / 200), t, T, T_base_imu, np.random.default_rng(0), NO_IMU_NOISE)
    assert np.allclose(imu.gyro_rad_s, R_IMU.T @ [0.0, 0.0, 0.5], atol=1e-6)
    # a level IMU at rest feels the floor pushing up: +g along base z, i.e. -y in an optical frame
    assert np.allclose(imu.accel_mps2, R_IMU.T @ [0.0, 0.0, GRAVITY_MPS2], atol=1e-6)


def test_imu_feels_forward_acceleration() -> None:
    t = np.arange(0, 10, 1 / 30)
    T = planar_pose(0.25 * t**2, np.zeros_like(t), np.zeros_like(t))  # 0.5 m/s^2 along base x
    T_base_imu = se3(np.eye(3), np.array([0.0, 0.0, 1.0]))
    imu = simulate_imu(np.arange(1, 9, 1 / 200), t, T, T_base_imu, np.random.default_rng(0), NO_IMU_NOISE)
    assert np.allclose(imu.accel_mps2, [0.5, 0.0, GRAVITY_MPS2], atol=1e-6)


def test_odometry_without_drift_is_the_truth_and_with_drift_drifts() -> None:
    t = np.arange(0, 60, 1 / 30)
    T = planar_pose(np.cos(t / 10) * 5, np.sin(t / 10) * 5, t / 10 + np.pi / 2)
    exact = simulate_odometry(t, T, np.random.default_rng(0), OdometryDrift(0.0, 0.0, 0.0, 5.0, 0.0))
    assert np.allclose(exact.T_odom_base, T, atol=1e-9)
    assert np.allclose(exact.twist[10:-10, 0] * 1.0, 0.5, atol=1e-3) and np.allclose(exact.twist[10:-10, 2], 0.1)
    drifted = simulate_odometry(t, T, np.random.default_rng(0))
    err = np.linalg.norm(drifted.T_odom_base[:, :2, 3] - T[:, :2, 3], axis=1)
    assert err[0] < 0.01 and err[-1] > err[len(t) // 10] and err[-1] < 0.05 * 30.0  # a few % of 30 m driven
    assert drifted.twist.shape == (t.size, 3)


def test_drift_parameters_are_checked() -> None:
    from realim.errors import SimError

    with pytest.raises(SimError, match="must be finite and >= 0"):
        OdometryDrift(scale_sd=-0.1)
