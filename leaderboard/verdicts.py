"""Paired verdicts between submissions of a phase: better, worse or not distinguishable at 95 %.

The worker keeps each scored file's per-window errors on each half (`realim.benchmark.compare.window_errors`,
W x H floats) in the store, under `errors/`, so two submissions are compared without reading their files or
the truth again. A verdict is `compare_errors` of the two on the public half: the interval of the mean
difference of path error at the protocol's last mean, paired window by window.
"""

import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from realim.benchmark.compare import WindowErrors, compare_errors, distinguishable, window_errors
from realim.benchmark.hidden import Half, restrict_prediction, subset_truth
from realim.benchmark.metrics import IntervalMethod, Resampling
from realim.benchmark.prediction import Prediction
from realim.leaderboard.phaseset import PhaseSet

__all__ = ["MarkCache", "Standing", "errors_path", "half_errors", "load_errors", "save_errors", "standing"]


def errors_path(store_root: Path, phase_id: int, sha256: str, half: Half) -> Path:
    """Where a file's per-window errors on a half of a phase lie (whether or not they are stored)."""
    return store_root / "errors" / f"{phase_id}-{sha256}-{half.value}.npz"


def half_errors(pred: Prediction, ps: PhaseSet) -> dict[Half, WindowErrors]:
    """A validated prediction's per-window errors on each half (a phase without halves: all of it is public)."""
    if ps.halves is None:
        return {Half.PUBLIC: window_errors(pred, ps.truth, ps.protocol)}
    half_of_seq = np.array([ps.halves.half_of(s) for s in ps.truth.index.sequence_ids], dtype=object)
    out: dict[Half, WindowErrors] = {}
    for half in Half:
        keep = half_of_seq[ps.truth.seq_of_window] == half
        if keep.any():
            sub = subset_truth(ps.truth, keep)
            out[half] = window_errors(restrict_prediction(pred, sub.index.window_ids()), sub, ps.protocol)
    return out


def save_errors(path: Path, errors: WindowErrors) -> None:
    """Write a file's errors (aside, then renamed, so a reader never sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{uuid.uuid4().hex}.npz")
    d = errors.design
    with tmp.open("wb") as f:
        np.savez(f, method=np.array(errors.method or ""), labels=np.array(errors.labels),
                 window_ids=errors.window_ids, path_m=errors.path_m,
                 pose_m=np.empty((0, 0)) if errors.pose_m is None else errors.pose_m,
                 design_method=np.array(d.method.value), seq_of_window=d.seq_of_window,
                 block_windows=np.array(d.block_windows, dtype=np.int64),
                 block_frames=np.array(-1 if d.block_frames is None else d.block_frames))  # fmt: skip
    tmp.replace(path)


def load_errors(path: Path) -> WindowErrors | None:
    """A file's errors as `save_errors` wrote them; None when none are stored (scored before they were kept)."""
    if not path.is_file():
        return None
    with np.load(path) as z:
        frames = int(z["block_frames"])
        design = Resampling(method=IntervalMethod(str(z["design_method"])), seq_of_window=z["seq_of_window"],
                            block_windows=tuple(int(v) for v in z["block_windows"]),
                            block_frames=None if frames < 0 else frames)  # fmt: skip
        pose = z["pose_m"]
        return WindowErrors(method=str(z["method"]) or None, labels=tuple(str(v) for v in z["labels"]),
                            window_ids=z["window_ids"], path_m=z["path_m"], pose_m=pose if pose.size else None,
                            design=design)  # fmt: skip


@dataclass(frozen=True)
class Standing:
    """A submission against another on the public half (path error at the protocol's last mean).

    Attributes:
        verdict: "better", "worse" or "not distinguishable" (at 95 %).
        label: the horizon compared ("mean3s").
        difference_mm: mean of this minus the other, mm (negative: this one's errors are lower).
        ci95_mm: the 95 % interval of that difference, mm.
    """

    verdict: str
    label: str
    difference_mm: float
    ci95_mm: tuple[float, float]


def standing(a: WindowErrors, b: WindowErrors) -> Standing | None:
    """How A stands against B; None when the comparison has no primary figure."""
    record = compare_errors(a, b)
    row = record["path_mm"][record["primary"]["label"]]
    if row is None:
        return None
    return Standing(verdict=row["verdict"], label=record["primary"]["label"], difference_mm=row["difference_mm"],
                    ci95_mm=(row["ci95"][0], row["ci95"][1]))  # fmt: skip


class MarkCache:
    """Which rows of a board's first page are not distinguishable from the row above, computed once per page
    content (its submissions and their figures), so the board reads it from memory between scorings."""

    def __init__(self) -> None:
        self._marks: dict[int, tuple[tuple[object, ...], frozenset[int]]] = {}  # per phase: its latest page
        self._lock = threading.Lock()

    def marks(self, phase_id: int, key: tuple[object, ...], paths: Callable[[], list[Path]]) -> frozenset[int]:
        """Indices i (>= 1) of the rows whose errors are not distinguishable from those of row i - 1.

        Args:
            phase_id: the board's phase (one page is kept per phase).
            key: what identifies the page's content (it is recomputed when the key changes).
            paths: gives the rows' error files in board order (called only when the key is new).
        """
        with self._lock:
            cached = self._marks.get(phase_id)
        if cached is not None and cached[0] == key:
            return cached[1]
        errors = [load_errors(p) for p in paths()]
        out = set()
        for i in range(1, len(errors)):
            above, here = errors[i - 1], errors[i]
            if above is not None and here is not None and not distinguishable(compare_errors(here, above)):
                out.add(i)
        found = frozenset(out)
        with self._lock:
            self._marks[phase_id] = (key, found)
        return found
