"""Forecast overlays: prediction files checked against a dataset's windows, with per-window, per-horizon errors.

Each file goes through the validator `realim score` uses (`read_prediction` against the window ids of the
split's set), so a file made for another dataset, split, set or protocol is refused before anything is shown.
"""

from collections import Counter
from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path

import numpy as np

from realim.benchmark.metrics import horizon_errors, path_errors, pose_errors
from realim.benchmark.prediction import read_prediction
from realim.benchmark.protocol import Protocol
from realim.benchmark.score import MM, load_truth
from realim.benchmark.windows import WindowIndex
from realim.format.dataset import DatasetReader
from realim.typing import NDArrayF32, NDArrayF64, NDArrayInt, NDArrayStr

__all__ = ["ForecastFile", "Forecasts", "Metric", "horizon_table", "load_forecasts", "rank_windows"]


@unique
class Metric(StrEnum):
    """Which error ranks windows."""

    PATH = "path"
    POSE = "pose"


@dataclass(frozen=True)
class ForecastFile:
    """One prediction file, rows in the dataset's window order.

    Attributes:
        label: name shown in the panel (the method, or the file name where methods repeat).
        path: the file.
        joints: (W, F, 18, 3) float32 forecasts in `map`, metres.
        path_mm: (W, L) root path error at each reported horizon, mm.
        pose_mm: (W, L) pose error (MPJPE) at each reported horizon, mm, or None for path-only files.
    """

    label: str
    path: Path
    joints: NDArrayF32
    path_mm: NDArrayF64
    pose_mm: NDArrayF64 | None

    def errors(self, metric: Metric) -> NDArrayF64 | None:
        """(W, L) errors of a metric, mm (None where the file has no pose)."""
        return self.path_mm if metric is Metric.PATH else self.pose_mm


@dataclass(frozen=True)
class Forecasts:
    """The windows of a split's set, their truth, and every prediction file's forecasts of them.

    Attributes:
        protocol: the protocol the windows follow.
        labels: the reported horizon labels ("0.5s", ..., "mean3s").
        window_ids: (W,) window ids.
        sequence_ids: ids of the set's sequences.
        seq_of_window: (W,) index into `sequence_ids` of each window.
        present_s: (W,) stamp of each window's last history frame, seconds since the epoch.
        history: (W, H, 18, 3) float32 observed history in `map`, metres.
        future: (W, F, 18, 3) float32 true future in `map`, metres.
        files: the prediction files, in the order given.
        index: the windows' index (their sequences' tracks on the protocol grid).
    """

    protocol: Protocol
    labels: tuple[str, ...]
    window_ids: NDArrayStr
    sequence_ids: tuple[str, ...]
    seq_of_window: NDArrayInt
    present_s: NDArrayF64
    history: NDArrayF32
    future: NDArrayF32
    files: tuple[ForecastFile, ...]
    index: WindowIndex

    def windows_of(self, sequence_id: str) -> NDArrayInt:
        """Indices of a sequence's windows in time order (empty if the set does not hold it)."""
        if sequence_id not in self.sequence_ids:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(self.seq_of_window == self.sequence_ids.index(sequence_id))

    def window_at(self, windows: NDArrayInt, stamp_s: float) -> int | None:
        """The window among `windows` (time-ordered) whose present is the latest at or before a stamp."""
        if windows.size == 0:
            return None
        k = int(np.searchsorted(self.present_s[windows], stamp_s, side="right")) - 1
        return int(windows[max(k, 0)])


def _labels(methods: list[str], paths: list[Path]) -> list[str]:
    """Methods as labels, made unique with the file name where two files share a method."""
    counts = Counter(methods)
    return [m if counts[m] == 1 else f"{m} ({p.name})" for m, p in zip(methods, paths, strict=True)]


def load_forecasts(
    dataset: DatasetReader, paths: list[Path], *, split: str, set_name: str, protocol: Protocol
) -> Forecasts:
    """Validate prediction files against a set's windows and compute their errors.

    Args:
        dataset: the dataset the files forecast.
        paths: prediction files (.npz), any number (none gives the windows and truth only).
        split: split name or split file.
        set_name: the set the files forecast ("test").
        protocol: the protocol the files follow.

    Raises:
        SubmissionError: a file fails validation (missing, malformed, or for other windows).
        FormatError, ProtocolError: the split or set does not exist in the dataset.
    """
    truth = load_truth(dataset, split, set_name, protocol)
    index = truth.index
    ids = index.window_ids()
    horizons = (*protocol.horizons, *protocol.means)
    preds = [read_prediction(p, protocol=protocol, expected_ids=ids, split=split, set_name=set_name) for p in paths]
    files = []
    for label, path, pred in zip(_labels([str(p.metadata["method"]) for p in preds], paths), paths, preds,
                                 strict=True):  # fmt: skip
        path_mm = horizon_errors(path_errors(pred.joints, truth.future, protocol.path_dims), horizons) * MM
        pose_mm = horizon_errors(pose_errors(pred.joints, truth.future), horizons) * MM
        has_pose = not pred.path_only and bool(np.isfinite(pose_mm).any())
        files.append(ForecastFile(label, path, pred.joints, path_mm, pose_mm if has_pose else None))
    seq, start = index.locate(np.arange(len(index)))
    present = np.array(
        [index.tracks[s].t[f + protocol.history - 1] for s, f in zip(seq, start, strict=True)], dtype=np.float64
    )
    return Forecasts(
        protocol=protocol,
        labels=protocol.labels,
        window_ids=ids,
        sequence_ids=index.sequence_ids,
        seq_of_window=truth.seq_of_window,
        present_s=present,
        history=truth.history,
        future=truth.future,
        files=tuple(files),
        index=index,
    )


def rank_windows(errors_mm: NDArrayF64, windows: NDArrayInt, column: int) -> NDArrayInt:
    """Windows ordered worst first by one horizon's error; windows without a value go last, in time order.

    Args:
        errors_mm: (W, L) errors of every window, mm.
        windows: indices of the windows to order.
        column: which horizon (index into the labels).

    Returns:
        The same indices, reordered.
    """
    values = errors_mm[windows, column]
    order = np.argsort(np.where(np.isfinite(values), -values, np.inf), kind="stable")
    return windows[order]


def horizon_table(forecasts: Forecasts, window: int) -> str:
    """Markdown table of each file's path and pose errors at every horizon of one window, mm."""
    head = "| file | metric | " + " | ".join(forecasts.labels) + " |"
    rule = "|---|---|" + "---:|" * len(forecasts.labels)
    rows = [head, rule]
    for f in forecasts.files:
        for metric in Metric:
            errors = f.errors(metric)
            cells = ["n/a"] * len(forecasts.labels) if errors is None else [
                "n/a" if not np.isfinite(v) else f"{v:.0f}" for v in errors[window]]  # fmt: skip
            rows.append(f"| {f.label} | {metric} | " + " | ".join(cells) + " |")
    return "\n".join(rows)
