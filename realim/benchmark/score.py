"""Scoring a prediction file against a dataset split under a protocol: the numbers, their JSON, their table."""

from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from realim import __version__
from realim.benchmark.metrics import (
    IntervalMethod,
    Resampling,
    best_of_k,
    bootstrap_means,
    collides,
    horizon_errors,
    path_errors,
    percentile_interval,
    pose_errors,
    resampling,
)
from realim.benchmark.prediction import Prediction, read_prediction
from realim.benchmark.protocol import Protocol
from realim.benchmark.windows import WindowIndex, split_index
from realim.format.dataset import DatasetReader
from realim.format.maps import OccupancyGrid
from realim.format.skeleton import ROOT
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayInt, NDArrayStr

__all__ = [
    "LEVEL",
    "MM",
    "SEED",
    "CollisionRate",
    "GroupScore",
    "HorizonCI",
    "HorizonMM",
    "IntervalInfo",
    "Intervals",
    "MinK",
    "ScoreRecord",
    "Scorer",
    "Truth",
    "format_table",
    "horizon_ci",
    "interval_info",
    "load_truth",
    "score_file",
    "score_prediction",
    "truth_resampling",
]

MM = 1000.0
LEVEL = 0.95  # coverage of the reported intervals
SEED = 0  # bootstrap seed: the same file scores the same intervals

# Horizon label ("0.5s", ..., "mean3s") -> error in mm; None where no window has a value.
HorizonMM = dict[str, float | None]
# Horizon label -> [low, high] 95 % interval in mm; None where it cannot be computed.
HorizonCI = dict[str, list[float] | None]


class GroupScore(TypedDict):
    """The errors of a subset of the windows (one sequence, one building)."""

    windows: int
    path_mm: HorizonMM
    pose_mm: HorizonMM | None


class Intervals(TypedDict):
    """Interval of each horizon's mean error, of path and of pose."""

    path_mm: HorizonCI
    pose_mm: HorizonCI | None


class IntervalInfo(TypedDict):
    """How the intervals of a record were made (docs/protocol.md, Intervals)."""

    method: str  # IntervalMethod: "blocks", "sequences" or "windows"
    level: float
    rounds: int
    seed: int
    sequences: int  # sequences among the scored windows
    blocks: int  # blocks drawn per round (windows for "windows", sequences for "sequences")
    block_frames: int | None  # grid frames a block spans ("blocks" only)
    block_windows: int | None  # windows in the longest block ("blocks" only)
    note: str  # what the interval does and does not cover, in one sentence


class CollisionRate(TypedDict):
    """Share of windows whose root path crosses an occupied cell, of the prediction and of the truth."""

    prediction: float
    ground_truth: float


class MinK(TypedDict):
    """Best-of-K and probability-weighted errors of a file with K samples per window."""

    k: int
    selection: str
    path_mm: HorizonMM
    weighted_path_mm: HorizonMM
    final_displacement_mm: float
    pose_mm: HorizonMM | None
    weighted_pose_mm: HorizonMM | None


class Scorer(TypedDict):
    name: str
    version: str


class ScoreRecord(TypedDict):
    """What `realim score --json` writes and the benchmark server stores: schemas/score.schema.json."""

    protocol: str
    protocol_sha256: str
    split: str | None
    set: str | None
    windows: int
    path_mm: HorizonMM
    pose_mm: HorizonMM | None
    method: str | None
    oracle: bool
    dataset: dict[str, Any] | None
    interpolated_windows: int
    ci95: Intervals
    ci95_windows: Intervals
    intervals: IntervalInfo
    final_displacement_mm: float | None
    average_displacement_mm: float | None
    collision_rate: CollisionRate
    min_k: MinK | None
    per_sequence: dict[str, GroupScore]
    per_building: dict[str, GroupScore]
    scorer: Scorer


@dataclass(frozen=True)
class Truth:
    """What scoring needs of the scored set, in window order.

    Attributes:
        index: the window index.
        history: (W, H, 18, 3) float32 history in `map`, metres.
        future: (W, F, 18, 3) float32 true future in `map`, metres.
        interpolated: (W,) True where a window holds interpolated frames.
        grids: the global map of each sequence, by sequence index.
        buildings: the building of each sequence, by sequence index.
        seq_of_window: (W,) sequence index of each window.
    """

    index: WindowIndex
    history: NDArrayF32
    future: NDArrayF32
    interpolated: NDArrayBool
    grids: tuple[OccupancyGrid, ...]
    buildings: tuple[str, ...]
    seq_of_window: NDArrayInt


def load_truth(dataset: DatasetReader, split: str, set_name: str, protocol: Protocol) -> Truth:
    """Ground truth of one set of a split."""
    index = split_index(dataset, split, set_name, protocol)
    windows, interpolated = index.joints()
    readers = [dataset.sequence(s) for s in index.sequence_ids]
    seq_of_window = np.repeat(np.arange(len(readers)), np.diff(index.offsets))
    return Truth(
        index=index,
        history=windows[:, : protocol.history],
        future=windows[:, protocol.history :],
        interpolated=interpolated,
        grids=tuple(r.grid for r in readers),
        buildings=tuple(r.meta.building for r in readers),
        seq_of_window=seq_of_window,
    )


def _label_means(per_window: NDArrayF64, labels: tuple[str, ...]) -> HorizonMM:
    """Mean over windows per horizon column, in mm; None where no window has a value."""
    out: HorizonMM = {}
    for k, label in enumerate(labels):
        col = per_window[:, k]
        col = col[np.isfinite(col)]
        out[label] = round(float(col.mean()) * MM, 3) if col.size else None
    return out


def _collision_rate(truth: Truth, roots_xy: NDArrayF64) -> float:
    start = truth.history[:, -1, ROOT, :2].astype(np.float64)
    hits = np.zeros(roots_xy.shape[0], dtype=bool)
    for s, grid in enumerate(truth.grids):
        sel = truth.seq_of_window == s
        hits[sel] = collides(grid, start[sel], roots_xy[sel])
    return round(float(hits.mean()), 6) if hits.size else 0.0


def _breakdown(
    truth: Truth, path_h: NDArrayF64, pose_h: NDArrayF64 | None, labels: tuple[str, ...]
) -> tuple[dict[str, GroupScore], dict[str, GroupScore]]:
    """Errors per sequence and per building (sorted by name)."""
    by_seq: dict[str, GroupScore] = {}
    by_building: dict[str, list[int]] = {}
    for s, seq_id in enumerate(truth.index.sequence_ids):
        sel = np.flatnonzero(truth.seq_of_window == s)
        by_building.setdefault(truth.buildings[s], []).extend(sel.tolist())
        by_seq[seq_id] = _group(sel, path_h, pose_h, labels)
    per_building = {
        b: _group(np.array(sel, dtype=np.int64), path_h, pose_h, labels) for b, sel in sorted(by_building.items())
    }
    return by_seq, per_building


def _group(sel: NDArrayInt, path_h: NDArrayF64, pose_h: NDArrayF64 | None, labels: tuple[str, ...]) -> GroupScore:
    return {
        "windows": int(sel.size),
        "path_mm": _label_means(path_h[sel], labels),
        "pose_mm": None if pose_h is None else _label_means(pose_h[sel], labels),
    }


def score_prediction(
    pred: Prediction,
    truth: Truth,
    protocol: Protocol,
    *,
    bootstrap_rounds: int = 1000,
    interval_method: IntervalMethod | None = None,
) -> ScoreRecord:
    """Every metric of a prediction against the truth, in the JSON shape the server stores.

    Top level: `protocol`, `split`, `set`, `windows`, then `path_mm` and `pose_mm` (horizon label -> mm;
    `pose_mm` is None for path-only data or forecasts), then the other metrics under keys of their own.

    Args:
        pred: the validated prediction, rows in the truth's window order.
        truth: the scored set.
        protocol: the protocol scored.
        bootstrap_rounds: resamples of the 95 % intervals.
        interval_method: what `ci95` resamples; None picks by the number of sequences (`truth_resampling`).
            `ci95_windows` always resamples single windows.
    """
    horizons = (*protocol.horizons, *protocol.means)
    labels = protocol.labels
    path_f = path_errors(pred.joints, truth.future, protocol.path_dims)
    path_h = horizon_errors(path_f, horizons)
    pose_f = pose_errors(pred.joints, truth.future)
    pose_h = horizon_errors(pose_f, horizons)
    has_pose = bool(np.isfinite(pose_h).any()) and not pred.path_only
    pose_h_or_none = pose_h if has_pose else None
    per_sequence, per_building = _breakdown(truth, path_h, pose_h_or_none, labels)
    design = truth_resampling(pred.window_ids, truth, protocol, interval_method)
    windows_design = truth_resampling(pred.window_ids, truth, protocol, IntervalMethod.WINDOWS)
    return {
        "protocol": protocol.name,
        "protocol_sha256": protocol.sha256,
        "split": pred.metadata.get("split"),
        "set": pred.metadata.get("set"),
        "windows": int(path_f.shape[0]),
        "path_mm": _label_means(path_h, labels),
        "pose_mm": _label_means(pose_h, labels) if has_pose else None,
        "method": pred.metadata.get("method"),
        "oracle": bool(pred.metadata.get("oracle", False)),
        "dataset": pred.metadata.get("dataset"),
        "interpolated_windows": int(truth.interpolated.sum()),
        "ci95": _ci(path_h, pose_h_or_none, labels, design, bootstrap_rounds),
        "ci95_windows": _ci(path_h, pose_h_or_none, labels, windows_design, bootstrap_rounds),
        "intervals": interval_info(design, bootstrap_rounds),
        "final_displacement_mm": round(float(np.mean(path_f[:, -1])) * MM, 3) if path_f.size else None,
        "average_displacement_mm": round(float(np.mean(path_f)) * MM, 3) if path_f.size else None,
        "collision_rate": {
            "prediction": _collision_rate(truth, pred.joints[:, :, ROOT, :2].astype(np.float64)),
            "ground_truth": _collision_rate(truth, truth.future[:, :, ROOT, :2].astype(np.float64)),
        },
        "min_k": _min_k(pred, truth, protocol, horizons, labels, has_pose),
        "per_sequence": per_sequence,
        "per_building": per_building,
        "scorer": {"name": "realim", "version": __version__},
    }


def truth_resampling(
    window_ids: NDArrayStr, truth: Truth, protocol: Protocol, method: IntervalMethod | None = None
) -> Resampling:
    """The bootstrap design of the scored windows: sequences from the truth, start frames from the window ids.

    Args:
        window_ids: (W,) ids "<sequence id>.<start frame>" in the truth's window order (a validated prediction's).
        truth: the scored set.
        protocol: gives the window length.
        method: None picks `sequences` for at least MIN_CLUSTER_SEQUENCES sequences, else `blocks`.
    """
    start_frame = np.char.rpartition(window_ids.astype(str), ".")[:, 2].astype(np.int64)
    return resampling(truth.seq_of_window, start_frame, window_frames=protocol.window, method=method)


def interval_info(design: Resampling, rounds: int, *, level: float = LEVEL, seed: int = SEED) -> IntervalInfo:
    """The record of how intervals over `design` were drawn, with a sentence on what they cover."""
    sequences = int((design.window_counts > 0).sum())
    plural = "s" if sequences != 1 else ""
    if design.method is IntervalMethod.BLOCKS:
        note = (
            f"{design.units} circular blocks of {design.block_frames} frames resampled within {sequences} "
            f"sequence{plural}: the spread of errors along these recordings, not of other recordings (actors, "
            "buildings), which few test sequences cannot measure"
        )
    elif design.method is IntervalMethod.SEQUENCES:
        note = f"{sequences} whole sequences resampled: the spread of errors across recordings"
    else:
        note = "single windows resampled as if independent: optimistic, neighbouring windows share 29 of 30 frames"
    blocks = design.method is IntervalMethod.BLOCKS
    return {
        "method": design.method.value,
        "level": level,
        "rounds": rounds,
        "seed": seed,
        "sequences": sequences,
        "blocks": design.units,
        "block_frames": design.block_frames,
        "block_windows": max(design.block_windows) if blocks and design.block_windows else None,
        "note": note,
    }


def _ci(
    path_h: NDArrayF64, pose_h: NDArrayF64 | None, labels: tuple[str, ...], design: Resampling, rounds: int
) -> Intervals:
    """95 % bootstrap intervals of path and pose at each horizon, in mm (one set of resamples for both)."""
    columns = path_h if pose_h is None else np.concatenate([path_h, pose_h], axis=1)
    means = bootstrap_means(columns, design, rounds=rounds, seed=SEED)
    bounds = percentile_interval(means, LEVEL, units=design.units) * MM
    h = len(labels)
    return {
        "path_mm": horizon_ci(bounds[:h], labels),
        "pose_mm": None if pose_h is None else horizon_ci(bounds[h:], labels),
    }


def horizon_ci(bounds_mm: NDArrayF64, labels: tuple[str, ...]) -> HorizonCI:
    """Horizon label -> [low, high] in mm, rounded to micrometres; None where a bound is missing.

    Args:
        bounds_mm: (H, 2) bounds, mm.
        labels: the H horizon labels.
    """
    return {lab: [round(float(b[0]), 3), round(float(b[1]), 3)] if np.isfinite(b).all() else None
            for lab, b in zip(labels, bounds_mm, strict=True)}  # fmt: skip


def _min_k(
    pred: Prediction,
    truth: Truth,
    protocol: Protocol,
    horizons: tuple[Any, ...],
    labels: tuple[str, ...],
    has_pose: bool,
) -> MinK | None:
    """Best-of-K (sample with the lowest average path error) and probability-weighted errors."""
    if pred.samples is None or pred.prob is None:
        return None
    future = truth.future[:, None]
    path_k = path_errors(pred.samples, future, protocol.path_dims)  # (W, K, F)
    pose_k = pose_errors(pred.samples, future)
    best = best_of_k(path_k)
    rows = np.arange(best.size)
    weights = pred.prob.astype(np.float64)[:, :, None]
    out: MinK = {
        "k": int(pred.samples.shape[1]),
        "selection": "sample with the lowest mean path error over all future frames",
        "path_mm": _label_means(horizon_errors(path_k[rows, best], horizons), labels),
        "weighted_path_mm": _label_means(horizon_errors((weights * path_k).sum(1), horizons), labels),
        "final_displacement_mm": round(float(np.min(path_k[:, :, -1], axis=1).mean()) * MM, 3),
        "pose_mm": None,
        "weighted_pose_mm": None,
    }
    if has_pose:
        out["pose_mm"] = _label_means(horizon_errors(pose_k[rows, best], horizons), labels)
        out["weighted_pose_mm"] = _label_means(horizon_errors((weights * pose_k).sum(1), horizons), labels)
    return out


def score_file(path: Path, dataset: DatasetReader, split: str, set_name: str, protocol: Protocol) -> ScoreRecord:
    """Validate and score one prediction file (the whole of `realim score`, less the printing).

    Raises:
        SubmissionError: the file fails validation.
    """
    truth = load_truth(dataset, split, set_name, protocol)
    pred = read_prediction(
        path, protocol=protocol, expected_ids=truth.index.window_ids(), split=split, set_name=set_name
    )
    return score_prediction(pred, truth, protocol)


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def format_table(result: ScoreRecord) -> str:
    """The result laid out like the paper's Table II: one row for path, one for pose, a column per horizon."""
    labels = list(result["path_mm"])
    width = max(8, *(len(lab) + 2 for lab in labels))
    head = f"{'':<12}" + "".join(f"{lab:>{width}}" for lab in labels)
    lines = [
        f"{result['method']} | protocol {result['protocol']} | split {result['split']}/{result['set']} | "
        f"{result['windows']} windows" + (" | ORACLE (ground truth)" if result["oracle"] else ""),
        head,
        "-" * len(head),
    ]
    rows = (
        ("path (mm)", result["path_mm"], result["ci95"]["path_mm"]),
        ("pose (mm)", result["pose_mm"], result["ci95"]["pose_mm"]),
    )
    for name, means, ci in rows:
        values = means or dict.fromkeys(labels)
        lines.append(f"{name:<12}" + "".join(f"{_fmt(values[lab]):>{width}}" for lab in labels))
        if ci:
            half = [None if (b := ci[lab]) is None else (b[1] - b[0]) / 2 for lab in labels]
            lines.append(f"{'  95% CI +-':<12}" + "".join(f"{_fmt(h):>{width}}" for h in half))
    cr = result["collision_rate"]
    lines.append(
        f"final displacement {_fmt(result['final_displacement_mm'])} mm | collision rate {cr['prediction']:.1%} "
        f"(ground truth {cr['ground_truth']:.1%})"
    )
    if result["min_k"]:
        mk = result["min_k"]
        lines.append(f"best of {mk['k']}: path " + " ".join(f"{lab} {_fmt(mk['path_mm'][lab])}" for lab in labels))
    last = labels[-1]
    per_building = result["per_building"]
    if len(per_building) > 1:
        lines.append(
            f"per building ({last}, path / pose mm): "
            + ", ".join(
                f"{b} {_fmt(g['path_mm'][last])} / {_fmt(g['pose_mm'][last] if g['pose_mm'] else None)}"
                for b, g in per_building.items()
            )
        )
    info = result["intervals"]
    lines.append(f"95% intervals by {info['method']}: {info['note']}")
    return "\n".join(lines)
