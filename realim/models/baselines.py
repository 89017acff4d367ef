"""Numpy baselines: zero velocity, constant velocity, a constant-velocity Kalman filter on the root, the oracle.

Each maps history joints (W, H, 18, 3) in `map` to forecasts (W, F, 18, 3) in `map`, metres. The path
baselines carry the last observed pose (relative to its root) along the forecast root path.
"""

from dataclasses import dataclass
from enum import StrEnum, unique

import numpy as np

from realim.benchmark.prediction import Prediction, make_metadata
from realim.benchmark.protocol import Protocol
from realim.benchmark.windows import split_index
from realim.errors import ProtocolError
from realim.format.dataset import DatasetReader
from realim.format.skeleton import NUM_JOINTS, ROOT
from realim.typing import NDArrayF32, NDArrayF64, NDArrayFloat

__all__ = [
    "Baseline",
    "KalmanParams",
    "carry_pose",
    "constant_velocity",
    "kalman",
    "predict_baseline",
    "tune_kalman",
    "zero_velocity",
]


@unique
class Baseline(StrEnum):
    """The baselines `realim predict --method` offers."""

    ZERO = "zero"
    CV = "cv"
    KALMAN = "kalman"
    ORACLE = "oracle"


def carry_pose(history: NDArrayFloat, root_path: NDArrayFloat) -> NDArrayF32:
    """The last observed pose translated along a root path.

    Args:
        history: (W, H, 18, 3) history joints, metres.
        root_path: (W, F, 3) forecast roots, metres.

    Returns:
        (W, F, 18, 3) forecasts.
    """
    last = history[:, -1].astype(np.float64)
    rel = last - last[:, ROOT : ROOT + 1]
    return (rel[:, None] + root_path[:, :, None, :]).astype(np.float32)


def zero_velocity(history: NDArrayFloat, future: int) -> NDArrayF32:
    """The last observed pose, held still."""
    root = history[:, -1, ROOT].astype(np.float64)
    return carry_pose(history, np.repeat(root[:, None], future, axis=1))


def constant_velocity(history: NDArrayFloat, future: int, *, velocity_frames: int = 2) -> NDArrayF32:
    """The root moving on at its last planar velocity (averaged over `velocity_frames` steps), height kept."""
    root = history[:, :, ROOT].astype(np.float64)
    step = (root[:, -1] - root[:, -1 - velocity_frames]) / velocity_frames
    step[:, 2] = 0.0
    ahead = np.arange(1, future + 1, dtype=np.float64)
    return carry_pose(history, root[:, -1, None] + ahead[None, :, None] * step[:, None])


@dataclass(frozen=True)
class KalmanParams:
    """Noise of the constant-velocity Kalman filter on the planar root.

    Attributes:
        accel_std_m_s2: white-acceleration process noise, m/s^2.
        meas_std_m: measurement noise of the observed root, m.
    """

    accel_std_m_s2: float = 1.0
    meas_std_m: float = 0.05


def _cv_model(dt: float, p: KalmanParams) -> tuple[NDArrayF64, NDArrayF64, NDArrayF64, NDArrayF64]:
    """Transition F, process noise Q, measurement H, R of the state (x, y, vx, vy)."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    g = np.array([[0.5 * dt * dt, 0.0], [0.0, 0.5 * dt * dt], [dt, 0.0], [0.0, dt]])
    Q = g @ g.T * p.accel_std_m_s2**2
    H = np.eye(2, 4)
    R = np.eye(2) * p.meas_std_m**2
    return F, Q, H, R


def kalman(history: NDArrayFloat, future: int, rate_hz: float, params: KalmanParams) -> NDArrayF32:
    """Filter the history's planar root with a constant-velocity Kalman filter, then extrapolate its mean.

    Every window sees the same measurement times, so the covariance and gains are shared and only the means
    are per window.
    """
    F, Q, H, R = _cv_model(1.0 / rate_hz, params)
    root = history[:, :, ROOT].astype(np.float64)
    z = root[:, :, :2]
    x = np.concatenate([z[:, 0], np.zeros_like(z[:, 0])], axis=-1)
    P = np.diag([params.meas_std_m**2] * 2 + [1.0] * 2)  # speed unknown at the start: about 1 m/s
    for k in range(1, z.shape[1]):
        x = x @ F.T
        P = F @ P @ F.T + Q
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        x = x + (z[:, k] - x @ H.T) @ K.T
        P = (np.eye(4) - K @ H) @ P
    path = np.empty((root.shape[0], future, 3))
    for k in range(future):
        x = x @ F.T
        path[:, k, :2] = x[:, :2]
    path[:, :, 2] = root[:, -1, None, 2]
    return carry_pose(history, path)


def tune_kalman(history: NDArrayFloat, future_gt: NDArrayFloat, rate_hz: float) -> KalmanParams:
    """Noise levels minimising the mean planar root error on training windows (grid search, log-spaced).

    Args:
        history: (W, H, 18, 3) training histories, metres.
        future_gt: (W, F, 18, 3) their true futures, metres.
        rate_hz: protocol rate.
    """
    best, best_err = KalmanParams(), np.inf
    for accel in (0.1, 0.25, 0.5, 1.0, 2.0, 4.0):
        for meas in (0.005, 0.01, 0.02, 0.05, 0.1, 0.2):
            p = KalmanParams(accel_std_m_s2=accel, meas_std_m=meas)
            pred = kalman(history, future_gt.shape[1], rate_hz, p)
            err = float(np.linalg.norm(pred[..., ROOT, :2] - future_gt[..., ROOT, :2], axis=-1).mean())
            if err < best_err:
                best, best_err = p, err
    return best


def predict_baseline(method: str, dataset: DatasetReader, split: str, set_name: str, protocol: Protocol) -> Prediction:
    """Run a baseline on every window of a set (the Kalman filter is tuned on the split's train set first).

    Raises:
        ProtocolError: unknown method, or the split lacks the sets needed.
    """
    try:
        baseline = Baseline(method)
    except ValueError as err:
        msg = f"unknown baseline '{method}' (choose from {', '.join(b.value for b in Baseline)})"
        raise ProtocolError(msg) from err
    index = split_index(dataset, split, set_name, protocol)
    windows, _ = index.joints()
    history, future = windows[:, : protocol.history], windows[:, protocol.history :]
    description = ""
    if baseline is Baseline.ZERO:
        joints = zero_velocity(history, protocol.future)
    elif baseline is Baseline.CV:
        joints = constant_velocity(history, protocol.future)
    elif baseline is Baseline.KALMAN:
        train, _ = split_index(dataset, split, "train", protocol).joints()
        params = tune_kalman(train[:, : protocol.history], train[:, protocol.history :], protocol.rate_hz)
        joints = kalman(history, protocol.future, protocol.rate_hz, params)
        description = f"tuned on train: accel_std {params.accel_std_m_s2} m/s^2, meas_std {params.meas_std_m} m"
    else:
        joints = future.copy()
        description = "ground-truth futures (oracle): for pipeline checks only; the benchmark refuses it"
    limbs = np.delete(np.isfinite(joints), ROOT, axis=2)
    if not limbs.all():
        # partial skeletons (a track's heading kept as hips, GTA-IM without the face): a prediction file forecasts
        # every limb or none, so forecast the root alone (path-only)
        joints[:, :, np.arange(NUM_JOINTS) != ROOT] = np.nan
    meta = make_metadata(
        protocol=protocol,
        split=split,
        set_name=set_name,
        dataset={"name": dataset.name, "version": str(dataset.manifest.get("version", ""))},
        method=baseline.value,
        oracle=baseline is Baseline.ORACLE,
        description=description,
    )
    return Prediction(window_ids=index.window_ids(), joints=joints, samples=None, prob=None, metadata=meta)
