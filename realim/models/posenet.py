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
        pose = relative[:, -1].reshape(b, -1)
        out = []
        for k in range(path_xy.shape[1]):
            state = self.out_gru(self.out_enc(torch.cat([pose, path_xy[:, k]], dim=-1)), state)
            pose = self.out_mlp(state)
            out.append(pose)
        return torch.stack(out, dim=1).reshape(b, -1, self.joints, 3), path_xy
