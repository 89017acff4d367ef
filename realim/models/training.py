"""Training the reference models: a split's windows as tensors, the loss terms, and the epoch loop.

As in the authors' train.py, PathNet and the pose network train in one loop with one Adam (a learning rate
per network, StepLR decay): the pose network follows the true path, so no gradient flows between the two and
this is the paper's "PathNet, then PoseNet" with both stages interleaved. Validation runs each epoch on the
split's val set with predicted paths, as prediction does. Every epoch ends with an atomic checkpoint write.
"""

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from realim.benchmark.inputs import WindowDataset
from realim.benchmark.metrics import path_errors, pose_errors
from realim.benchmark.protocol import Protocol
from realim.benchmark.windows import to_actor
from realim.errors import ModelError
from realim.format.dataset import DatasetReader, open_dataset
from realim.format.skeleton import ROOT, Joint
from realim.io import refuse_existing
from realim.models.checkpoint import Checkpoint, data_record, load_checkpoint, protocol_record, save_checkpoint
from realim.models.config import LossWeights, ModelConfig, ModelKind, TrainConfig
from realim.models.heatmaps import label_heatmaps
from realim.models.losses import (
    collision_loss,
    final_position_loss,
    heatmap_loss,
    pose_loss,
    trajectory_loss,
    weighted_sum,
)
from realim.models.network import Forecaster, InputSpec

__all__ = [
    "EVAL_BATCH",
    "MIRROR_JOINTS",
    "TrainRequest",
    "WindowTensors",
    "augment",
    "evaluate",
    "loss_terms",
    "resolve_device",
    "train_model",
]

EVAL_BATCH = 512
# The joint each joint becomes in a mirror image (left and right swap).
MIRROR_JOINTS = tuple(
    Joint[j.name.replace("LEFT_", "RIGHT_") if "LEFT_" in j.name else j.name.replace("RIGHT_", "LEFT_")].value
    for j in Joint
)


@dataclass(frozen=True)
class WindowTensors:
    """A set's windows as tensors, in each window's actor frame.

    Attributes:
        history: (N, H, J, 3) float32 history joints, metres.
        future: (N, F, J, 3) float32 true future joints, metres.
        local_map: (N, S, S) float32 local maps (row = actor y, column = actor x).
    """

    history: Tensor
    future: Tensor
    local_map: Tensor

    @classmethod
    def of(cls, ds: WindowDataset) -> "WindowTensors":
        """Every window of a WindowDataset (with its future)."""
        history, future = (torch.from_numpy(to_actor(j, ds.T_map_actor)) for j in (ds.history_map, ds.future_map))
        return cls(history, future, torch.from_numpy(ds.local_map))

    def __len__(self) -> int:
        return int(self.history.shape[0])

    def take(self, idx: Tensor | slice, device: torch.device) -> "WindowTensors":
        """The windows at `idx`, on `device`."""
        return WindowTensors(self.history[idx].to(device), self.future[idx].to(device), self.local_map[idx].to(device))


def loss_terms(
    model: Forecaster, batch: WindowTensors, weights: LossWeights, *, train_pathnet: bool
) -> dict[str, Tensor]:
    """The unweighted loss terms of a batch, by name ("traj", "final", "map", "collision", "pose").

    PathNet's terms are computed only while PathNet trains, and "map" / "collision" only with a non-zero
    weight (their ablations); the pose network follows the true path (TR alone: its own).
    """
    true_xy = batch.future[:, :, ROOT, :2]
    terms: dict[str, Tensor] = {}
    if model.pathnet is None:
        joints = model(batch.history, batch.local_map).joints
    elif not train_pathnet:
        joints = model.follow(batch.history, true_xy)
    else:
        maps, path = model.pathnet(batch.local_map, batch.history[:, :, ROOT, :2])
        joints = model.follow(batch.history, true_xy)
        terms["traj"] = trajectory_loss(path, true_xy, distance=weights.distance)
        terms["final"] = final_position_loss(path, true_xy, distance=weights.distance)
        if weights.map > 0:
            labels = label_heatmaps(true_xy, model.spec.geometry, model.pathnet.config.label_std_cells)
            terms["map"] = heatmap_loss(maps, labels, weights.bce_scale)
        if weights.collision > 0:
            terms["collision"] = collision_loss(maps, batch.local_map)
    terms["pose"] = pose_loss(joints, batch.future)
    return terms


def augment(batch: WindowTensors, train: TrainConfig, generator: torch.Generator) -> WindowTensors:
    """The batch's windows mirrored and rotated at random in the actor frame, map and joints together.

    Mirror (half the windows when `train.mirror`): actor y -> -y, left and right joints swapped, the map's rows
    reversed (its square is symmetric about y = 0, so this is exact). Rotation (uniform in +-`train.rotate_deg`)
    about the actor's origin (the last history root); the map is resampled at its cells' centres (nearest cell;
    beyond its edge, the edge's value).

    Args:
        batch: windows in their actor frames.
        generator: the draws (kept in the training state, so a resumed run draws the same).

    Returns:
        New tensors; `batch` is not changed.
    """
    history, future, local_map = batch.history, batch.future, batch.local_map
    n, device = len(batch), history.device
    if train.mirror:
        flip = torch.rand(n, generator=generator) < 0.5
        flip_d = flip.to(device)
        sign = torch.where(flip_d, -1.0, 1.0).to(history.dtype)
        swap = torch.tensor(MIRROR_JOINTS, device=device)

        def mirror(joints: Tensor) -> Tensor:
            out = torch.where(flip_d[:, None, None, None], joints[:, :, swap], joints).clone()
            out[..., 1] *= sign[:, None, None]
            return out

        history, future = mirror(history), mirror(future)
        local_map = torch.where(flip_d[:, None, None], local_map.flip(-2), local_map)
    if train.rotate_deg > 0:
        angle = (2.0 * torch.rand(n, generator=generator) - 1.0) * math.radians(train.rotate_deg)
        c, s = torch.cos(angle).to(device), torch.sin(angle).to(device)
        rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2).to(history.dtype)  # (N, 2, 2)

        def rotate(joints: Tensor) -> Tensor:
            xy = torch.einsum("nij,ntkj->ntki", rot, joints[..., :2])
            return torch.cat([xy, joints[..., 2:]], dim=-1)

        history, future = rotate(history), rotate(future)
        size = local_map.shape[-1]
        centres = (torch.arange(size, device=device, dtype=history.dtype) + 0.5) * (2.0 / size) - 1.0
        gy, gx = torch.meshgrid(centres, centres, indexing="ij")  # normalised cell centres, [row = y, column = x]
        cells = torch.stack([gx, gy], dim=-1).reshape(1, -1, 2)
        source = torch.einsum("nji,npj->npi", rot, cells.expand(n, -1, -1))  # R^T: where each cell comes from
        local_map = torch.nn.functional.grid_sample(
            local_map[:, None],
            source.reshape(n, size, size, 2),
            mode="nearest",
            padding_mode="border",
            align_corners=False,
        )[:, 0]
    return WindowTensors(history, future, local_map)


@torch.no_grad()
def evaluate(
    model: Forecaster, data: WindowTensors, weights: LossWeights, device: torch.device, *, train_pathnet: bool
) -> dict[str, float]:
    """Validation figures: the training loss, and path / pose errors (mm) with the model's own paths.

    Returns:
        {"val_loss", "val_path_mm" (mean planar root error over all future frames), "val_pose_mm"
        (root-relative MPJPE over the non-root joints)}.
    """
    was_training = model.training
    model.eval()
    loss_sum, path_sum, pose_sum = 0.0, 0.0, 0.0
    for start in range(0, len(data), EVAL_BATCH):
        batch = data.take(slice(start, start + EVAL_BATCH), device)
        n = len(batch)
        loss_sum += float(weighted_sum(loss_terms(model, batch, weights, train_pathnet=train_pathnet), weights)) * n
        pred = model(batch.history, batch.local_map).joints.cpu().numpy()
        true = batch.future.cpu().numpy()
        path_sum += float(path_errors(pred, true).mean()) * n
        pose_sum += float(np.nanmean(pose_errors(pred, true))) * n
    model.train(was_training)
    n = max(len(data), 1)
    return {"val_loss": loss_sum / n, "val_path_mm": 1000.0 * path_sum / n, "val_pose_mm": 1000.0 * pose_sum / n}


@dataclass(frozen=True)
class TrainRequest:
    """One `realim train` run.

    Attributes:
        kind: which model.
        config: its config (on resume: must equal the checkpoint's, `train.epochs` aside).
        protocol: the protocol whose windows and inputs it trains on.
        dataset: the dataset folder.
        split: split name or split file; trains on its "train" set, validates on "val".
        out: the checkpoint to write (refused if it exists, unless resuming it).
        resume: continue the unfinished run in `out`.
        pathnet_from: take PathNet from this checkpoint, frozen, and train only the pose network.
        device: "cpu", "cuda" or "auto" (CUDA when available).
    """

    kind: ModelKind
    config: ModelConfig
    protocol: Protocol
    dataset: Path
    split: str
    out: Path
    resume: bool = False
    pathnet_from: Path | None = None
    device: str = "auto"


def resolve_device(name: str) -> torch.device:
    """The torch device of a --device name; "auto" is CUDA when available, else the CPU.

    Raises:
        ModelError: an unknown device, or CUDA asked for where there is none.
    """
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda"):
        msg = f"unknown device '{name}' (use cpu, cuda or auto)"
        raise ModelError(msg)
    if name == "cuda" and not torch.cuda.is_available():
        msg = "--device cuda: no CUDA device is available here; use --device cpu"
        raise ModelError(msg)
    return torch.device(name)


def _check_resumable(ckpt: Checkpoint, request: TrainRequest, protocol: dict[str, Any], data: dict[str, Any]) -> None:
    """Raise unless `ckpt` is an unfinished run of the same model, config, protocol and data."""
    where = request.out
    same_config = replace(ckpt.config, train=replace(ckpt.config.train, epochs=request.config.train.epochs))
    if ckpt.kind is not request.kind or same_config != request.config:
        msg = (
            f"{where}: the checkpoint is a {ckpt.kind.value} '{ckpt.config.name}' run; resume it with the same "
            "--model and --config"
        )
        raise ModelError(msg)
    if ckpt.protocol["sha256"] != protocol["sha256"]:
        msg = (
            f"{where}: trained under protocol '{ckpt.protocol['name']}'; resume with --protocol {ckpt.protocol['name']}"
        )
        raise ModelError(msg)
    if ckpt.data != data:
        msg = (
            f"{where}: trained on {ckpt.data['name']} split '{ckpt.data['split']}' (dataset sha256 "
            f"{ckpt.data['sha256'][:12]}...); resume on the same dataset and split"
        )
        raise ModelError(msg)
    if ckpt.training is None or ckpt.epoch >= request.config.train.epochs:
        msg = (
            f"{where}: the run is complete ({ckpt.epoch} epochs) and keeps no optimizer state; start a new run "
            "with another --out to train longer"
        )
        raise ModelError(msg)


def _frozen_pathnet(model: Forecaster, source: Path, protocol: dict[str, Any], config: ModelConfig) -> None:
    """Copy PathNet's weights from another checkpoint into `model` and freeze them.

    Raises:
        ModelError: the source has no PathNet, or one of another shape, protocol or map input.
    """
    src = load_checkpoint(source)
    if model.pathnet is None or not src.kind.uses_pathnet:
        msg = f"--pathnet {source}: both the new model and the checkpoint must have a PathNet"
        raise ModelError(msg)
    if src.config.pathnet != config.pathnet or src.spec != model.spec or src.config.map_variant != config.map_variant:
        msg = f"--pathnet {source}: its PathNet has other widths, inputs or map variant than config '{config.name}'"
        raise ModelError(msg)
    if src.protocol["sha256"] != protocol["sha256"]:
        msg = f"--pathnet {source}: trained under protocol '{src.protocol['name']}', not '{protocol['name']}'"
        raise ModelError(msg)
    prefix = "pathnet."
    model.pathnet.load_state_dict({k[len(prefix) :]: v for k, v in src.weights.items() if k.startswith(prefix)})
    model.pathnet.requires_grad_(False)


def _sets(
    dataset: DatasetReader, split: str, protocol: Protocol, config: ModelConfig
) -> tuple[WindowTensors, WindowTensors | None]:
    sets = dataset.split(split).sets
    train = WindowDataset(dataset, split, "train", protocol, map_variant=config.map_variant)
    if len(train) == 0:
        msg = f"split '{split}': its train set has no windows under protocol '{protocol.name}'"
        raise ModelError(msg)
    val = WindowDataset(dataset, split, "val", protocol, map_variant=config.map_variant) if sets.get("val") else None
    return WindowTensors.of(train), (WindowTensors.of(val) if val is not None and len(val) else None)


class _Optimisation:
    """Adam with a learning rate per network, StepLR, and the generator of the shuffles."""

    def __init__(self, model: Forecaster, train: TrainConfig, *, train_pathnet: bool) -> None:
        groups = [{"params": list(model.posenet.parameters()), "lr": train.lr_pose}]
        if train_pathnet and model.pathnet is not None:
            groups.insert(0, {"params": list(model.pathnet.parameters()), "lr": train.lr_pathnet})
        self.optimizer = torch.optim.Adam(groups)
        self.scheduler = torch.optim.lr_scheduler.StepLR(self.optimizer, train.lr_step_epochs, gamma=train.lr_gamma)
        self.shuffle = torch.Generator().manual_seed(train.seed)
        self.augment = torch.Generator().manual_seed(train.seed + 1)
        self.best: dict[str, Tensor] | None = None  # weights of the best validation epoch, with early stopping

    def state(self) -> dict[str, Any]:
        """What resuming needs, dropout's global random state and the best epoch's weights included."""
        return {
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "shuffle_rng": self.shuffle.get_state(),
            "augment_rng": self.augment.get_state(),
            "torch_rng": torch.get_rng_state(),
            "best_weights": self.best,
        }

    def restore(self, state: dict[str, Any]) -> None:
        """Inverse of `state` (checkpoints from before augmentation and early stopping lack their entries)."""
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.shuffle.set_state(state["shuffle_rng"])
        if "augment_rng" in state:
            self.augment.set_state(state["augment_rng"])
        torch.set_rng_state(state["torch_rng"])
        self.best = state.get("best_weights")


def _train_epoch(
    model: Forecaster,
    train: WindowTensors,
    config: ModelConfig,
    opt: _Optimisation,
    device: torch.device,
    *,
    train_pathnet: bool,
    bar: tqdm,
    label: str,
) -> dict[str, Any]:
    """One pass over the shuffled training windows; the epoch's mean loss and mean terms."""
    model.train()
    if not train_pathnet and model.pathnet is not None:
        model.pathnet.eval()  # frozen: its batch-norm statistics stay as trained
    bs = config.train.batch_size
    per_epoch = -(-len(train) // bs)
    order = torch.randperm(len(train), generator=opt.shuffle)
    total, sums = 0.0, dict[str, float]()
    for b in range(per_epoch):
        batch = train.take(order[b * bs : (b + 1) * bs], device)
        if config.train.mirror or config.train.rotate_deg > 0:
            batch = augment(batch, config.train, opt.augment)
        terms = loss_terms(model, batch, config.loss, train_pathnet=train_pathnet)
        loss = weighted_sum(terms, config.loss)
        opt.optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        opt.optimizer.step()
        total += loss.item()
        for name, value in terms.items():
            sums[name] = sums.get(name, 0.0) + value.item()
        bar.update(1)
        bar.set_postfix(epoch=label, loss=f"{total / (b + 1):.4g}", refresh=False)
    opt.scheduler.step()
    return {"train_loss": total / per_epoch, "train_terms": {k: v / per_epoch for k, v in sums.items()}}


def _early_stop(
    log: list[dict[str, Any]], patience: int, opt: _Optimisation, weights: dict[str, Tensor], *, two_networks: bool
) -> bool:
    """Keep the best epochs' weights in `opt.best`; True when the last improvement is `patience` epochs back.

    With PathNet and a pose network (no gradient crosses between them), PathNet's weights are taken from the
    epoch of the lowest validation path error and the pose network's from that of the lowest pose error; TR
    alone is taken from the epoch of its lowest path error.

    Args:
        log: the epochs' records, the one just trained last (its best epochs are added to it).
        patience: epochs without improvement that stop the run (0: never stop, keep nothing).
        weights: the state dict of the epoch just trained.
        two_networks: the model has a PathNet and a pose network, each selected on its own figure.
    """
    if patience == 0:
        return False
    if opt.best is None:
        opt.best = dict(weights)
    rules = (("val_path_mm", True), ("val_pose_mm", False)) if two_networks else (("val_path_mm", None),)
    improved = 0
    for key, of_pathnet in rules:
        best = min(log, key=lambda r: float(r[key]))
        if best is log[-1]:
            opt.best.update(
                {k: v for k, v in weights.items() if of_pathnet is None or k.startswith("pathnet.") == of_pathnet}
            )
        log[-1][f"best_epoch_{key}"] = best["epoch"]
        improved = max(improved, int(best["epoch"]))
    return int(log[-1]["epoch"]) - improved >= patience


def train_model(
    request: TrainRequest,
    *,
    progress: bool = True,
    on_epoch: Callable[[Checkpoint], None] | None = None,
) -> Checkpoint:
    """Train (or resume) a reference model, writing its checkpoint to `request.out` after every epoch.

    Args:
        request: what to train.
        progress: show a tqdm bar (loss, validation errors, ETA).
        on_epoch: called with each epoch's checkpoint once it is written.

    Returns:
        The final checkpoint.

    Raises:
        OutputExistsError: `out` exists and is not being resumed.
        ModelError: a resume or --pathnet that does not fit, or no training windows.
    """
    config, kind = request.config, request.kind
    dataset = open_dataset(request.dataset)
    proto, data = protocol_record(request.protocol), data_record(dataset, request.split)
    resumed = load_checkpoint(request.out) if request.resume else None
    if resumed is None:
        refuse_existing(request.out)
    else:
        _check_resumable(resumed, request, proto, data)
    device = resolve_device(request.device)
    torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = True, False
    torch.manual_seed(config.train.seed)
    model = Forecaster(kind, config, InputSpec.of(request.protocol))
    frozen: tuple[str, ...] = ()
    if resumed is not None:
        model.load_state_dict(resumed.weights)
        frozen = resumed.frozen
        data = {**data, **{k: v for k, v in resumed.data.items() if k == "pathnet_from"}}
    elif request.pathnet_from is not None:
        _frozen_pathnet(model, request.pathnet_from, proto, config)
        frozen, data = ("pathnet",), {**data, "pathnet_from": str(request.pathnet_from)}
    if model.pathnet is not None and "pathnet" in frozen:
        model.pathnet.requires_grad_(False)
    model.to(device)
    train_pathnet = model.pathnet is not None and "pathnet" not in frozen
    opt = _Optimisation(model, config.train, train_pathnet=train_pathnet)
    log: list[dict[str, Any]] = []
    if resumed is not None and resumed.training is not None:
        opt.restore(resumed.training)
        log = list(resumed.log)
    train, val = _sets(dataset, request.split, request.protocol, config)
    epochs, per_epoch = config.train.epochs, -(-len(train) // config.train.batch_size)
    bar = tqdm(
        total=(epochs - len(log)) * per_epoch,
        disable=not progress,
        unit="batch",
        dynamic_ncols=True,
        desc=f"{kind.value} {config.name}",
    )
    ckpt = resumed
    with bar:
        for epoch in range(len(log) + 1, epochs + 1):
            t0 = time.perf_counter()
            label = f"{epoch}/{epochs}"
            record = {
                "epoch": epoch,
                **_train_epoch(model, train, config, opt, device, train_pathnet=train_pathnet, bar=bar, label=label),
            }
            if val is not None:
                record.update(evaluate(model, val, config.loss, device, train_pathnet=train_pathnet))
                bar.set_postfix(
                    epoch=label,
                    loss=f"{record['train_loss']:.4g}",
                    val_path_mm=f"{record['val_path_mm']:.0f}",
                    val_pose_mm=f"{record['val_pose_mm']:.0f}",
                )
            record["seconds"] = round(time.perf_counter() - t0, 3)
            log.append(record)
            weights = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
            patience = config.train.patience if val is not None else 0
            stop = _early_stop(log, patience, opt, weights, two_networks=model.pathnet is not None)
            final = epoch == epochs or stop
            if final and opt.best is not None:
                weights = opt.best
            ckpt = Checkpoint(
                kind=kind,
                config=config,
                spec=model.spec,
                protocol=proto,
                data=data,
                epoch=epoch,
                log=tuple(log),
                weights=weights,
                training=None if final else opt.state(),
                frozen=frozen,
            )
            save_checkpoint(request.out, ckpt)
            if on_epoch is not None:
                on_epoch(ckpt)
            if stop:
                break
    if ckpt is None:  # unreachable: a new run has epochs >= 1 and a resumable one has epochs left
        msg = f"{request.out}: no epoch to train"
        raise ModelError(msg)
    return ckpt
