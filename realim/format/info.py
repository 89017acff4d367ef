"""Summaries of sequences and datasets: duration, rates, coverage, distance walked, speeds, building extent."""

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from realim.format.dataset import DATASET_FILE, open_dataset
from realim.format.sequence import SequenceReader
from realim.typing import NDArrayFloat

__all__ = ["SPEED_WINDOW_S", "SequenceSummary", "format_summaries", "summaries_json", "summarize", "summarize_sequence"]

SPEED_WINDOW_S = 0.2  # speeds from displacements over this window, so 30 Hz jitter does not inflate them


@dataclass(frozen=True)
class SequenceSummary:
    """Figures of one sequence (SI units; coverage is a fraction); the robot's and the cloud's are None for a
    sequence without them."""

    id: str
    building: str
    actor: str
    duration_s: float
    human_rate_hz: float
    robot_rate_hz: float | None
    human_frames: int
    coverage: float
    gaps: int
    longest_gap_s: float
    interpolated_frames: int
    joints_present: int
    distance_walked_m: float
    speed_mean_m_s: float
    speed_p95_m_s: float
    speed_max_m_s: float
    robot_distance_m: float | None
    robot_person_distance_median_m: float | None
    map_extent_m: tuple[float, float]
    free_area_m2: float
    cloud_points: int | None


def _speeds(t: NDArrayFloat, xy: NDArrayFloat) -> NDArrayFloat:
    """Planar speeds over `SPEED_WINDOW_S` windows, m/s."""
    dt = float(np.median(np.diff(t)))
    k = max(1, round(SPEED_WINDOW_S / dt))
    if xy.shape[0] <= k:
        return np.zeros(0)
    return np.linalg.norm(xy[k:] - xy[:-k], axis=1) / (t[k:] - t[:-k])


def summarize_sequence(reader: SequenceReader) -> SequenceSummary:
    """Compute a sequence's summary (loads every part except nothing it does not need)."""
    h, grid = reader.human, reader.grid
    t = h.t
    dt = float(np.median(np.diff(t)))
    steps = np.diff(t)
    gap_mask = steps > 1.5 * dt
    root_xy = h.root_map[:, :2].astype(np.float64)
    speeds = _speeds(t, root_xy)
    x0, x1, y0, y1 = grid.extent_m
    observed = int((~h.interpolated).sum())
    duration = float(t[-1] - t[0])
    return SequenceSummary(
        id=reader.id,
        building=reader.meta.building,
        actor=reader.meta.actor,
        duration_s=duration,
        human_rate_hz=1.0 / dt,
        **_robot_figures(reader, root_xy),
        human_frames=int(t.size),
        coverage=min(1.0, observed / (round(duration / dt) + 1)),
        gaps=int(gap_mask.sum()),
        longest_gap_s=float(steps[gap_mask].max()) if gap_mask.any() else 0.0,
        interpolated_frames=int(h.interpolated.sum()),
        joints_present=len(reader.meta.joints_present),
        distance_walked_m=float(np.linalg.norm(np.diff(root_xy, axis=0), axis=1).sum()),
        speed_mean_m_s=float(speeds.mean()) if speeds.size else 0.0,
        speed_p95_m_s=float(np.percentile(speeds, 95)) if speeds.size else 0.0,
        speed_max_m_s=float(speeds.max()) if speeds.size else 0.0,
        map_extent_m=(x1 - x0, y1 - y0),
        free_area_m2=float(grid.free.sum()) * grid.resolution_m**2,
        cloud_points=int(reader.cloud.points_map.shape[0]) if reader.has_cloud else None,
    )


def _robot_figures(reader: SequenceReader, root_xy: NDArrayFloat) -> dict[str, float | None]:
    """Robot rate (Hz), distance driven (m) and median robot-person distance (m); None without a robot.

    Args:
        reader: the sequence.
        root_xy: (N, 2) the person's root on the floor at each human frame, `map`, metres.
    """
    if not reader.has_robot:
        return dict.fromkeys(("robot_rate_hz", "robot_distance_m", "robot_person_distance_median_m"))
    r, t = reader.robot, reader.human.t
    robot_xy = r.T_map_base[:, :2, 3]
    robot_at_human = np.stack([np.interp(t, r.t, robot_xy[:, 0]), np.interp(t, r.t, robot_xy[:, 1])], axis=1)
    return {
        "robot_rate_hz": float(1.0 / np.median(np.diff(r.t))),
        "robot_distance_m": float(np.linalg.norm(np.diff(robot_xy, axis=0), axis=1).sum()),
        "robot_person_distance_median_m": float(np.median(np.linalg.norm(robot_at_human - root_xy, axis=1))),
    }


def _fmt(value: float | None, spec: str, width: int) -> str:
    """A table cell: the value in `spec`, or "n/a", right-aligned in `width`."""
    return f"{'n/a' if value is None else format(value, spec):>{width}}"


def summarize(path: Path) -> list[SequenceSummary]:
    """Summaries of a sequence folder (one) or of every sequence of a dataset folder."""
    path = Path(path)
    if (path / DATASET_FILE).is_file():
        return [summarize_sequence(reader) for reader in open_dataset(path).sequences()]
    return [summarize_sequence(SequenceReader(path))]


def format_summaries(summaries: list[SequenceSummary]) -> str:
    """A plain-text table, one row per sequence, and totals for more than one."""
    head = (
        f"{'sequence':<14} {'bldg':<5} {'actor':<8} {'dur s':>7} {'Hz':>5} {'cover':>6} {'gaps':>4} "
        f"{'walked m':>9} {'v mean':>6} {'v p95':>6} {'v max':>6} {'robot-person m':>14} {'map m':>11} "
        f"{'free m2':>8} {'cloud pts':>9}"
    )
    rows = [head, "-" * len(head)]
    for s in summaries:
        rows.append(
            f"{s.id:<14} {s.building:<5} {s.actor:<8} {s.duration_s:7.1f} {s.human_rate_hz:5.1f} {s.coverage:6.1%} "
            f"{s.gaps:4d} {s.distance_walked_m:9.1f} {s.speed_mean_m_s:6.2f} {s.speed_p95_m_s:6.2f} "
            f"{s.speed_max_m_s:6.2f} {_fmt(s.robot_person_distance_median_m, '.2f', 14)} "
            f"{s.map_extent_m[0]:5.1f}x{s.map_extent_m[1]:<5.1f} {s.free_area_m2:8.0f} {_fmt(s.cloud_points, 'd', 9)}"
        )
    if len(summaries) > 1:
        total = sum(s.duration_s for s in summaries)
        walked = sum(s.distance_walked_m for s in summaries)
        buildings = len({s.building for s in summaries})
        actors = len({s.actor for s in summaries})
        rows.append("-" * len(head))
        rows.append(
            f"{len(summaries)} sequences, {buildings} buildings, {actors} actors, {total / 60:.1f} min, "
            f"{walked:.0f} m walked"
        )
    return "\n".join(rows)


def summaries_json(summaries: list[SequenceSummary]) -> list[dict[str, object]]:
    """Summaries as JSON-ready dicts."""
    return [asdict(s) for s in summaries]
