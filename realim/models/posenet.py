"""PoseNet (the authors' `models/path_gru.py: PoseNet`): root-relative poses conditioned on a path.

A linear encoder of each history frame's root-relative pose and one of its root (x, y) feed a GRU; an
autoregressive GRU cell then decodes one relative pose per future frame from the previous one and that frame's
path point. Module names follow the authors', so the parameter count is theirs (268,076,086 for 18 joints at
widths 1024 / 5120).
"""

import torch
from torch import Tensor, nn

from realim.format.skeleton import ROOT
from realim.models.config import PoseNetConfig
from realim.models.frames import root_relative

__all__ = ["PoseNet"]


class PoseNet(nn.Module):
    """GRU encoder over the history, GRU-cell decoder along the path.

    Args:
        config: widths.
        joints: joints per pose J.
    """

    def __init__(self, config: PoseNetConfig, *, joints: int) -> None:
        super().__init__()
        self.joints = joints
        self.pose_enc = nn.Linear(3 * joints, config.mlp_width)
        self.traj_enc = nn.Linear(2, config.mlp_width)
        self.in_gru = nn.GRU(2 * config.mlp_width, config.gru_width, batch_first=True)
        self.out_enc = nn.Linear(3 * joints + 2, config.gru_width)
        self.out_gru = nn.GRUCell(config.gru_width, config.gru_width)
        self.out_mlp = nn.Linear(config.gru_width, 3 * joints)

    def forward(self, history: Tensor, path_xy: Tensor | None) -> tuple[Tensor, Tensor]:
        """Root-relative future poses along a path.

        Args:
            history: (B, H, J, 3) history joints in the actor frame, metres.
            path_xy: (B, F, 2) the future path in the actor frame, metres (ground truth in training).

        Returns:
            (B, F, J, 3) root-relative poses, metres, and the path followed (`path_xy`).

        Raises:
            ValueError: no path given.
        """
        if path_xy is None:
            msg = "PoseNet follows a path: pass path_xy"
            raise ValueError(msg)
        b, h = history.shape[:2]
        relative = root_relative(history)
        feat = torch.cat([self.pose_enc(relative.reshape(b, h, -1)), self.traj_enc(history[:, :, ROOT, :2])], dim=-1)
        state = self.in_gru(feat)[1][0]
        # out_enc(cat[pose, path point]) split by its input columns: the path's share of every step in one
        # product, and the previous pose's (pose = out_mlp(state)) composed with out_mlp into one map from the
        # state, so a step is one product and the GRU cell (the same function, fewer small ops; docs/models.md).
        n_pose = 3 * self.joints
        w_pose, w_path = self.out_enc.weight[:, :n_pose], self.out_enc.weight[:, n_pose:]
        path_in = torch.nn.functional.linear(path_xy, w_path, self.out_enc.bias)  # (B, F, gru_width)
        w_state = w_pose @ self.out_mlp.weight
        b_state = torch.nn.functional.linear(self.out_mlp.bias, w_pose)
        x = torch.nn.functional.linear(relative[:, -1].reshape(b, -1), w_pose) + path_in[:, 0]
        states = []
        for k in range(path_xy.shape[1]):
            state = self.out_gru(x, state)
            states.append(state)
            if k + 1 < path_xy.shape[1]:
                x = torch.addmm(path_in[:, k + 1] + b_state, state, w_state.T)
        poses = self.out_mlp(torch.stack(states, dim=1))  # (B, F, 3 J), every step's pose in one product
        return poses.reshape(b, -1, self.joints, 3), path_xy
