import numpy as np
import pytest

from realim.benchmark.metrics import bootstrap_ci, collides, horizon_errors, path_errors, pose_errors
from realim.benchmark.protocol import Horizon
from realim.format.maps import FREE, OCCUPIED, OccupancyGrid
from realim.typing import NDArrayF64, NDArrayFloat


def skeletons(rng: np.random.Generator, w: int, f: int) -> NDArrayF64:
    return rng.normal(size=(w, f, 18, 3))


def loop_pose_error(pred: NDArrayFloat, gt: NDArrayFloat) -> NDArrayF64:
    out = np.zeros(pred.shape[:2])
    for i in range(pred.shape[0]):
        for t in range(pred.shape[1]):
            errs = [np.linalg.norm((pred[i, t, j] - pred[i, t, 17]) - (gt[i, t, j] - gt[i, t, 17])) for j in range(17)]
            out[i, t] = sum(errs) / 17
    return out


def test_hand_computed_path_and_pose() -> None:
    gt = np.zeros((1, 2, 18, 3))
    pred = np.zeros((1, 2, 18, 3))
    pred[0, 0, :, 0] = 0.3  # whole skeleton shifted 0.3 m in x: path error 0.3, pose error 0
    pred[0, 1, :, 1] = 0.4
    pred[0, 1, :, 2] = 5.0  # height ignored by the 2D path error
    pred[0, 1, 0, 0] = 0.17  # nose moved 0.17 m relative to the root: pose error 0.17 / 17
    assert np.allclose(path_errors(pred, gt), [[0.3, 0.4]])
    assert np.allclose(path_errors(pred, gt, dims=3), [[0.3, np.hypot(0.4, 5.0)]])
    assert np.allclose(pose_errors(pred, gt), [[0.0, 0.01]])


def test_pose_error_matches_a_plain_loop() -> None:
    rng = np.random.default_rng(1)
    pred, gt = skeletons(rng, 6, 4), skeletons(rng, 6, 4)
    assert np.allclose(pose_errors(pred, gt), loop_pose_error(pred, gt))


def test_pose_error_skips_missing_joints_and_is_nan_without_limbs() -> None:
    rng = np.random.default_rng(2)
    pred, gt = skeletons(rng, 2, 3), skeletons(rng, 2, 3)
    gt[0, :, 5] = np.nan
    full = pose_errors(pred, gt)
    p = pred[0] - pred[0, :, 17:18]
    g = gt[0] - gt[0, :, 17:18]
    keep = [j for j in range(17) if j != 5]
    assert np.allclose(full[0], np.linalg.norm(p[:, keep] - g[:, keep], axis=-1).mean(-1))
    gt[1, :, :17] = np.nan
    assert np.isnan(pose_errors(pred, gt)[1]).all()


def test_horizon_means_follow_the_frames() -> None:
    err = np.arange(30, dtype=float).reshape(2, 15)
    h = horizon_errors(err, (Horizon("0.5s", (1, 2)), Horizon("3.0s", (14,)), Horizon("mean2s", tuple(range(10)))))
    assert np.allclose(h, [[1.5, 14.0, 4.5], [16.5, 29.0, 19.5]])


def test_collision_of_a_path_through_a_wall() -> None:
    data = np.full((20, 40), FREE, dtype=np.int8)
    data[:, 20] = OCCUPIED  # a wall at x in [2.0, 2.1)
    grid = OccupancyGrid(data=data, resolution_m=0.1, origin_xy_m=(0.0, 0.0))
    start = np.array([[1.0, 1.0], [1.0, 1.0]])
    through = np.stack([np.linspace(1.3, 3.0, 5), np.full(5, 1.0)], -1)  # jumps over the wall between frames
    along = np.stack([np.linspace(1.1, 1.9, 5), np.full(5, 1.0)], -1)
    assert collides(grid, start, np.stack([through, along])).tolist() == [True, False]


def test_bootstrap_interval_brackets_the_mean_and_shrinks_with_data() -> None:
    rng = np.random.default_rng(3)
    small, large = rng.normal(1.0, 1.0, (100, 1)), rng.normal(1.0, 1.0, (10000, 1))
    ci_small, ci_large = bootstrap_ci(small, rounds=500), bootstrap_ci(large, rounds=500)
    assert ci_small[0, 0] < small.mean() < ci_small[0, 1]
    assert ci_large[0, 1] - ci_large[0, 0] < 0.2 * (ci_small[0, 1] - ci_small[0, 0])
    assert ci_large[0, 1] - ci_large[0, 0] == pytest.approx(2 * 1.96 / 100, rel=0.2)
    assert np.array_equal(bootstrap_ci(small, rounds=200, seed=7), bootstrap_ci(small, rounds=200, seed=7))
