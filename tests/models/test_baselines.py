import ast
from pathlib import Path

import numpy as np
import pytest

from realim.benchmark.protocol import load_protocol
from realim.errors import ProtocolError
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT
from realim.models.baselines import (
    KalmanParams,
    constant_velocity,
    kalman,
    predict_baseline,
    tune_kalman,
    zero_velocity,
)
from realim.typing import NDArrayF64, NDArrayFloat

V1 = load_protocol("realim-v1")


def straight_windows(n: int, speed: float, noise_m: float, seed: int = 0) -> tuple[NDArrayF64, NDArrayF64]:
    """Windows of a person walking straight at constant speed (5 Hz), with measurement noise on the history."""
    rng = np.random.default_rng(seed)
    t = np.arange(30) * 0.2
    yaw = rng.uniform(-np.pi, np.pi, n)
    root = np.zeros((n, 30, 3))
    root[..., 0] = np.cos(yaw)[:, None] * speed * t
    root[..., 1] = np.sin(yaw)[:, None] * speed * t
    root[..., 2] = 0.9
    pose = rng.normal(scale=0.3, size=(n, 1, 18, 3))
    pose[:, :, ROOT] = 0.0
    joints = root[:, :, None, :] + pose
    history = joints[:, :15].copy()
    history += rng.normal(scale=noise_m, size=(n, 15, 1, 3))  # the whole skeleton jitters together
    return history, joints[:, 15:]


def test_zero_and_constant_velocity_are_exact_where_they_should_be() -> None:
    history, future = straight_windows(5, 1.3, 0.0)
    cv = constant_velocity(history, 15)
    assert np.allclose(cv[..., ROOT, :], future[..., ROOT, :], atol=1e-5)
    assert np.allclose(cv - cv[..., ROOT : ROOT + 1, :], future - future[..., ROOT : ROOT + 1, :], atol=1e-5)
    standing, still = straight_windows(5, 0.0, 0.0)
    assert np.allclose(zero_velocity(standing, 15), still, atol=1e-6)


def test_kalman_filters_noise_that_constant_velocity_amplifies() -> None:
    history, future = straight_windows(400, 1.2, 0.03, seed=1)
    params = tune_kalman(history, future, 5.0)

    def err(pred: NDArrayFloat) -> float:
        return float(np.linalg.norm(pred[..., ROOT, :2] - future[..., ROOT, :2], axis=-1).mean())

    assert err(kalman(history, 15, 5.0, params)) < 0.5 * err(constant_velocity(history, 15))
    noiseless_h, noiseless_f = straight_windows(50, 1.2, 0.0)
    assert np.allclose(kalman(noiseless_h, 15, 5.0, KalmanParams(0.1, 0.005))[..., ROOT, :2],
                       noiseless_f[..., ROOT, :2], atol=0.05)  # fmt: skip


def test_predict_baseline_writes_every_window_with_metadata(sim_dataset: Path) -> None:
    ds = open_dataset(sim_dataset)
    pred = predict_baseline("kalman", ds, "default", "test", V1)
    assert pred.joints.dtype == np.float32 and pred.joints.shape[1:] == (15, 18, 3)
    assert pred.metadata["method"] == "kalman" and "tuned on train" in pred.metadata["description"]
    assert pred.metadata["protocol"] == "realim-v1" and pred.metadata["oracle"] is False
    assert predict_baseline("oracle", ds, "default", "test", V1).metadata["oracle"] is True
    with pytest.raises(ProtocolError, match="unknown baseline 'magic'"):
        predict_baseline("magic", ds, "default", "test", V1)


def test_no_torch_import_outside_models() -> None:
    """Only realim/models (and what trains or serves models) may import torch; convert, score, view must not."""
    root = Path(__file__).resolve().parents[2]
    offenders = []
    for path in [*root.glob("realim/**/*.py"), *root.glob("converters/**/*.py"), *root.glob("leaderboard/**/*.py")]:
        if "models" in path.relative_to(root).parts:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            if any(n == "torch" or n.startswith("torch.") for n in names):
                offenders.append(str(path.relative_to(root)))
    assert offenders == []
