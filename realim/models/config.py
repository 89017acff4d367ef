"""Model configurations as JSON files: network widths, loss weights, the training schedule, the map input.

Shipped configs live in `realim/models/configs/`: `paper` (the authors' widths and their code's defaults),
`compact` (the default, trains on a CPU in minutes) and the paper's ablations, which extend `compact`. Any
other file works too; `"extends": NAME` starts from a shipped config and overrides only the fields it gives.
"""

from dataclasses import asdict, dataclass, fields
from enum import StrEnum, unique
from pathlib import Path
from typing import Any, Final

from realim.benchmark.inputs import MapVariant
from realim.errors import FormatError, ModelError
from realim.io import read_shipped_or_file, shipped_names

__all__ = [
    "CONFIG_FORMAT",
    "DEFAULT_CONFIG",
    "FORMAT_VERSION",
    "LossWeights",
    "ModelConfig",
    "ModelKind",
    "PathNetConfig",
    "PoseNetConfig",
    "TrainConfig",
    "TransformerConfig",
    "builtin_configs",
    "config_from_json",
    "load_config",
]

CONFIG_FORMAT: Final = "realim-model-config"
FORMAT_VERSION: Final = 1
DEFAULT_CONFIG: Final = "compact"


@unique
class ModelKind(StrEnum):
    """The reference models: PathNet + PoseNet (GRU), PathNet + a pose transformer, the transformer alone."""

    PATHNET_GRU = "pathnet-gru"
    PATHNET_TR = "pathnet-tr"
    TR = "tr"

    @property
    def uses_pathnet(self) -> bool:
        """True when the path comes from PathNet (and the model reads the local map)."""
        return self is not ModelKind.TR

    @property
    def pose_is_gru(self) -> bool:
        """True when the pose network is the authors' GRU PoseNet, False for the transformer."""
        return self is ModelKind.PATHNET_GRU


def _check(obj: Any, where: str, *, positive: tuple[str, ...] = (), non_negative: tuple[str, ...] = ()) -> None:
    """Check a config section's field types (ints stay ints, flags are booleans) and signs.

    Raises:
        ModelError: a field has the wrong type or sign.
    """
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.type is bool:
            if not isinstance(value, bool):
                msg = f"{where}.{f.name}: must be true or false, got {value!r}"
                raise ModelError(msg)
            continue
        want_int = f.type is int
        ok = isinstance(value, int) if want_int else isinstance(value, int | float)
        if isinstance(value, bool) or not ok:
            kind = "an integer" if want_int else "a number"
            msg = f"{where}.{f.name}: must be {kind}, got {value!r}"
            raise ModelError(msg)
        if f.name in positive and not value > 0:
            msg = f"{where}.{f.name}: must be > 0, got {value!r}"
            raise ModelError(msg)
        if f.name in non_negative and not value >= 0:
            msg = f"{where}.{f.name}: must be >= 0, got {value!r}"
            raise ModelError(msg)


@dataclass(frozen=True)
class PathNetConfig:
    """PathNet: a 3-level U-Net on the local map and history heatmaps, with an MLP in its bottleneck.

    Attributes:
        features: U-Net width f (f, 2f, 4f, 8f channels at full, 1/2, 1/4, 1/8 resolution; authors: 32).
        mlp_width: hidden width of the bottleneck MLP (authors: 16 * 8f = 4096).
        heatmap_std_cells: standard deviation of the history heatmaps' Gaussians, cells (authors: 2).
        softargmax_beta: inverse temperature of the soft-argmax over predicted heatmaps (authors: 100).
        prior_bias: start the output layer's bias at the logit of the labels' mean value per cell (1 / S^2 for
            one-hot labels) instead of PyTorch's default (authors); see docs/models.md.
        label_std_cells: the L_map labels: 0 is the authors' one-hot cell a position falls in, > 0 a Gaussian of
            this standard deviation (cells) drawn like the history's, whose soft-argmax is the position itself.
        refine: add a linear regression head on the bottleneck MLP's features that corrects the soft-argmax path
            by an offset per frame (reaches beyond the map's edge and between cell centres).
    """

    features: int
    mlp_width: int
    heatmap_std_cells: float = 2.0
    softargmax_beta: float = 100.0
    prior_bias: bool = False
    label_std_cells: float = 0.0
    refine: bool = False

    def __post_init__(self) -> None:
        _check(
            self,
            "pathnet",
            positive=("features", "mlp_width", "heatmap_std_cells", "softargmax_beta"),
            non_negative=("label_std_cells",),
        )


@dataclass(frozen=True)
class PoseNetConfig:
    """PoseNet: per-frame linear encoders, a GRU over the history, an autoregressive GRU-cell decoder.

    Attributes:
        mlp_width: width of the pose and root encoders (authors: 1024).
        gru_width: hidden width of the GRU encoder and GRU-cell decoder (authors: 5120).
    """

    mlp_width: int
    gru_width: int

    def __post_init__(self) -> None:
        _check(self, "posenet", positive=("mlp_width", "gru_width"))


@dataclass(frozen=True)
class TransformerConfig:
    """The pose transformer (TR): an encoder over history-frame tokens and one query token per future frame.

    Attributes:
        width: token width.
        heads: attention heads (must divide `width`).
        layers: encoder layers.
        ff_width: hidden width of each layer's feed-forward block.
        dropout: dropout in training.
    """

    width: int
    heads: int
    layers: int
    ff_width: int
    dropout: float = 0.1

    def __post_init__(self) -> None:
        _check(self, "transformer", positive=("width", "heads", "layers", "ff_width"), non_negative=("dropout",))
        if self.width % self.heads or self.dropout >= 1:
            msg = f"transformer: heads ({self.heads}) must divide width ({self.width}) and dropout be < 1"
            raise ModelError(msg)


@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (the authors' code; the paper's values are in docs/models.md).

    Attributes:
        traj: L_traj, the MSE of the soft-argmax path.
        final: L_final, the MSE of the last path position.
        map: L_map, the heatmap BCE (times `bce_scale`); 0 is the "without the map loss" ablation.
        bce_scale: the BCE's `weight` (a scale, as torch's BCELoss applies it; authors: 40).
        collision: L_col, mean of |local map| x predicted heatmaps; 0 is the "without L_col" ablation.
        pose: L_pose, the MSE of every joint in the actor frame.
        distance: L_traj and L_final as the mean Euclidean distance of the path's positions (metres), the
            paper's ||.||_2, instead of the code's MSE (metres^2), which weights each frame by its error squared
            and so the far frames most.
    """

    traj: float = 1.0
    final: float = 1.0
    map: float = 1.0
    bce_scale: float = 40.0
    collision: float = 1.0
    pose: float = 1.0
    distance: bool = False

    def __post_init__(self) -> None:
        _check(self, "loss", non_negative=tuple(f.name for f in fields(self)))


@dataclass(frozen=True)
class TrainConfig:
    """The training schedule: one Adam with a learning rate per network, StepLR decay.

    Attributes:
        epochs: passes over the training windows.
        batch_size: windows per step.
        lr_pathnet: PathNet's learning rate.
        lr_pose: the pose network's learning rate (PoseNet or TR).
        lr_step_epochs: StepLR step, epochs.
        lr_gamma: StepLR factor.
        seed: seed of the initial weights, the shuffling, dropout and augmentation.
        mirror: augment each training batch with mirror images (actor y -> -y of map, history and future
            together), half of the windows at random.
        rotate_deg: augment by rotating map, history and future together about the actor's origin by a uniform
            angle in [-rotate_deg, rotate_deg] degrees (0: off).
        patience: stop when the validation path error has not improved for this many epochs and keep the best
            epoch's weights (0: train every epoch, keep the last).
    """

    epochs: int
    batch_size: int
    lr_pathnet: float
    lr_pose: float
    lr_step_epochs: int
    lr_gamma: float
    seed: int = 0
    mirror: bool = False
    rotate_deg: float = 0.0
    patience: int = 0

    def __post_init__(self) -> None:
        _check(
            self,
            "train",
            positive=("epochs", "batch_size", "lr_pathnet", "lr_pose", "lr_step_epochs", "lr_gamma"),
            non_negative=("seed", "rotate_deg", "patience"),
        )


@dataclass(frozen=True)
class ModelConfig:
    """Everything a reference model's training needs besides the data.

    Attributes:
        name: config name (the file stem of shipped configs).
        description: what it is for.
        pathnet: PathNet widths.
        posenet: PoseNet widths.
        transformer: TR widths.
        loss: loss weights.
        train: training schedule.
        map_variant: the local map the model sees in training and prediction (`partial`, `unknown`: the
            paper's ablations).
    """

    name: str
    description: str
    pathnet: PathNetConfig
    posenet: PoseNetConfig
    transformer: TransformerConfig
    loss: LossWeights
    train: TrainConfig
    map_variant: MapVariant = MapVariant.FULL

    def to_json(self) -> dict[str, Any]:
        """The config as a config file's content (JSON-able)."""
        doc: dict[str, Any] = {"format": CONFIG_FORMAT, "format_version": FORMAT_VERSION}
        doc.update(asdict(self))
        doc["map_variant"] = self.map_variant.value
        return doc


_SECTIONS: Final = {
    "pathnet": PathNetConfig,
    "posenet": PoseNetConfig,
    "transformer": TransformerConfig,
    "loss": LossWeights,
    "train": TrainConfig,
}
_TOP_LEVEL: Final = frozenset({"format", "format_version", "extends", "name", "description", "map_variant", *_SECTIONS})


def _section(cls: type[Any], doc: Any, where: str) -> Any:
    if not isinstance(doc, dict):
        msg = f"{where}: must be an object"
        raise ModelError(msg)
    known = [f.name for f in fields(cls)]
    if unknown := sorted(set(doc) - set(known)):
        msg = f"{where}.{unknown[0]}: unknown field (known: {', '.join(known)})"
        raise ModelError(msg)
    try:
        return cls(**doc)
    except TypeError as err:
        missing = [f.name for f in fields(cls) if f.name not in doc]
        msg = f"{where}: missing field '{missing[0] if missing else '?'}'"
        raise ModelError(msg) from err


def config_from_json(doc: Any, where: str = "config") -> ModelConfig:
    """Build a config from a complete config document (no `extends`).

    Raises:
        ModelError: wrong format, unknown or missing fields, bad values.
    """
    if not isinstance(doc, dict) or doc.get("format") != CONFIG_FORMAT:
        msg = f"{where}: field 'format' must be '{CONFIG_FORMAT}'"
        raise ModelError(msg)
    if doc.get("format_version") != FORMAT_VERSION:
        msg = f"{where}: format_version {doc.get('format_version')!r} is not supported (this realim reads 1)"
        raise ModelError(msg)
    if unknown := sorted(set(doc) - _TOP_LEVEL):
        msg = f"{where}: unknown field '{unknown[0]}'"
        raise ModelError(msg)
    for key in ("name", *_SECTIONS):
        if key not in doc:
            msg = f"{where}: missing field '{key}'"
            raise ModelError(msg)
    try:
        variant = MapVariant(doc.get("map_variant", MapVariant.FULL.value))
    except ValueError as err:
        msg = f"{where}.map_variant: must be one of {', '.join(v.value for v in MapVariant)}"
        raise ModelError(msg) from err
    return ModelConfig(
        name=str(doc["name"]),
        description=str(doc.get("description", "")),
        map_variant=variant,
        **{key: _section(cls, doc[key], f"{where}.{key}") for key, cls in _SECTIONS.items()},
    )


def builtin_configs() -> list[str]:
    """Names of the configs shipped with realim."""
    return shipped_names("realim.models.configs")


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """`base` with `override`'s fields replacing its own, sections merged field by field."""
    out = dict(base)
    for key, value in override.items():
        out[key] = _merge(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
    return out


def _document(name_or_path: str, seen: tuple[str, ...] = ()) -> tuple[dict[str, Any], str]:
    """The complete document of a shipped config or a config file, `extends` resolved; and where it is."""
    try:
        doc, where = read_shipped_or_file(name_or_path, "realim.models.configs", "model config")
    except FormatError as err:
        raise ModelError(str(err)) from err
    if not isinstance(doc, dict):
        msg = f"{where}: a model config must be a JSON object"
        raise ModelError(msg)
    parent = doc.get("extends")
    if parent is None:
        return doc, where
    if not isinstance(parent, str) or parent in seen:
        msg = f"{where}: 'extends' must name another config, without cycles (got {parent!r})"
        raise ModelError(msg)
    base, _ = _document(parent, (*seen, name_or_path))
    return _merge(base, {k: v for k, v in doc.items() if k != "extends"}), where


def load_config(name_or_path: str | Path) -> ModelConfig:
    """A shipped config by name ("compact", "paper", "compact-no-collision", ...) or a config file by path.

    Raises:
        ModelError: unknown name, unreadable file, or an invalid config.
    """
    doc, where = _document(str(name_or_path))
    return config_from_json(doc, where)
