"""The reference forecasters as one torch module: PathNet + PoseNet (GRU), PathNet + TR, or TR alone.

Everything runs in each window's actor frame (origin at the last history root, x along the heading, z up),
in metres; `realim.models.predictor` takes forecasts back to `map`.
"""

import copy
from dataclasses import dataclass
from typing import Any, NamedTuple

from torch import Tensor, nn

from realim.benchmark.protocol import Protocol
from realim.format.skeleton import NUM_JOINTS, ROOT
from realim.models.config import ModelConfig, ModelKind
from realim.models.frames import place_on_path
from realim.models.heatmaps import MapGeometry
from realim.models.pathnet import PathNet, fold_batch_norm
from realim.models.posenet import PoseNet
from realim.models.transformer import PoseTransformer

__all__ = ["Forecast", "Forecaster", "InputSpec", "count_parameters"]


@dataclass(frozen=True)
class InputSpec:
    """The shapes a forecaster is built for.

    Attributes:
        history: history frames H.
        future: future frames F.
        joints: joints per pose J.
        geometry: the local map's cells.
    """

    history: int
    future: int
    joints: int
    geometry: MapGeometry

    @classmethod
    def of(cls, protocol: Protocol, joints: int = NUM_JOINTS) -> "InputSpec":
        """The input shapes of a protocol's windows."""
        return cls(protocol.history, protocol.future, joints, MapGeometry.of(protocol.local_map))

    def to_json(self) -> dict[str, Any]:
        """JSON-able record (stored in checkpoints)."""
        return {
            "history": self.history,
            "future": self.future,
            "joints": self.joints,
            "map_size": self.geometry.size,
            "extent_m": self.geometry.extent_m,
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> "InputSpec":
        """Inverse of `to_json`."""
        geometry = MapGeometry(int(doc["map_size"]), float(doc["extent_m"]))
        return cls(int(doc["history"]), int(doc["future"]), int(doc["joints"]), geometry)


class Forecast(NamedTuple):
    """A forecaster's output, actor frame, metres.

    Attributes:
        path_xy: (B, F, 2) the predicted path (PathNet's soft-argmax, or TR's own).
        path_maps: (B, F, S, S) PathNet's heatmaps, or None for TR alone.
        joints: (B, F, J, 3) full poses: relative poses placed on the path the pose network followed.
    """

    path_xy: Tensor
    path_maps: Tensor | None
    joints: Tensor


class Forecaster(nn.Module):
    """A reference model; `pathnet` and `posenet` hold the two networks (as the authors' `Path_GRU`).

    Args:
        kind: which model.
        config: widths (only the sections the kind uses are read).
        spec: input shapes.
    """

    def __init__(self, kind: ModelKind, config: ModelConfig, spec: InputSpec) -> None:
        super().__init__()
        self.kind, self.spec = kind, spec
        self.pathnet = (
            PathNet(config.pathnet, history=spec.history, future=spec.future, geometry=spec.geometry)
            if kind.uses_pathnet
            else None
        )
        self.posenet: nn.Module = (
            PoseNet(config.posenet, joints=spec.joints)
            if kind.pose_is_gru
            else PoseTransformer(
                config.transformer,
                joints=spec.joints,
                history=spec.history,
                future=spec.future,
                path_conditioned=kind.uses_pathnet,
            )
        )

    def forward(self, history: Tensor, local_map: Tensor, path_xy: Tensor | None = None) -> Forecast:
        """Forecast every window of a batch.

        Args:
            history: (B, H, J, 3) history joints in the actor frame, metres.
            local_map: (B, S, S) local map (read by PathNet only).
            path_xy: (B, F, 2) a path for the pose network to follow instead of the predicted one (the ground
                truth in training, as the authors train PoseNet); ignored by TR alone.

        Returns:
            The forecast.
        """
        z = history[:, -1, ROOT, 2]
        if self.pathnet is None:
            relative, path = self.posenet(history, None)
            return Forecast(path_xy=path, path_maps=None, joints=place_on_path(relative, path, z))
        maps, path = self.pathnet(local_map, history[:, :, ROOT, :2])
        return Forecast(path_xy=path, path_maps=maps, joints=self.follow(history, path if path_xy is None else path_xy))

    def for_inference(self) -> "Forecaster":
        """A copy for prediction: eval mode, no gradients, PathNet's batch norms folded into its convolutions, and
        PoseNet's folded decoder step computed once (`PoseNet.freeze`).

        The same forecasts (to float rounding) for less time per forecast (docs/models.md, Latency); the copy's
        state dict is not a checkpoint's layout, so train and save the original.
        """
        model = copy.deepcopy(self).eval().requires_grad_(False)
        if model.pathnet is not None:
            for block in model.pathnet.blocks():
                fold_batch_norm(block)
        if isinstance(model.posenet, PoseNet):
            model.posenet.freeze()
        return model

    def follow(self, history: Tensor, path_xy: Tensor) -> Tensor:
        """Full poses along a given path from the pose network alone (PathNet is not run).

        Args:
            history: (B, H, J, 3) history joints in the actor frame, metres.
            path_xy: (B, F, 2) the path, actor frame, metres (TR alone ignores it and follows its own).

        Returns:
            (B, F, J, 3) poses, actor frame, metres.
        """
        relative, path = self.posenet(history, path_xy)
        return place_on_path(relative, path, history[:, -1, ROOT, 2])


def count_parameters(module: nn.Module) -> int:
    """Number of parameters (buffers such as batch-norm statistics excluded)."""
    return sum(p.numel() for p in module.parameters())
