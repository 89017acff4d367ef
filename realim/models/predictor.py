"""Prediction files from a checkpoint: forecasts of every window of a set, in `map`, with their metadata."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from realim.benchmark.inputs import MapVariant, WindowBatch, WindowDataset
from realim.benchmark.prediction import Prediction, make_metadata
from realim.benchmark.protocol import HeadingSpec, LocalMapSpec, Protocol
from realim.benchmark.windows import to_map
from realim.errors import ModelError
from realim.format.dataset import DatasetReader
from realim.io import sha256_file
from realim.models.checkpoint import Checkpoint, build_model, load_checkpoint, parameter_count
from realim.models.network import Forecaster
from realim.typing import NDArrayF32

__all__ = ["forecast", "input_protocol", "predict_checkpoint"]

# What a model sees and says: its history's length and rate, and the length of the future it forecasts (at the
# same rate). The rules that only pick which windows exist (stride, how gaps are bridged) may differ freely.
_INPUT_RULES = ("rate_hz", "history", "future")


def input_protocol(protocol: Protocol, ckpt: Checkpoint) -> Protocol:
    """The protocol whose windows are predicted, with the checkpoint's own rules for the model's inputs.

    A model reads its inputs (actor frame, local map) the way it was trained, whichever protocol scores it,
    so those come from the checkpoint; its history and future must have the protocol's rate and lengths.
    Stride and gap bridging choose which windows exist, not what a window holds, and come from the protocol.

    Raises:
        ModelError: the protocol's history or future differ in rate or length from the checkpoint's.
    """
    trained = ckpt.protocol
    if protocol.sha256 == trained["sha256"]:
        return protocol
    if differ := [k for k in _INPUT_RULES if getattr(protocol, k) != trained[k]]:
        held = ", ".join(f"{k} {trained[k]} vs {getattr(protocol, k)}" for k in differ)
        msg = (
            f"the checkpoint was trained under protocol '{trained['name']}', whose {', '.join(differ)} differ "
            f"from '{protocol.name}' ({held}): the model reads and forecasts windows of that rate and length; "
            f"predict with --protocol {trained['name']} or train under '{protocol.name}'"
        )
        raise ModelError(msg)
    lm = dict(trained["local_map"])
    lm["z_band_m"] = tuple(lm["z_band_m"])
    return replace(protocol, heading=HeadingSpec(**trained["heading"]), local_map=LocalMapSpec(**lm))


@torch.inference_mode()
def forecast(model: Forecaster, batch: WindowBatch, device: torch.device | None = None) -> NDArrayF32:
    """Forecast the windows of a batch.

    Args:
        model: a forecaster in eval mode.
        batch: the windows' inputs.
        device: where to run (default: where the model is).

    Returns:
        (B, F, 18, 3) float32 forecast joints in `map`, metres.
    """
    device = device or next(model.parameters()).device
    history = torch.from_numpy(batch.history_actor).to(device)
    local_map = torch.from_numpy(batch.local_map).to(device)
    joints_actor = model(history, local_map).joints.cpu().numpy()
    return to_map(joints_actor, batch.T_map_actor)


def predict_checkpoint(
    checkpoint: Path,
    dataset: DatasetReader,
    split: str,
    set_name: str,
    protocol: Protocol,
    *,
    map_variant: MapVariant | None = None,
    batch_size: int = 256,
    progress: bool = False,
) -> Prediction:
    """Forecast every window of a set with a trained model.

    Args:
        checkpoint: the checkpoint file.
        dataset: the dataset.
        split: split name or file.
        set_name: the set to forecast ("test").
        protocol: the protocol the file is made for.
        map_variant: the local map to feed (default: the one the model was trained with); `partial` and
            `unknown` on a full-map model are the authors' evaluation-time ablations.
        batch_size: windows per forward pass.
        progress: show a tqdm bar.

    Raises:
        ModelError: unreadable checkpoint, or one trained on other windows.
    """
    ckpt = load_checkpoint(checkpoint)
    variant = map_variant or ckpt.config.map_variant
    ds = WindowDataset(dataset, split, set_name, input_protocol(protocol, ckpt), map_variant=variant)
    model = build_model(ckpt).for_inference()
    joints = np.empty((len(ds), protocol.future, ckpt.spec.joints, 3), dtype=np.float32)
    for start in tqdm(range(0, len(ds), batch_size), disable=not progress, unit="batch", desc=ckpt.method):
        idx = np.arange(start, min(start + batch_size, len(ds)))
        joints[idx] = forecast(model, ds.batch(idx, with_future=False))
    method = ckpt.method if variant is ckpt.config.map_variant else f"{ckpt.method} map-{variant.value}"
    d = ckpt.data
    description = (
        f"realim reference model {ckpt.kind.value}, config '{ckpt.config.name}', {ckpt.epoch} of "
        f"{ckpt.config.train.epochs} epochs on {d['name']} {d['version']} split '{d['split']}' (train set), "
        f"protocol '{ckpt.protocol['name']}', map input '{variant.value}'; checkpoint sha256 {sha256_file(checkpoint)}"
    )
    meta = make_metadata(
        protocol=protocol,
        split=split,
        set_name=set_name,
        dataset={"name": dataset.name, "version": str(dataset.manifest.get("version", ""))},
        method=method,
        parameters=parameter_count(ckpt),
        uses_map=ckpt.kind.uses_pathnet and variant is not MapVariant.UNKNOWN,
        description=description,
    )
    return Prediction(window_ids=ds.window_ids, joints=joints, samples=None, prob=None, metadata=meta)
