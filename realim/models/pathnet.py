"""PathNet (the authors' `UNet`): local map + history heatmaps -> future heatmaps -> path by soft-argmax.

Module and parameter names follow the authors' `models/pathnet.py`, so the parameter count is theirs
(71,274,703 at f = 32 on 40 x 40 with 15 + 15 frames). One deliberate difference: the authors *reshape* the
(B, F, S, S) output to (B, S, S, 1, F) and permute it back, which scrambles frames and pixels (the network
then has to learn that permutation); realim keeps the intended (B, F, S, S) layout. See docs/models.md.
"""

import itertools
import math
from collections import OrderedDict

import torch
from torch import Tensor, nn

from realim.errors import ModelError
from realim.models.config import PathNetConfig
from realim.models.heatmaps import MapGeometry, gaussian_heatmaps, label_mean, soft_argmax

__all__ = ["LEVELS", "PathNet", "conv_block", "fold_batch_norm"]

LEVELS = 3  # pooling steps: 40 -> 20 -> 10 -> 5


def conv_block(in_channels: int, features: int, name: str) -> nn.Sequential:
    """Two 3x3 convolutions without bias, each followed by batch norm and ReLU (the authors' `_block`)."""
    return nn.Sequential(
        OrderedDict(
            [
                (f"{name}conv1", nn.Conv2d(in_channels, features, kernel_size=3, padding=1, bias=False)),
                (f"{name}norm1", nn.BatchNorm2d(features)),
                (f"{name}relu1", nn.ReLU(inplace=True)),
                (f"{name}conv2", nn.Conv2d(features, features, kernel_size=3, padding=1, bias=False)),
                (f"{name}norm2", nn.BatchNorm2d(features)),
                (f"{name}relu2", nn.ReLU(inplace=True)),
            ]
        )
    )


def fold_batch_norm(block: nn.Sequential) -> None:
    """Fold each batch norm of an eval-mode `conv_block` into the convolution before it, in place.

    The block then computes the same function (up to float rounding) with two fewer ops per convolution; its
    state dict no longer matches the trained layout, so a folded block is for prediction only.

    Raises:
        ModelError: the block is in training mode (its batch norms use batch statistics).
    """
    if block.training:
        msg = "fold_batch_norm: the block is training; fold only eval-mode (prediction) copies"
        raise ModelError(msg)
    layers = list(block.named_children())
    for (conv_name, conv), (norm_name, norm) in itertools.pairwise(layers):
        if isinstance(conv, nn.Conv2d) and isinstance(norm, nn.BatchNorm2d):
            block._modules[conv_name] = nn.utils.fusion.fuse_conv_bn_eval(conv, norm)
            del block._modules[norm_name]  # not an Identity left in its place: a module call costs some 5 us


class PathNet(nn.Module):
    """U-Net over [local map, H history heatmaps] with an MLP bottleneck that also reads the history path.

    Args:
        config: widths.
        history: history frames H.
        future: future frames F (output heatmaps).
        geometry: the local map's cells; its size must be divisible by 8.
    """

    def __init__(self, config: PathNetConfig, *, history: int, future: int, geometry: MapGeometry) -> None:
        super().__init__()
        if geometry.size % (2**LEVELS):
            msg = f"PathNet: the local map size ({geometry.size}) must be divisible by {2**LEVELS} (three poolings)"
            raise ModelError(msg)
        f = config.features
        self.config, self.geometry, self.history, self.future = config, geometry, history, future
        self.neck_cells = geometry.size // 2**LEVELS
        self.encoder1 = conv_block(1 + history, f, "enc1")
        self.pool1 = nn.MaxPool2d(kernel_size=2, stride=2)
        self.encoder2 = conv_block(f, 2 * f, "enc2")
        self.pool2 = nn.MaxPool2d(kernel_size=2, stride=2)
        self.encoder3 = conv_block(2 * f, 4 * f, "enc3")
        self.pool3 = nn.MaxPool2d(kernel_size=2, stride=2)
        self.bottleneck = conv_block(4 * f, 8 * f, "bottleneck")
        self.upconv3 = nn.ConvTranspose2d(8 * f, 4 * f, kernel_size=2, stride=2)
        self.decoder3 = conv_block(8 * f, 4 * f, "dec3")
        self.upconv2 = nn.ConvTranspose2d(4 * f, 2 * f, kernel_size=2, stride=2)
        self.decoder2 = conv_block(4 * f, 2 * f, "dec2")
        self.upconv1 = nn.ConvTranspose2d(2 * f, f, kernel_size=2, stride=2)
        self.decoder1 = conv_block(2 * f, f, "dec1")
        self.conv = nn.Conv2d(f, future, kernel_size=1)
        if config.prior_bias and self.conv.bias is not None:  # sigmoid(bias) = the labels' mean, not 0.5
            nn.init.constant_(self.conv.bias, -math.log(1.0 / label_mean(geometry, config.label_std_cells) - 1.0))
        neck = 8 * f * self.neck_cells**2
        self.fc1 = nn.Linear(neck + 2 * history, config.mlp_width)
        self.fc2 = nn.Linear(config.mlp_width, config.mlp_width)
        self.fc3 = nn.Linear(config.mlp_width, neck)
        self.fc_refine = nn.Linear(config.mlp_width, 2 * future) if config.refine else None
        if self.fc_refine is not None:  # starts as the plain soft-argmax
            nn.init.zeros_(self.fc_refine.weight)
            nn.init.zeros_(self.fc_refine.bias)

    def blocks(self) -> tuple[nn.Sequential, ...]:
        """The U-Net's convolution blocks, encoder to decoder."""
        return (
            self.encoder1,
            self.encoder2,
            self.encoder3,
            self.bottleneck,
            self.decoder3,
            self.decoder2,
            self.decoder1,
        )

    def forward(self, local_map: Tensor, history_xy: Tensor) -> tuple[Tensor, Tensor]:
        """Future heatmaps and the path decoded from them.

        Args:
            local_map: (B, S, S) local occupancy (counts, -1 unknown), [row = actor y, column = actor x].
            history_xy: (B, H, 2) history roots in the actor frame, metres.

        Returns:
            (B, F, S, S) heatmaps in (0, 1) and (B, F, 2) the path in the actor frame, metres: the heatmaps'
            soft-argmax, plus the regression head's offsets when `config.refine`.
        """
        b = local_map.shape[0]
        hist_maps = gaussian_heatmaps(history_xy, self.geometry, self.config.heatmap_std_cells)
        x = torch.cat([local_map[:, None], hist_maps], dim=1)
        enc1 = self.encoder1(x)
        enc2 = self.encoder2(self.pool1(enc1))
        enc3 = self.encoder3(self.pool2(enc2))
        neck = self.bottleneck(self.pool3(enc3))
        feat = torch.cat([neck.reshape(b, -1), history_xy.reshape(b, -1)], dim=1)
        feat = torch.relu(self.fc1(feat))
        hidden = torch.relu(self.fc2(feat))
        feat = self.fc3(hidden).reshape(neck.shape)
        dec3 = self.decoder3(torch.cat([self.upconv3(feat), enc3], dim=1))
        dec2 = self.decoder2(torch.cat([self.upconv2(dec3), enc2], dim=1))
        dec1 = self.decoder1(torch.cat([self.upconv1(dec2), enc1], dim=1))
        maps = torch.sigmoid(self.conv(dec1))  # (B, F, S, S): frame k is channel k, as intended
        path = soft_argmax(maps, self.geometry, self.config.softargmax_beta)
        if self.fc_refine is not None:
            path = path + self.fc_refine(hidden).reshape(b, self.future, 2)
        return maps, path
