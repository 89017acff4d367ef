"""Torch helpers shared by the pose networks: root-relative poses and poses placed on a path."""

import torch
from torch import Tensor

from realim.format.skeleton import ROOT

__all__ = ["place_on_path", "root_relative"]


def root_relative(joints: Tensor) -> Tensor:
    """Joints minus their frame's root; missing (NaN) joints become 0, so networks can read them.

    Args:
        joints: (B, T, J, 3) joints, metres.

    Returns:
        (B, T, J, 3) root-relative joints (the root itself is 0), metres.
    """
    return torch.nan_to_num(joints - joints[:, :, ROOT : ROOT + 1])


def place_on_path(relative: Tensor, path_xy: Tensor, root_z: Tensor) -> Tensor:
    """Full poses from root-relative ones: re-centred so the root stands on the path's (x, y), at the last
    observed root height plus the pose's own root height.

    The authors' `Path_GRU.pred_posenet` does not re-centre, so a root offset the pose network predicts moves
    the root off the path; here the path network alone places the root (docs/models.md: that offset cost the
    path 3 mm at 0.5 s with full histories and 6 mm with path-only ones, and nothing in the root-relative pose).

    Args:
        relative: (B, F, J, 3) root-relative poses, metres.
        path_xy: (B, F, 2) path, metres.
        root_z: (B,) height of the last observed root, metres.

    Returns:
        (B, F, J, 3) poses, metres.
    """
    z = root_z[:, None, None].expand(*path_xy.shape[:2], 1)
    root_xy = torch.nn.functional.pad(relative[:, :, ROOT : ROOT + 1, :2], (0, 1))  # (B, F, 1, 3), z kept
    return relative - root_xy + torch.cat([path_xy, z], dim=-1)[:, :, None, :]
