"""PoseNet (the authors' `models/path_gru.py: PoseNet`): root-relative poses conditioned on a path.

A linear encoder of each history frame's root-relative pose and one of its root (x, y) feed a GRU; an
autoregressive GRU cell then decodes one relative pose per future frame from the previous one and that frame's
path point. Module names follow the authors', so the parameter count is theirs (268,076,086 for 18 joints at
widths 1024 / 5120).
"""

from typing import NamedTuple

import torch
from torch import Tensor, nn
from torch.nn.functional import linear

from realim.format.skeleton import ROOT
from realim.models.config import PoseNetConfig
from realim.models.frames import root_relative

__all__ = ["DecoderStep", "PoseNet"]


class DecoderStep(NamedTuple):
    """The decoder's step after the first, out_enc(cat[pose, path point]) -> GRU cell -> pose = out_mlp(state),
    as one product of the state: the gate pre-activations g = state @ w_state + path point @ w_path + bias.

    The previous pose is out_mlp(state), so the step's input is linear in the state and the cell's input and
    hidden products fold into one (B, H) x (H, 4 H) product; g's four blocks are the r and z gates (input and
    hidden parts summed), the candidate's input part, and its hidden part (the one the r gate scales).
    """

    w_state: Tensor  # (H, 4 H)
    w_path: Tensor  # (2, 4 H)
    bias: Tensor  # (4 H,)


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
        for name in DecoderStep._fields:  # `freeze`'s copy: buffers, so `.to(device)` moves it; never saved
            self.register_buffer(f"frozen_{name}", None, persistent=False)

    def decoder_step(self) -> DecoderStep:
        """The decoder's step as one product (the weights' current values; `freeze` keeps them)."""
        frozen = [getattr(self, f"frozen_{name}") for name in DecoderStep._fields]
        if all(isinstance(t, Tensor) for t in frozen):
            return DecoderStep(*frozen)
        n_pose, h = 3 * self.joints, self.out_gru.hidden_size
        w_pose, w_path = self.out_enc.weight[:, :n_pose], self.out_enc.weight[:, n_pose:]
        cell = self.out_gru
        w_ih, w_hh, b_ih, b_hh = cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh
        from_state = w_ih @ w_pose @ self.out_mlp.weight  # (3 H, H): the input's gates through the previous pose
        b_in = w_ih @ (w_pose @ self.out_mlp.bias + self.out_enc.bias) + b_ih  # (3 H,)
        w_state = torch.cat([from_state[: 2 * h] + w_hh[: 2 * h], from_state[2 * h :], w_hh[2 * h :]])
        w_path_in = w_ih @ w_path  # (3 H, 2)
        w_path_all = torch.cat([w_path_in, torch.zeros_like(w_path_in[:h])])
        bias = torch.cat([b_in[: 2 * h] + b_hh[: 2 * h], b_in[2 * h :], b_hh[2 * h :]])
        return DecoderStep(w_state.T, w_path_all.T, bias)

    def freeze(self) -> None:
        """Keep the decoder step's folded weights for prediction (the inference copy: its weights never change)."""
        with torch.no_grad():
            step = self.decoder_step()
        for name, value in zip(DecoderStep._fields, step, strict=True):
            setattr(self, f"frozen_{name}", value.contiguous())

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
        # the first step reads the last observed pose; the later ones the previous predicted pose, out_mlp(state),
        # so each later step is one product of the state (DecoderStep; docs/models.md, Latency)
        state = self.out_gru(self.out_enc(torch.cat([relative[:, -1].reshape(b, -1), path_xy[:, 0]], dim=-1)), state)
        step, width = self.decoder_step(), state.shape[-1]
        gates = linear(path_xy[:, 1:], step.w_path.T, step.bias)  # (B, F - 1, 4 H): the path's share, every step
        states = [state]
        for k in range(path_xy.shape[1] - 1):
            g = torch.addmm(gates[:, k], state, step.w_state)
            rz = torch.sigmoid(g[:, : 2 * width])
            candidate = torch.tanh(torch.addcmul(g[:, 2 * width : 3 * width], rz[:, :width], g[:, 3 * width :]))
            state = torch.lerp(candidate, state, rz[:, width:])  # (1 - z) candidate + z state
            states.append(state)
        poses = self.out_mlp(torch.stack(states, dim=1))  # (B, F, 3 J), every step's pose in one product
        return poses.reshape(b, -1, self.joints, 3), path_xy
