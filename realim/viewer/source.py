"""What the viewer shows: a sequence or dataset folder resolved into sequences, each loaded for display."""

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from realim.errors import FormatError
from realim.format.camera import MountedCamera
from realim.format.dataset import DATASET_FILE, DatasetReader, open_dataset
from realim.format.keyframes import Camera, KeyframeSet, find_keyframes
from realim.format.maps import OccupancyGrid
from realim.format.sequence import MANIFEST, PointCloud, SequenceReader
from realim.geometry import interpolate_poses
from realim.typing import NDArrayF32, NDArrayF64
from realim.viewer.scene import scene_origin
from realim.viewer.timeline import Timeline

__all__ = ["MAX_POINTS", "SequenceView", "Source", "load_view", "open_source"]

MAX_POINTS: Final = 3_000_000  # 15 bytes a point in one websocket message; viser caps messages at 50 MB


@dataclass(frozen=True)
class Source:
    """The sequences a viewer can show, and the dataset around them (needed to check prediction files).

    Attributes:
        path: the folder given.
        dataset: the dataset holding the sequences, or None for a sequence folder outside any dataset.
        sequences: sequence id -> readable sequence folder, in dataset order.
    """

    path: Path
    dataset: DatasetReader | None
    sequences: dict[str, Path]


def open_source(path: Path) -> Source:
    """Resolve a sequence or dataset folder.

    A sequence folder inside a dataset (its parent holds dataset.json listing it) shows that one sequence and
    keeps the dataset for prediction files.

    Raises:
        FormatError: the path is missing, or neither a sequence nor a dataset folder.
    """
    path = Path(path)
    if (path / DATASET_FILE).is_file():
        dataset = open_dataset(path)
        return Source(path, dataset, {r.id: r.path for r in dataset.sequences()})
    if (path / MANIFEST).is_file():
        reader = SequenceReader(path)
        parent = path.resolve().parent
        around = open_dataset(parent) if (parent / DATASET_FILE).is_file() else None
        holds_it = around is not None and reader.id in around.sequence_ids
        return Source(path, around if holds_it else None, {reader.id: path})
    what = (
        "does not exist" if not path.exists() else f"is neither a sequence ({MANIFEST}) nor a dataset ({DATASET_FILE})"
    )
    msg = f"{path}: {what}; pass a sequence or dataset folder"
    raise FormatError(msg)


@dataclass(frozen=True)
class SequenceView:
    """One sequence, in memory and in the shapes the scene wants.

    Attributes:
        id: sequence id.
        rig: rig profile of the recording.
        timeline: the human track's frames.
        joints_map: (N, 18, 3) float32 joints in `map`, metres; NaN where missing.
        T_map_base: (N, 4, 4) float64 robot pose at each human frame (interpolated; held at the track's ends);
            without a robot, the person's root on the floor (so views fall back to their default side).
        robot_xyz_map: (M, 3) float64 every recorded robot position in `map`, metres (M = 0 without a robot).
        grid: the global occupancy map.
        cloud: the points shown (every `cloud_stride`-th point of the file; none for a sequence without a cloud).
        cloud_total: points in the file.
        cloud_stride: 1, or the stride that brings the cloud under the point budget.
        origin: (3,) float64 `map` point shown at the scene's origin, metres.
        keyframes: keyframe images per camera (empty without a keyframes/ folder).
        cameras: the robot's cameras ("front", "rear") as the manifest records them (empty if it does not).
        has_robot: False for a sequence recorded without a robot (format v1.1 `absent`).
    """

    id: str
    rig: str
    timeline: Timeline
    joints_map: NDArrayF32
    T_map_base: NDArrayF64
    robot_xyz_map: NDArrayF64
    grid: OccupancyGrid
    cloud: PointCloud
    cloud_total: int
    cloud_stride: int
    origin: NDArrayF64
    keyframes: dict[Camera, KeyframeSet]
    cameras: dict[str, MountedCamera]
    has_robot: bool = True


def load_view(folder: Path, *, max_points: int = MAX_POINTS) -> SequenceView:
    """Read a sequence folder for display (a sequence without a robot or a cloud shows without them).

    Args:
        folder: the sequence folder.
        max_points: largest cloud sent to the browser; bigger clouds keep every k-th point.

    Raises:
        FormatError: the sequence is missing or malformed.
    """
    reader = SequenceReader(folder)
    human = reader.human
    cloud = reader.cloud if reader.has_cloud else _NO_CLOUD
    total = int(cloud.points_map.shape[0])
    stride = max(1, math.ceil(total / max_points))
    if stride > 1:
        cloud = PointCloud(points_map=cloud.points_map[::stride], colors=cloud.colors[::stride])
    T_map_base, robot_xyz_map = _robot_poses(reader)
    return SequenceView(
        id=reader.id,
        rig=reader.meta.rig,
        timeline=Timeline(human.t),
        joints_map=human.joints_map,
        T_map_base=T_map_base,
        robot_xyz_map=robot_xyz_map,
        grid=reader.grid,
        cloud=cloud,
        cloud_total=total,
        cloud_stride=stride,
        origin=scene_origin(cloud.points_map, human.root_map),
        keyframes=find_keyframes(reader.path),
        cameras=reader.meta.cameras,
        has_robot=reader.has_robot,
    )


_NO_CLOUD: Final = PointCloud(points_map=np.zeros((0, 3), dtype=np.float32), colors=np.zeros((0, 3), dtype=np.uint8))


def _robot_poses(reader: SequenceReader) -> tuple[NDArrayF64, NDArrayF64]:
    """(N, 4, 4) robot pose at each human frame and (M, 3) every recorded robot position, `map`, metres.

    Without a robot: the person's root on the floor (identity rotation) and no positions.

    Raises:
        FormatError: robot.npz holds no poses.
    """
    human = reader.human
    if not reader.has_robot:
        T = np.repeat(np.eye(4)[None], human.t.size, axis=0)
        T[:, :2, 3] = human.root_map[:, :2]
        return T, np.zeros((0, 3))
    robot = reader.robot
    if robot.t.size == 0:
        msg = f"{reader.path}: robot.npz holds no poses; the viewer needs at least one"
        raise FormatError(msg)
    T_map_base = (
        interpolate_poses(human.t, robot.t, robot.T_map_base)
        if robot.t.size > 1
        else np.repeat(robot.T_map_base, human.t.size, axis=0)
    )
    return T_map_base, robot.T_map_base[:, :3, 3]
