"""The follow-ahead record (schemas/followahead.schema.json) and its table, laid out like the paper's Table III."""

from typing import Final, TypedDict

import numpy as np

from realim.followahead.body import FrameFigures

__all__ = [
    "CONTROLLERS",
    "ControllerFigures",
    "FollowAheadRecord",
    "SequenceFigures",
    "format_table",
    "pool",
    "summarise",
]

# record keys of the three controllers, in the table's order, and their row labels
CONTROLLERS: Final = {"myopic": "myopic (EKF)", "dp_forecast": "DP + forecast", "dp_truth": "DP + ground truth"}


class ControllerFigures(TypedDict):
    """One controller's Table III figures over a set of frames."""

    area: float  # mean share of the image the visible body covers (0..1), every frame
    tracking_time: float  # share of frames in which the person is detected (0..1)
    distance: float | None  # mean box-centre-to-image-centre distance over the image width, detected frames
    frames: int


class SequenceFigures(TypedDict):
    """The three controllers on one sequence."""

    frames: int
    episodes: int
    myopic: ControllerFigures
    dp_forecast: ControllerFigures
    dp_truth: ControllerFigures


class FollowAheadRecord(TypedDict):
    """The whole result of `realim followahead` (and of the benchmark server's follow-ahead board)."""

    task: str
    protocol: str
    protocol_sha256: str
    split: str
    set: str
    dataset: dict[str, str]
    method: str
    oracle: bool
    rig: str
    frames: int
    episodes: int
    overall: dict[str, ControllerFigures]
    per_sequence: dict[str, SequenceFigures]
    settings: dict[str, object]
    scorer: dict[str, str]


def summarise(figures: list[FrameFigures]) -> ControllerFigures:
    """Frame-weighted means over the frames of several episodes."""
    area = np.concatenate([f.area for f in figures])
    detected = np.concatenate([f.detected for f in figures])
    distance = np.concatenate([f.distance for f in figures])
    return {
        "area": round(float(area.mean()), 4) if area.size else 0.0,
        "tracking_time": round(float(detected.mean()), 4) if detected.size else 0.0,
        "distance": round(float(np.nanmean(distance)), 4) if detected.any() else None,
        "frames": int(area.size),
    }


def pool(rows: list[ControllerFigures]) -> ControllerFigures:
    """One controller's figures over several sets of frames (e.g. the sequences of a half), from their summaries.

    Area and Tracking time are weighted by frames, Distance by detected frames (tracking time x frames), as
    `summarise` weights them; the result differs from summarising the frames themselves only by the summaries'
    rounding (4 decimals).
    """
    frames = np.array([r["frames"] for r in rows], dtype=np.float64)
    total = float(frames.sum())
    if total == 0:
        return {"area": 0.0, "tracking_time": 0.0, "distance": None, "frames": 0}
    detected = np.array([r["tracking_time"] for r in rows]) * frames
    seen = [(r["distance"], d) for r, d in zip(rows, detected, strict=True) if r["distance"] is not None and d > 0]
    return {
        "area": round(float(np.dot([r["area"] for r in rows], frames) / total), 4),
        "tracking_time": round(float(detected.sum() / total), 4),
        "distance": round(sum(v * d for v, d in seen) / sum(d for _, d in seen), 4) if seen else None,
        "frames": int(total),
    }


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def format_table(record: FollowAheadRecord) -> str:
    """Table III's layout: a row per controller (Area, Tracking time up; Distance down), overall, per sequence."""
    head = f"{'':<20}{'Area':>8}{'Tracking':>10}{'Distance':>10}"
    lines = [
        f"follow-ahead | forecast {record['method']} | protocol {record['protocol']} | split "
        f"{record['split']}/{record['set']} | rig {record['rig']} | {record['frames']} frames, "
        f"{record['episodes']} episodes" + (" | ORACLE forecast" if record["oracle"] else ""),
        "",
        "overall" + " " * 13 + head[20:],
    ]

    def rows(figs: dict[str, ControllerFigures]) -> list[str]:
        return [
            f"  {label:<18}{_fmt(figs[key]['area']):>8}{_fmt(figs[key]['tracking_time']):>10}"
            f"{_fmt(figs[key]['distance']):>10}"
            for key, label in CONTROLLERS.items()
        ]

    lines += rows(record["overall"])
    for seq_id, seq in record["per_sequence"].items():
        lines += ["", f"{seq_id} ({seq['frames']} frames)"]
        lines += rows({key: seq[key] for key in CONTROLLERS})  # type: ignore[literal-required]
    return "\n".join(lines)
