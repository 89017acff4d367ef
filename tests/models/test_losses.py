import math

import pytest
import torch

from realim.models.config import LossWeights
from realim.models.losses import (
    collision_loss,
    final_position_loss,
    heatmap_loss,
    pose_loss,
    trajectory_loss,
    weighted_sum,
)


def test_trajectory_and_final_losses_are_mses_of_the_path() -> None:
    true = torch.zeros(2, 5, 2)
    pred = true.clone()
    assert float(trajectory_loss(pred, true)) == 0.0
    pred[..., 0] += 0.3  # 0.3 m off in x everywhere: MSE over (x, y) = 0.09 / 2
    assert float(trajectory_loss(pred, true)) == pytest.approx(0.045)
    only_early = true.clone()
    only_early[:, :-1] = 5.0
    assert float(final_position_loss(only_early, true)) == 0.0  # only the last frame counts
    last = true.clone()
    last[:, -1] = torch.tensor([0.6, 0.8])
    assert float(final_position_loss(last, true)) == pytest.approx((0.36 + 0.64) / 2)


def test_distance_losses_are_the_mean_euclidean_error_and_differentiable_at_a_hit() -> None:
    true = torch.zeros(1, 4, 2)
    pred = true.clone()
    pred[0, 1] = torch.tensor([0.3, 0.4])  # 0.5 m off in one frame of four, 2 m in the last
    pred[0, 3] = torch.tensor([2.0, 0.0])
    assert float(trajectory_loss(pred, true, distance=True)) == pytest.approx((0.5 + 2.0) / 4)
    assert float(final_position_loss(pred, true, distance=True)) == pytest.approx(2.0)
    # the MSE weights the far frame 16 x the near one (its error squared), the distance 4 x
    assert float(trajectory_loss(pred, true)) == pytest.approx((0.25 + 4.0) / 8)
    hit = true.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(trajectory_loss(hit, true, distance=True), hit)
    assert bool(torch.isfinite(grad).all())


def test_heatmap_loss_is_scaled_bce_and_prefers_the_true_cell() -> None:
    labels = torch.zeros(1, 2, 4, 4)
    labels[0, 0, 1, 2] = labels[0, 1, 3, 3] = 1.0
    half = torch.full_like(labels, 0.5)
    assert float(heatmap_loss(half, labels, bce_scale=40.0)) == pytest.approx(40.0 * math.log(2.0), rel=1e-5)
    assert float(heatmap_loss(half, labels, bce_scale=1.0)) == pytest.approx(math.log(2.0), rel=1e-5)
    good = labels * 0.9 + 0.05
    shifted = torch.roll(labels, 1, dims=-1) * 0.9 + 0.05
    assert float(heatmap_loss(good, labels)) < float(heatmap_loss(shifted, labels))


def test_collision_loss_charges_mass_on_occupied_and_unknown_cells_only() -> None:
    local_map = torch.zeros(1, 4, 4)
    local_map[0, 0, :] = 3.0  # a wall, counted voxels
    local_map[0, 3, :] = -1.0  # unknown
    maps = torch.zeros(1, 2, 4, 4)
    maps[0, :, 1, 1] = 1.0  # on free floor
    assert float(collision_loss(maps, local_map)) == 0.0
    maps[0, 0, 0, 0] = 1.0  # frame 0 also puts mass into the wall
    maps[0, 1, 3, 2] = 0.5  # frame 1 half on an unknown cell
    assert float(collision_loss(maps, local_map)) == pytest.approx((3.0 + 0.5) / (2 * 16))


def test_pose_loss_leaves_missing_true_joints_out() -> None:
    true = torch.zeros(1, 2, 18, 3)
    pred = torch.full_like(true, 0.1)
    assert float(pose_loss(pred, true)) == pytest.approx(0.01)
    true[0, 0, 3] = float("nan")
    pred[0, 0, 3] = 100.0  # a wild guess at a joint the ground truth lacks costs nothing
    assert float(pose_loss(pred, true)) == pytest.approx(0.01)


def test_weighted_sum_applies_each_weight_and_skips_absent_terms() -> None:
    terms = {"traj": torch.tensor(1.0), "map": torch.tensor(2.0), "pose": torch.tensor(4.0)}
    w = LossWeights(traj=1.0, final=7.0, map=2.0, collision=9.0, pose=0.5)
    assert float(weighted_sum(terms, w)) == pytest.approx(1.0 + 4.0 + 2.0)
