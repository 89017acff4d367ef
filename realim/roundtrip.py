"""How close a converted sequence is to the truth it was simulated from, and the simulate-convert-compare loop.

Truth tracks are interpolated at the converted stamps (joints linearly, poses by slerp). Figures:
- joints: absolute 3D error per joint in `map` (MPJPE over the 17 COCO joints) and root-relative MPJPE
  (`realim.benchmark.metrics.pose_errors`), on observed (not interpolated) frames, mm;
- root path: 2D error of the hip centre (`realim.benchmark.metrics.path_errors`), mm;
- robot: position error (mm) and heading error (deg) of every pose;
- map: share of the converted map's occupied cells within one cell of an occupied truth cell.

`raw_roundtrip` is the README job's piece: simulate a short raw recording, convert it, compare.
"""

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import ndimage

from realim.benchmark.metrics import path_errors, pose_errors
from realim.format.maps import OccupancyGrid
from realim.format.sequence import Sequence, read_complete_sequence
from realim.format.skeleton import JOINT_NAMES, ROOT
from realim.geometry import interpolate_poses, wrap_angle, yaw_of
from realim.typing import NDArrayF64

__all__ = ["Accuracy", "compare", "compare_folders", "map_agreement", "raw_roundtrip"]

if TYPE_CHECKING:
    from realim.sim.recording import RawConfig
    from realim.sim.synth import SynthConfig


@dataclass(frozen=True)
class Accuracy:
    """Converted vs truth, millimetres and degrees (see the module docstring).

    Attributes:
        frames: observed frames compared.
        coverage: compared frames over the truth frames at the keypoint rate while the person was lifted.
        mpjpe_mm: mean absolute 3D joint error over the 17 COCO joints.
        mpjpe_per_joint_mm: the same per joint, by name (18 names; the root's is its 3D error).
        root_relative_mpjpe_mm: mean root-relative joint error.
        root_path_mm: mean 2D root error.
        root_path_p95_mm: its 95th percentile.
        robot_position_max_mm: largest robot position error.
        robot_position_mean_mm: mean robot position error.
        robot_heading_max_deg: largest robot heading error.
        map_occupied_agreement: share of converted occupied cells within one cell of a truth occupied cell.
    """

    frames: int
    coverage: float
    mpjpe_mm: float
    mpjpe_per_joint_mm: dict[str, float]
    root_relative_mpjpe_mm: float
    root_path_mm: float
    root_path_p95_mm: float
    robot_position_max_mm: float
    robot_position_mean_mm: float
    robot_heading_max_deg: float
    map_occupied_agreement: float

    def as_dict(self) -> dict[str, Any]:
        """Rounded figures, JSON-ready."""
        d = dataclasses.asdict(self)
        return {k: (round(v, 2) if isinstance(v, float) else v) for k, v in d.items()} | {
            "mpjpe_per_joint_mm": {k: round(v, 1) for k, v in self.mpjpe_per_joint_mm.items()}
        }


def _joints_at(truth: Sequence, t: NDArrayF64) -> NDArrayF64:
    """(Q, 18, 3) truth joints linearly interpolated at times t."""
    h = truth.human
    i = np.clip(np.searchsorted(h.t, t) - 1, 0, h.t.size - 2)
    w = np.clip((t - h.t[i]) / (h.t[i + 1] - h.t[i]), 0.0, 1.0)[:, None, None]
    j = h.joints_map.astype(np.float64)
    return (1 - w) * j[i] + w * j[i + 1]


def map_agreement(converted: OccupancyGrid, truth: OccupancyGrid) -> float:
    """Share of the converted grid's occupied cells whose centre lies within one cell of an occupied truth cell."""
    rc = np.argwhere(converted.occupied)
    if rc.shape[0] == 0:
        return 0.0
    near = ndimage.binary_dilation(truth.occupied, structure=np.ones((3, 3), dtype=bool))
    cells = truth.cell_of(converted.cell_centers(rc))
    ok = truth.inside(cells)
    hit = np.zeros(rc.shape[0], dtype=bool)
    hit[ok] = near[cells[ok, 0], cells[ok, 1]]
    return float(hit.mean())


def compare(converted: Sequence, truth: Sequence) -> Accuracy:
    """Converted sequence against its truth."""
    h = converted.human
    inside = (h.t >= truth.human.t[0]) & (h.t <= truth.human.t[-1]) & ~h.interpolated
    t = h.t[inside]
    pred = h.joints_map[inside].astype(np.float64)
    gt = _joints_at(truth, t)
    err = np.linalg.norm(pred - gt, axis=-1)  # (F, 18), NaN where the joint is missing
    with np.errstate(invalid="ignore"):
        per_joint = np.nanmean(err, axis=0) * 1e3 if t.size else np.full(18, np.nan)
    rel = pose_errors(pred[None], gt[None])[0]
    path = path_errors(pred[None], gt[None])[0] * 1e3
    r = converted.robot
    T_truth = interpolate_poses(r.t, truth.robot.t, truth.robot.T_map_base)
    pos = np.linalg.norm(r.T_map_base[:, :3, 3] - T_truth[:, :3, 3], axis=1) * 1e3
    heading = np.degrees(np.abs(wrap_angle(yaw_of(r.T_map_base) - yaw_of(T_truth))))
    period = float(np.median(np.diff(h.t))) if h.t.size > 1 else 1.0
    span = (h.t[-1] - h.t[0]) / period + 1 if h.t.size > 1 else 1.0
    return Accuracy(
        frames=int(t.size),
        coverage=float(t.size / span),
        mpjpe_mm=float(np.nanmean(err[:, :ROOT])) * 1e3 if t.size else float("nan"),
        mpjpe_per_joint_mm={name: float(v) for name, v in zip(JOINT_NAMES, per_joint, strict=True)},
        root_relative_mpjpe_mm=float(np.nanmean(rel)) * 1e3 if t.size else float("nan"),
        root_path_mm=float(np.nanmean(path)) if t.size else float("nan"),
        root_path_p95_mm=float(np.nanpercentile(path, 95)) if t.size else float("nan"),
        robot_position_max_mm=float(pos.max()),
        robot_position_mean_mm=float(pos.mean()),
        robot_heading_max_deg=float(heading.max()),
        map_occupied_agreement=map_agreement(converted.grid, truth.grid),
    )


def compare_folders(converted: Path, truth: Path) -> Accuracy:
    """`compare` of two sequence folders."""
    return compare(read_complete_sequence(converted), read_complete_sequence(truth))


def raw_roundtrip(out: Path, config: "SynthConfig", raw: "RawConfig", *, progress: bool = False) -> dict[str, Accuracy]:
    """Simulate raw recordings, convert each, and compare it with its truth (the README job's check).

    Writes `out/raw/<id>/` (bags, database, truth) and `out/converted/<id>/` (canonical sequences); a part
    that exists already is reused, so a second run only compares.

    Args:
        out: working folder.
        config: what to simulate (buildings, sequences, minutes, seed).
        raw: how to record (rig, formats, faults, keypoint noise).
        progress: show progress bars.

    Returns:
        The accuracy of each converted sequence, by id.
    """
    from realim.converters.convert import ConvertOptions, convert_recording, find_recording
    from realim.sim.recording import TRUTH_DIR, synth_raw

    raw_dir, conv_dir = out / "raw", out / "converted"
    if not raw_dir.exists():
        synth_raw(raw_dir, config, raw, progress=progress)
    results = {}
    for rec in sorted(p for p in raw_dir.iterdir() if p.is_dir()):
        target = conv_dir / rec.name
        if not target.exists():
            bags, db = find_recording(rec)
            tolerant = any(b.name.endswith(".active") for b in bags)
            convert_recording(bags, db, target, ConvertOptions(rig=raw.rig, tolerant=tolerant, progress=progress))
        results[rec.name] = compare_folders(target, rec / TRUTH_DIR)
    return results
