"""The training losses as the authors' train.py computes them (the paper writes L2 norms where the code has MSE).

- L_traj: MSE of the soft-argmax path against the true path (x, y); `loss.distance`: the mean Euclidean
  distance instead, the paper's ||.||_2.
- L_final: MSE of the last path position (`loss.distance`: its distance).
- L_map: `bce_scale` x mean BCE of the predicted heatmaps against one-hot labels (torch's BCELoss `weight`
  is a scale, not a positive-class weight).
- L_col: mean of |local map| x predicted heatmaps, so mass on occupied (and unknown, -1) cells costs.
- L_pose: MSE of every joint in the actor frame (missing true joints left out).
"""

import torch
from torch import Tensor
from torch.nn import functional as F  # noqa: N812

from realim.models.config import LossWeights

__all__ = ["collision_loss", "final_position_loss", "heatmap_loss", "pose_loss", "trajectory_loss", "weighted_sum"]


def _path_error(path_xy: Tensor, true_xy: Tensor, distance: bool) -> Tensor:
    if not distance:
        return F.mse_loss(path_xy, true_xy)
    # sqrt of a floor, not vector_norm: its gradient at an exact hit would be NaN
    return ((path_xy - true_xy).square().sum(-1) + 1e-12).sqrt().mean()


def trajectory_loss(path_xy: Tensor, true_xy: Tensor, *, distance: bool = False) -> Tensor:
    """L_traj: MSE over every frame and coordinate of (B, F, 2) paths, metres^2 (`distance`: the mean
    Euclidean distance per frame, metres, as the paper writes it)."""
    return _path_error(path_xy, true_xy, distance)


def final_position_loss(path_xy: Tensor, true_xy: Tensor, *, distance: bool = False) -> Tensor:
    """L_final: MSE of the last frame of (B, F, 2) paths, metres^2 (`distance`: its mean distance, metres)."""
    return _path_error(path_xy[:, -1:], true_xy[:, -1:], distance)


def heatmap_loss(path_maps: Tensor, label_maps: Tensor, bce_scale: float = 40.0) -> Tensor:
    """L_map: `bce_scale` x mean binary cross-entropy of (B, F, S, S) heatmaps in (0, 1) against labels."""
    return bce_scale * F.binary_cross_entropy(path_maps, label_maps)


def collision_loss(path_maps: Tensor, local_map: Tensor) -> Tensor:
    """L_col: mean of |map| x heatmap over (B, F, S, S), the (B, S, S) local map repeated for every frame."""
    return (local_map.abs()[:, None] * path_maps).mean()


def pose_loss(joints: Tensor, true_joints: Tensor) -> Tensor:
    """L_pose: MSE of (B, F, J, 3) joints, metres^2, over the true joints that are known (not NaN)."""
    known = torch.isfinite(true_joints)
    return F.mse_loss(joints[known], true_joints[known])


def weighted_sum(terms: dict[str, Tensor], weights: LossWeights) -> Tensor:
    """sum of weight x term over the computed terms, named "traj", "final", "map", "collision", "pose"."""
    scale = {
        "traj": weights.traj,
        "final": weights.final,
        "map": weights.map,
        "collision": weights.collision,
        "pose": weights.pose,
    }
    return torch.stack([scale[name] * value for name, value in terms.items()]).sum()
