"""Checkpoints: a model's weights with its config, the protocol and data it was trained on, and its log.

A checkpoint is one `torch.save` file of plain containers and tensors (state dicts, JSON-able records), loaded
with `weights_only=True` so loading never runs pickled code. While a run trains, the file also holds what
resuming needs (optimizer, scheduler, random states); a finished run drops it, which keeps shipped weights small.
Every write goes to a temporary sibling first and is then renamed over the target, so an interrupted run
leaves the last complete epoch behind, never a half-written file.
"""

import hashlib
import json
import pickle
import uuid
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Final

import torch
from torch import Tensor

from realim import __version__
from realim.benchmark.protocol import Protocol
from realim.errors import ModelError
from realim.format.dataset import DatasetReader
from realim.io import sha256_file
from realim.models.config import ModelConfig, ModelKind, config_from_json
from realim.models.network import Forecaster, InputSpec, count_parameters

__all__ = [
    "CHECKPOINT_FORMAT",
    "FORMAT_VERSION",
    "REFERENCE_WEIGHTS",
    "Checkpoint",
    "build_model",
    "data_record",
    "load_checkpoint",
    "parameter_count",
    "protocol_record",
    "reference_checkpoint",
    "save_checkpoint",
]

CHECKPOINT_FORMAT: Final = "realim-checkpoint"
FORMAT_VERSION: Final = 1
REFERENCE_WEIGHTS: Final = "pathnet-gru-compact.pt"


def reference_checkpoint() -> Path:
    """The shipped PathNet+GRU weights (`compact-wide`: twelve Sim-IM buildings, the default split's test
    sequences held out; docs/models.md, Shipped weights)."""
    return Path(str(resources.files("realim.models").joinpath("weights", REFERENCE_WEIGHTS)))


def protocol_record(protocol: Protocol) -> dict[str, Any]:
    """What a checkpoint keeps of its protocol: name, sha256, and every rule that shapes the model's inputs."""
    return {
        "name": protocol.name,
        "sha256": protocol.sha256,
        "rate_hz": protocol.rate_hz,
        "history": protocol.history,
        "future": protocol.future,
        "stride": protocol.stride,
        "max_interpolated_s": protocol.max_interpolated_s,
        # JSON-plain values (enums as their strings): checkpoints load with torch's weights_only unpickler
        "heading": json.loads(json.dumps(asdict(protocol.heading))),
        "local_map": json.loads(json.dumps(asdict(protocol.local_map))),
    }


def data_record(dataset: DatasetReader, split: str) -> dict[str, Any]:
    """What a checkpoint keeps of its training data: the dataset's name, version and hash, and the split's name
    (a split file's own name, not its path on the training machine) and the hash of its sets."""
    loaded = dataset.split(split)
    split_text = json.dumps({k: list(v) for k, v in sorted(loaded.sets.items())}, sort_keys=True)
    return {
        "name": dataset.name,
        "version": str(dataset.manifest.get("version", "")),
        "sha256": sha256_file(dataset.path / "dataset.json"),
        "split": loaded.name,
        "split_sha256": hashlib.sha256(split_text.encode()).hexdigest(),
    }


@dataclass(frozen=True)
class Checkpoint:
    """A trained (or training) reference model.

    Attributes:
        kind: which model.
        config: its config (`config.train.epochs` is the length of the run).
        spec: the input shapes it was built for.
        protocol: `protocol_record` of the protocol it was trained under.
        data: `data_record` of its training data.
        epoch: epochs done.
        log: one record per epoch done: train loss, validation loss and errors, seconds.
        weights: the Forecaster's state dict.
        training: optimizer, scheduler and random states while the run is unfinished; None once complete.
        frozen: networks copied from another checkpoint and not trained ("pathnet"), with `data["pathnet_from"]`.
    """

    kind: ModelKind
    config: ModelConfig
    spec: InputSpec
    protocol: dict[str, Any]
    data: dict[str, Any]
    epoch: int
    log: tuple[dict[str, Any], ...]
    weights: dict[str, Tensor]
    training: dict[str, Any] | None
    frozen: tuple[str, ...] = field(default=())

    @property
    def complete(self) -> bool:
        """True when the run is finished: every epoch done, or stopped early on validation (no training state)."""
        return self.training is None

    @property
    def method(self) -> str:
        """The method name prediction files carry, e.g. "PathNet+GRU compact"."""
        names = {ModelKind.PATHNET_GRU: "PathNet+GRU", ModelKind.PATHNET_TR: "PathNet+TR", ModelKind.TR: "TR"}
        return f"{names[self.kind]} {self.config.name}"


def build_model(ckpt: Checkpoint) -> Forecaster:
    """The checkpoint's Forecaster with its weights, on the CPU, in eval mode.

    Raises:
        ModelError: the weights do not fit the model the config describes.
    """
    model = Forecaster(ckpt.kind, ckpt.config, ckpt.spec)
    try:
        model.load_state_dict(ckpt.weights)
    except RuntimeError as err:
        first = str(err).splitlines()[1].strip() if len(str(err).splitlines()) > 1 else str(err)
        msg = f"checkpoint weights do not fit a {ckpt.kind.value} '{ckpt.config.name}' model ({first})"
        raise ModelError(msg) from err
    return model.eval()


def parameter_count(ckpt: Checkpoint) -> int:
    """Parameters of the checkpoint's model (batch-norm statistics excluded)."""
    with torch.device("meta"):
        return count_parameters(Forecaster(ckpt.kind, ckpt.config, ckpt.spec))


def save_checkpoint(path: Path, ckpt: Checkpoint) -> None:
    """Write a checkpoint atomically: to a temporary sibling, then renamed over `path`.

    Callers decide whether `path` may be replaced (training refuses an existing file unless resuming it).
    """
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": ckpt.kind.value,
        "config": ckpt.config.to_json(),
        "inputs": ckpt.spec.to_json(),
        "protocol": ckpt.protocol,
        "data": ckpt.data,
        "epoch": ckpt.epoch,
        "log": list(ckpt.log),
        "parameters": parameter_count(ckpt),
        "weights": ckpt.weights,
        "training": ckpt.training,
        "frozen": list(ckpt.frozen),
        "created_by": {"name": "realim", "version": __version__, "torch": str(torch.__version__)},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.partial-{uuid.uuid4().hex[:8]}"
    try:
        torch.save(payload, tmp)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_checkpoint(path: Path) -> Checkpoint:
    """Read a checkpoint (never unpickling anything but tensors and plain containers).

    Raises:
        ModelError: missing, not a realim checkpoint, or malformed.
    """
    path = Path(path)
    if not path.is_file():
        msg = f"{path}: checkpoint file is missing"
        raise ModelError(msg)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        msg = (
            f"{path}: not a realim checkpoint (not a torch file, or it holds objects beyond tensors and plain "
            "containers, which realim never unpickles)"
        )
        raise ModelError(msg) from err
    except Exception as err:  # torch.load fails on junk with struct, zip, EOF and runtime errors alike
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        msg = f"{path}: not a realim checkpoint (unreadable: {reason[:200]})"
        raise ModelError(msg) from err
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        msg = f"{path}: not a realim checkpoint (field 'format' must be '{CHECKPOINT_FORMAT}')"
        raise ModelError(msg)
    if payload.get("format_version") != FORMAT_VERSION:
        msg = f"{path}: checkpoint format_version {payload.get('format_version')!r} is not supported (reads 1)"
        raise ModelError(msg)
    try:
        return Checkpoint(
            kind=ModelKind(payload["kind"]),
            config=config_from_json(payload["config"], where=f"{path}: config"),
            spec=InputSpec.from_json(payload["inputs"]),
            protocol=dict(payload["protocol"]),
            data=dict(payload["data"]),
            epoch=int(payload["epoch"]),
            log=tuple(payload["log"]),
            weights=dict(payload["weights"]),
            training=payload["training"],
            frozen=tuple(payload.get("frozen", ())),
        )
    except (KeyError, ValueError, TypeError) as err:
        msg = f"{path}: malformed checkpoint ({type(err).__name__}: {err})"
        raise ModelError(msg) from err
