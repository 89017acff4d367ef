"""Paired comparison of two forecasts on the same windows: mean differences, block intervals, p-values.

Both forecasts are scored on the same windows, so the comparison works on the per-window differences of their
errors: what the two methods have in common (a hard turn, a fast walker) cancels, and the interval of the mean
difference is far narrower than the two intervals of the means side by side. The differences are resampled
like the score's intervals (`realim.benchmark.metrics.resampling`: circular blocks within sequences, or whole
sequences); the p-value refers the difference over its bootstrap spread to Student's t, built like the interval,
so the two agree except at the boundary of a skewed bootstrap distribution. The verdict follows the interval.
"""

from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from realim import __version__
from realim.benchmark.hidden import dataset_record
from realim.benchmark.metrics import (
    IntervalMethod,
    Resampling,
    bootstrap_means,
    bootstrap_p_value,
    holm,
    horizon_errors,
    path_errors,
    percentile_interval,
    pose_errors,
)
from realim.benchmark.prediction import Prediction, read_prediction
from realim.benchmark.protocol import Protocol
from realim.benchmark.score import (
    LEVEL,
    MM,
    SEED,
    IntervalInfo,
    Scorer,
    Truth,
    interval_info,
    load_truth,
    truth_resampling,
)
from realim.errors import SubmissionError
from realim.format.dataset import DatasetReader
from realim.typing import NDArrayF64, NDArrayStr

__all__ = [
    "COMPARE_ROUNDS",
    "TIE_M",
    "ComparisonRecord",
    "HorizonDifference",
    "Primary",
    "Side",
    "Verdict",
    "WindowErrors",
    "compare_errors",
    "compare_files",
    "compare_predictions",
    "distinguishable",
    "format_comparison",
    "window_errors",
]

COMPARE_ROUNDS = 2000  # resamples: the interval's 2.5 % tails rest on about 50 of them
# Per-window differences within this are ties (zero): float32 joints 100 m from the map origin resolve 8 um, so
# two methods carrying the same pose differ by rounding alone, and that must not read as a real difference.
TIE_M = 1e-5


@unique
class Verdict(StrEnum):
    """How A stands against B at one horizon (lower error is better)."""

    BETTER = "better"
    WORSE = "worse"
    INDISTINGUISHABLE = "not distinguishable"


@dataclass(frozen=True)
class WindowErrors:
    """One forecast's error at every horizon of every scored window: what comparisons are made of.

    The server can keep these (W x H floats per submission) and compare any two submissions of a phase
    without reading their files again.

    Attributes:
        method: the forecast's method name (its metadata), if any.
        labels: the protocol's horizon labels, columns of the arrays.
        window_ids: (W,) window ids in the truth's order.
        path_m: (W, H) root path error per window and horizon, metres.
        pose_m: (W, H) pose error (MPJPE) per window and horizon, metres; None for path-only forecasts or data.
        design: how the windows are resampled.
    """

    method: str | None
    labels: tuple[str, ...]
    window_ids: NDArrayStr
    path_m: NDArrayF64
    pose_m: NDArrayF64 | None
    design: Resampling


def window_errors(
    pred: Prediction, truth: Truth, protocol: Protocol, *, interval_method: IntervalMethod | None = None
) -> WindowErrors:
    """Per-window errors of a validated prediction (rows in the truth's window order).

    Args:
        pred: the prediction (`read_prediction(..., expected_ids=truth.index.window_ids())`).
        truth: the scored set.
        protocol: the protocol scored.
        interval_method: what the bootstrap resamples; None picks by the number of sequences.
    """
    horizons = (*protocol.horizons, *protocol.means)
    path_h = horizon_errors(path_errors(pred.joints, truth.future, protocol.path_dims), horizons)
    pose_h = horizon_errors(pose_errors(pred.joints, truth.future), horizons)
    has_pose = bool(np.isfinite(pose_h).any()) and not pred.path_only
    return WindowErrors(
        method=pred.metadata.get("method"),
        labels=protocol.labels,
        window_ids=pred.window_ids,
        path_m=path_h,
        pose_m=pose_h if has_pose else None,
        design=truth_resampling(pred.window_ids, truth, protocol, interval_method),
    )


class HorizonDifference(TypedDict):
    """A minus B at one horizon, mm; negative means A's errors are lower."""

    a_mm: float
    b_mm: float
    difference_mm: float
    ci95: list[float]  # [low, high] of the mean difference
    p: float  # two-sided, "the mean difference is zero"
    p_holm: float  # Holm-adjusted over every horizon of path and pose
    verdict: str  # Verdict, from the interval (marginal, this horizon alone)


class Side(TypedDict):
    """One of the two compared forecasts."""

    file: str | None
    method: str | None


class Primary(TypedDict):
    """The one comparison the overall verdict rests on, fixed before looking: no choice among horizons."""

    metric: str  # "path_mm"
    label: str  # the protocol's last mean ("mean3s")


class ComparisonRecord(TypedDict):
    """What `realim compare --json` writes: schemas/compare.schema.json."""

    a: Side
    b: Side
    protocol: str
    protocol_sha256: str
    split: str | None
    set: str | None
    dataset: dict[str, Any] | None
    windows: int
    path_mm: dict[str, HorizonDifference | None]
    pose_mm: dict[str, HorizonDifference | None] | None
    primary: Primary
    verdict: str
    intervals: IntervalInfo
    scorer: Scorer


def _verdict(low: float, high: float) -> Verdict:
    if high < 0:
        return Verdict.BETTER
    if low > 0:
        return Verdict.WORSE
    return Verdict.INDISTINGUISHABLE


def compare_errors(
    a: WindowErrors, b: WindowErrors, *, rounds: int = COMPARE_ROUNDS, meta: dict[str, Any] | None = None
) -> ComparisonRecord:
    """Compare two forecasts' errors on the same windows: per horizon, A - B with its interval and p-value.

    Path and pose at every horizon are resampled together (the same blocks for every column), so their
    intervals are joint draws; per-window differences within TIE_M count as ties. The p-values are adjusted
    for testing all of them by Holm's method, and the overall verdict is the primary comparison's (path error
    at the protocol's last mean), a single test.

    Args:
        a: errors of forecast A.
        b: errors of forecast B, on the same windows in the same order.
        rounds: bootstrap resamples.
        meta: protocol, protocol_sha256, split, set, dataset and the two files' names (`a_file`, `b_file`).

    Raises:
        SubmissionError: the two were scored on different windows or horizons.
    """
    if a.labels != b.labels or not np.array_equal(a.window_ids, b.window_ids):
        msg = "the two forecasts were scored on different windows or horizons; score both against one set"
        raise SubmissionError(msg)
    meta = meta or {}
    kinds = [("path_mm", a.path_m, b.path_m)]
    if a.pose_m is not None and b.pose_m is not None:
        kinds.append(("pose_mm", a.pose_m, b.pose_m))
    diffs = np.concatenate([ea - eb for _, ea, eb in kinds], axis=1)
    diffs[np.abs(diffs) < TIE_M] = 0.0
    means = bootstrap_means(diffs, a.design, rounds=rounds, seed=SEED)
    bounds = percentile_interval(means, LEVEL, units=a.design.units) * MM
    known = np.isfinite(diffs)
    with np.errstate(invalid="ignore"):
        estimate = np.where(known, diffs, 0.0).sum(0) / known.sum(0)
    p = bootstrap_p_value(estimate, means, units=a.design.units)
    p_holm = holm(p)
    h = len(a.labels)
    out: dict[str, dict[str, HorizonDifference | None]] = {}
    for k, (kind, ea, eb) in enumerate(kinds):
        rows: dict[str, HorizonDifference | None] = {}
        for j, label in enumerate(a.labels):
            c = k * h + j
            rows_known = known[:, c]
            if not rows_known.any() or not np.isfinite(bounds[c]).all():
                rows[label] = None
                continue
            low, high = (float(v) for v in bounds[c])
            rows[label] = {
                "a_mm": round(float(ea[rows_known, j].mean()) * MM, 3),
                "b_mm": round(float(eb[rows_known, j].mean()) * MM, 3),
                "difference_mm": round(float(estimate[c]) * MM, 3),
                "ci95": [round(low, 3), round(high, 3)],
                "p": round(float(p[c]), 6),
                "p_holm": round(float(p_holm[c]), 6),
                "verdict": _verdict(low, high).value,
            }
        out[kind] = rows
    primary: Primary = {"metric": "path_mm", "label": a.labels[-1]}
    head = out["path_mm"][primary["label"]]
    return {
        "a": {"file": meta.get("a_file"), "method": a.method},
        "b": {"file": meta.get("b_file"), "method": b.method},
        "protocol": str(meta.get("protocol", "")),
        "protocol_sha256": str(meta.get("protocol_sha256", "")),
        "split": meta.get("split"),
        "set": meta.get("set"),
        "dataset": meta.get("dataset"),
        "windows": int(a.window_ids.size),
        "path_mm": out["path_mm"],
        "pose_mm": out.get("pose_mm"),
        "primary": primary,
        "verdict": head["verdict"] if head else Verdict.INDISTINGUISHABLE.value,
        "intervals": interval_info(a.design, rounds),
        "scorer": {"name": "realim", "version": __version__},
    }


def compare_predictions(
    pred_a: Prediction,
    pred_b: Prediction,
    truth: Truth,
    protocol: Protocol,
    *,
    rounds: int = COMPARE_ROUNDS,
    interval_method: IntervalMethod | None = None,
    files: tuple[str | None, str | None] = (None, None),
) -> ComparisonRecord:
    """Compare two validated predictions of the same set (the whole of `realim compare`, less reading files).

    Args:
        pred_a: forecast A, rows in the truth's window order.
        pred_b: forecast B, likewise.
        truth: the scored set.
        protocol: the protocol scored.
        rounds: bootstrap resamples.
        interval_method: what the bootstrap resamples; None picks by the number of sequences.
        files: names of the two files, for the record.

    Raises:
        SubmissionError: the two name different datasets or protocol versions, or cover different windows.
    """
    _check_same_source(pred_a, pred_b, files)
    meta = {
        "protocol": protocol.name,
        "protocol_sha256": protocol.sha256,
        "split": pred_a.metadata.get("split"),
        "set": pred_a.metadata.get("set"),
        "dataset": pred_a.metadata.get("dataset"),
        "a_file": files[0],
        "b_file": files[1],
    }
    errors_a = window_errors(pred_a, truth, protocol, interval_method=interval_method)
    errors_b = window_errors(pred_b, truth, protocol, interval_method=interval_method)
    return compare_errors(errors_a, errors_b, rounds=rounds, meta=meta)


def _check_same_source(pred_a: Prediction, pred_b: Prediction, files: tuple[str | None, str | None]) -> None:
    """Refuse two forecasts whose metadata names different datasets or protocol versions."""
    name_a, name_b = (f or label for f, label in zip(files, ("A", "B"), strict=True))
    for key, what in (("dataset", "dataset"), ("protocol_sha256", "protocol version (protocol_sha256)")):
        va, vb = pred_a.metadata.get(key), pred_b.metadata.get(key)
        if va is not None and vb is not None and va != vb:
            msg = f"{name_b}: made for {what} {vb!r}, {name_a} for {va!r}; compare forecasts of the same data"
            raise SubmissionError(msg)


def compare_files(
    path_a: Path,
    path_b: Path,
    dataset: DatasetReader,
    split: str,
    set_name: str,
    protocol: Protocol,
    *,
    rounds: int = COMPARE_ROUNDS,
    interval_method: IntervalMethod | None = None,
) -> ComparisonRecord:
    """Validate two prediction files against one set and compare them.

    Raises:
        SubmissionError: a file fails validation (another protocol, split, set or window list), names another
            dataset than `dataset`, or the two name different datasets or protocol versions.
    """
    truth = load_truth(dataset, split, set_name, protocol)
    ids = truth.index.window_ids()
    preds = [read_prediction(p, protocol=protocol, expected_ids=ids, split=split, set_name=set_name)
             for p in (path_a, path_b)]  # fmt: skip
    scored = dataset_record(dataset)
    for path, pred in zip((path_a, path_b), preds, strict=True):
        named = pred.metadata.get("dataset")
        if named is not None and any(named.get(k, scored[k]) != scored[k] for k in ("name", "version")):
            msg = f"{path}: made for dataset {named!r}, comparing on {scored!r}; predict again on this dataset"
            raise SubmissionError(msg)
    return compare_predictions(
        preds[0], preds[1], truth, protocol, rounds=rounds, interval_method=interval_method,
        files=(str(path_a), str(path_b)),
    )  # fmt: skip


def _rows(record: ComparisonRecord, metric: str) -> dict[str, HorizonDifference | None] | None:
    """The record's per-horizon rows of "path_mm" or "pose_mm"."""
    if metric == "path_mm":
        return record["path_mm"]
    if metric == "pose_mm":
        return record["pose_mm"]
    msg = f"no metric '{metric}' in a comparison record (path_mm, pose_mm)"
    raise ValueError(msg)


def distinguishable(record: ComparisonRecord, *, metric: str | None = None, label: str | None = None) -> bool:
    """Whether the comparison tells the two forecasts apart at 95 %: its interval of A - B leaves out zero.

    Args:
        record: a comparison record (`compare_errors`, `compare_files`, `realim compare --json`).
        metric: "path_mm" or "pose_mm"; None for the record's primary metric.
        label: a horizon label; None for the record's primary horizon. Asking for several horizons and
            keeping any that differ needs `p_holm` < 0.05 instead, or the error rate grows with the count.

    Returns:
        False where the record has no such comparison (path-only forecasts have no pose).

    Raises:
        ValueError: `metric` is neither "path_mm" nor "pose_mm".
    """
    rows = _rows(record, metric or record["primary"]["metric"])
    if rows is None:
        return False
    row = rows.get(label or record["primary"]["label"])
    return row is not None and row["verdict"] != Verdict.INDISTINGUISHABLE.value


def _fmt_p(p: float) -> str:
    return "<1e-6" if p < 1e-6 else f"{p:.2g}"  # the record keeps p to 6 decimals


def format_comparison(record: ComparisonRecord) -> str:
    """A row per horizon: A, B, A - B, its 95 % interval, p, Holm's p and the verdict; then the primary verdict."""
    a, b = record["a"], record["b"]
    lines = [
        f"A {a['file'] or ''} ({a['method']}) vs B {b['file'] or ''} ({b['method']}) | protocol {record['protocol']}"
        f" | split {record['split']}/{record['set']} | {record['windows']} windows",
        f"{'':<14}{'A':>9}{'B':>9}{'A - B':>9}  {'95% interval':<20}{'p':>8}{'p Holm':>8}  verdict for A",
    ]
    for kind, title in (("path_mm", "path (mm)"), ("pose_mm", "pose (mm)")):
        rows = _rows(record, kind)
        if rows is None:
            lines.append(f"{title}: n/a (a forecast or the data is path-only)")
            continue
        lines.append(title)
        for label, row in rows.items():
            if row is None:
                lines.append(f"  {label:<12}n/a")
                continue
            ci = f"[{row['ci95'][0]:.1f}, {row['ci95'][1]:.1f}]"
            lines.append(
                f"  {label:<12}{row['a_mm']:>9.1f}{row['b_mm']:>9.1f}{row['difference_mm']:>9.1f}  {ci:<20}"
                f"{_fmt_p(row['p']):>8}{_fmt_p(row['p_holm']):>8}  {row['verdict']}"
            )
    primary = record["primary"]
    kind = "path" if primary["metric"] == "path_mm" else "pose"
    verdict = record["verdict"]
    said = f"A is {verdict} than B" if verdict != Verdict.INDISTINGUISHABLE.value else "A and B are not distinguishable"
    lines.append(f"{said} at 95 % on {kind} {primary['label']} (the primary comparison); "
                 f"intervals by {record['intervals']['method']}: {record['intervals']['note']}")  # fmt: skip
    return "\n".join(lines)
