"""The canonical sequence, format v1: records, writer and reader (docs/format.md is the specification)."""

from dataclasses import dataclass, field
from enum import IntEnum, StrEnum, unique
from functools import cached_property
from pathlib import Path
from typing import Any, Final

import numpy as np

from realim import __version__
from realim.errors import FormatError
from realim.format.camera import MountedCamera
from realim.format.keyframes import KEYFRAMES_DIR, Camera, Keyframe, find_keyframes
from realim.format.maps import OccupancyGrid, read_map, write_map
from realim.format.skeleton import JOINT_NAMES, LAYOUT_NAME, NUM_JOINTS, ROOT
from realim.io import atomic_dir, read_json, read_npz, sha256_file, write_json, write_npz
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayU8

__all__ = [
    "CLOUD_FILE",
    "DATA_FILES",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "HUMAN_FILE",
    "MANIFEST",
    "MAP_PGM",
    "MAP_YAML",
    "ROBOT_FILE",
    "HumanTrack",
    "PointCloud",
    "PoseSource",
    "RobotTrack",
    "Sequence",
    "SequenceMeta",
    "SequenceReader",
    "Style",
    "array_descriptions",
    "manifest_of",
    "read_cloud",
    "read_sequence",
    "write_cloud",
    "write_sequence",
    "write_sequence_files",
]

FORMAT_NAME: Final = "realim-sequence"
FORMAT_VERSION: Final = 1
MANIFEST: Final = "sequence.json"
HUMAN_FILE: Final = "human.npz"
ROBOT_FILE: Final = "robot.npz"
MAP_YAML: Final = "map.yaml"
MAP_PGM: Final = "map.pgm"
CLOUD_FILE: Final = "cloud.ply"
DATA_FILES: Final = (HUMAN_FILE, ROBOT_FILE, MAP_YAML, MAP_PGM, CLOUD_FILE)


@unique
class PoseSource(IntEnum):
    """Where a robot pose came from (stored per pose in robot.npz `source`)."""

    TRUTH = 0
    OPTIMISED_KEYFRAME = 1
    INTERPOLATED = 2
    ODOMETRY = 3


@unique
class Style(StrEnum):
    """Walking styles of Real-IM, as labelled in a manifest."""

    NORMAL = "normal"
    CRAB = "crab"
    VARYING_SPEED = "varying_speed"


@dataclass(frozen=True)
class HumanTrack:
    """The person's skeleton over time.

    Attributes:
        t: (N,) float64 header stamps, seconds since the Unix epoch, strictly increasing.
        joints_map: (N, 18, 3) float32 joints in `map`, metres; NaN where a joint is missing.
        conf: (N, 18) float32 confidence in [0, 1]; 0 exactly where the joint is NaN.
        interpolated: (N,) bool, True for frames filled across a short gap rather than observed.
    """

    t: NDArrayF64
    joints_map: NDArrayF32
    conf: NDArrayF32
    interpolated: NDArrayBool

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        shapes = {"t": (n,), "joints": (n, NUM_JOINTS, 3), "conf": (n, NUM_JOINTS), "interpolated": (n,)}
        actual = {
            "t": self.t.shape,
            "joints": self.joints_map.shape,
            "conf": self.conf.shape,
            "interpolated": self.interpolated.shape,
        }
        for name, shape in shapes.items():
            if actual[name] != shape:
                msg = f"human track: '{name}' has shape {actual[name]}, expected {shape}"
                raise ValueError(msg)

    @property
    def root_map(self) -> NDArrayF32:
        """(N, 3) root (hip centre) in `map`, metres."""
        return self.joints_map[:, ROOT]


@dataclass(frozen=True)
class RobotTrack:
    """The robot's base pose over time.

    Attributes:
        t: (M,) float64 stamps, seconds since the Unix epoch, strictly increasing.
        T_map_base: (M, 4, 4) float64 transforms from `base_link` into `map`.
        source: (M,) uint8 `PoseSource` of each pose.
    """

    t: NDArrayF64
    T_map_base: NDArrayF64
    source: NDArrayU8

    def __post_init__(self) -> None:
        m = self.t.shape[0]
        if self.T_map_base.shape != (m, 4, 4) or self.source.shape != (m,):
            msg = (
                f"robot track: shapes t {self.t.shape}, T_map_base {self.T_map_base.shape}, "
                f"source {self.source.shape} do not agree"
            )
            raise ValueError(msg)


@dataclass(frozen=True)
class PointCloud:
    """Environment point cloud.

    Attributes:
        points_map: (P, 3) float32 points in `map`, metres.
        colors: (P, 3) uint8 RGB.
    """

    points_map: NDArrayF32
    colors: NDArrayU8


@dataclass(frozen=True)
class SequenceMeta:
    """What a sequence manifest records besides checksums and array descriptions.

    Attributes:
        id: sequence id, unique in its dataset, e.g. "kl_f2_seq1".
        building: building (hall) code; the cross-building split groups by it.
        actor: actor id.
        rig: rig profile name the recording came from ("sim-im" for simulated truth).
        styles: walking styles present.
        joints_present: indices of the joints this sequence carries (all 18, or [17] for path-only data).
        source: provenance: kind, input files with sha256, simulator seed, ...
        report: conversion report: dropped frames, sync residuals, coverage, warnings.
        description: free text.
        cameras: the robot's cameras ("front", "rear") with their intrinsics and mounts, where known.
    """

    id: str
    building: str
    actor: str
    rig: str
    styles: tuple[str, ...] = ()
    joints_present: tuple[int, ...] = tuple(range(NUM_JOINTS))
    source: dict[str, Any] = field(default_factory=dict)
    report: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    cameras: dict[str, MountedCamera] = field(default_factory=dict)


@dataclass(frozen=True)
class Sequence:
    """A canonical sequence held in memory."""

    meta: SequenceMeta
    human: HumanTrack
    robot: RobotTrack
    grid: OccupancyGrid
    cloud: PointCloud
    keyframes: tuple[Keyframe, ...] = ()


def _rate_hz(t: NDArrayF64) -> float:
    """Median sampling rate of stamps, Hz (0 for fewer than two stamps)."""
    return float(1.0 / np.median(np.diff(t))) if t.size > 1 else 0.0


def array_descriptions(seq: Sequence) -> dict[str, dict[str, Any]]:
    """Shape, dtype, frame, unit and layout of every stored array, as the manifest records them."""
    n, m, p = seq.human.t.size, seq.robot.t.size, seq.cloud.points_map.shape[0]
    stamp = {"unit": "s", "meaning": "header stamp, seconds since the Unix epoch"}
    return {
        "human.npz:t": {"shape": [n], "dtype": "float64", **stamp},
        "human.npz:joints": {
            "shape": [n, NUM_JOINTS, 3],
            "dtype": "float32",
            "frame": "map",
            "unit": "m",
            "layout": LAYOUT_NAME,
        },
        "human.npz:conf": {"shape": [n, NUM_JOINTS], "dtype": "float32", "unit": "1", "layout": LAYOUT_NAME},
        "human.npz:interpolated": {"shape": [n], "dtype": "bool", "meaning": "frame filled across a gap"},
        "robot.npz:t": {"shape": [m], "dtype": "float64", **stamp},
        "robot.npz:T_map_base": {"shape": [m, 4, 4], "dtype": "float64", "frame": "map<-base_link", "unit": "m"},
        "robot.npz:source": {"shape": [m], "dtype": "uint8", "meaning": {s.name.lower(): int(s) for s in PoseSource}},
        "cloud.ply:vertex": {"shape": [p, 3], "dtype": "float32", "frame": "map", "unit": "m", "colors": "uint8 rgb"},
    }


def manifest_of(seq: Sequence, files: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The sequence.json content for a sequence whose data files have the given checksums."""
    t = seq.human.t
    x0, x1, y0, y1 = seq.grid.extent_m
    meta = seq.meta
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "id": meta.id,
        "building": meta.building,
        "actor": meta.actor,
        "rig": meta.rig,
        "description": meta.description,
        "styles": list(meta.styles),
        "time": {"start": float(t[0]), "end": float(t[-1]), "duration_s": float(t[-1] - t[0])},
        "rates_hz": {"human": round(_rate_hz(t), 6), "robot": round(_rate_hz(seq.robot.t), 6)},
        "conventions": {
            "world_frame": "map",
            "up_axis": "+z",
            "length_unit": "m",
            "time": "float64 seconds since the Unix epoch, from message header stamps",
            "transform_naming": "T_a_b maps points from frame b into frame a",
            "joint_layout": LAYOUT_NAME,
            "joint_names": list(JOINT_NAMES),
            "root_joint": ROOT,
            "missing_joint": "NaN coordinates with confidence 0",
        },
        "joints_present": list(meta.joints_present),
        "map": {
            "resolution_m": seq.grid.resolution_m,
            "width": seq.grid.shape[1],
            "height": seq.grid.shape[0],
            "extent_m": {"x_min": x0, "x_max": x1, "y_min": y0, "y_max": y1},
        },
        "arrays": array_descriptions(seq),
        "files": files,
        "source": meta.source,
        "converter": {"name": "realim", "version": __version__},
        "report": meta.report,
        **({"cameras": {k: v.to_json() for k, v in sorted(meta.cameras.items())}} if meta.cameras else {}),
    }


def write_cloud(path: Path, cloud: PointCloud) -> None:
    """Write a coloured cloud as binary PLY (float32 xyz, uint8 rgb)."""
    import open3d as o3d  # slow import, kept off the CLI's start-up path

    pcd = o3d.t.geometry.PointCloud()
    pcd.point.positions = o3d.core.Tensor.from_numpy(np.ascontiguousarray(cloud.points_map, dtype=np.float32))
    pcd.point.colors = o3d.core.Tensor.from_numpy(np.ascontiguousarray(cloud.colors, dtype=np.uint8))
    if not o3d.t.io.write_point_cloud(path, pcd, write_ascii=False):
        msg = f"{path}: open3d could not write the point cloud"
        raise FormatError(msg)


# The layout write_cloud produces: one vertex element of float x, y, z and uchar red, green, blue.
_CANONICAL_PLY_PROPERTIES: Final = tuple(f"property float {c}" for c in "xyz") + tuple(
    f"property uchar {c}" for c in ("red", "green", "blue")
)
_CANONICAL_PLY_VERTEX: Final = np.dtype([("xyz", "<f4", (3,)), ("rgb", "u1", (3,))])


def _read_canonical_ply(raw: bytes) -> PointCloud | None:
    """The cloud of a PLY in the canonical binary layout, read with numpy; None for any other layout.

    open3d takes most of a second to import; viewers and scorers read clouds on their start-up path.
    """
    end = raw.find(b"end_header\n")
    if end < 0:
        return None
    lines = [line.strip() for line in raw[:end].decode("ascii", "replace").splitlines()]
    elements = [line.split() for line in lines if line.startswith("element")]
    properties = tuple(line for line in lines if line.startswith("property"))
    if (
        "format binary_little_endian 1.0" not in lines
        or len(elements) != 1
        or elements[0][:2] != ["element", "vertex"]
        or properties != _CANONICAL_PLY_PROPERTIES
    ):
        return None
    count = int(elements[0][2]) if len(elements[0]) == 3 and elements[0][2].isdigit() else -1
    start = end + len(b"end_header\n")
    if count < 0 or len(raw) - start < count * _CANONICAL_PLY_VERTEX.itemsize:
        return None  # malformed or truncated: open3d's reader reports it
    vertices = np.frombuffer(raw, dtype=_CANONICAL_PLY_VERTEX, count=count, offset=start)
    return PointCloud(points_map=vertices["xyz"].copy(), colors=vertices["rgb"].copy())


def read_cloud(path: Path) -> PointCloud:
    """Read a PLY point cloud with colours (the canonical layout with numpy, any other with open3d).

    Raises:
        FormatError: missing, unreadable, or without float xyz.
    """
    if not path.is_file():
        msg = f"{path}: file is missing"
        raise FormatError(msg)
    raw = path.read_bytes()
    if raw[:3] != b"ply":
        msg = f"{path}: not a PLY file (magic {raw[:3]!r})"
        raise FormatError(msg)
    if (canonical := _read_canonical_ply(raw)) is not None:
        return canonical
    import open3d as o3d  # slow import, only for PLY layouts realim does not write

    pcd = o3d.t.io.read_point_cloud(path)
    if "positions" not in pcd.point:
        msg = f"{path}: PLY has no readable vertex x, y, z"
        raise FormatError(msg)
    points = pcd.point.positions.numpy().astype(np.float32, copy=False)
    if "colors" in pcd.point:
        colors = pcd.point.colors.numpy()
        if colors.dtype != np.uint8:  # open3d hands back floats in [0, 1] for float colour properties
            colors = np.clip(np.round(colors * 255.0), 0, 255).astype(np.uint8)
    else:
        colors = np.full(points.shape, 200, dtype=np.uint8)
    return PointCloud(points_map=points, colors=colors)


def write_sequence_files(seq: Sequence, folder: Path) -> dict[str, Any]:
    """Write a sequence's files into an existing empty folder; returns the manifest written."""
    h, r = seq.human, seq.robot
    write_npz(
        folder / HUMAN_FILE,
        {
            "t": h.t.astype(np.float64),
            "joints": h.joints_map.astype(np.float32),
            "conf": h.conf.astype(np.float32),
            "interpolated": h.interpolated.astype(bool),
        },
    )
    write_npz(
        folder / ROBOT_FILE,
        {
            "t": r.t.astype(np.float64),
            "T_map_base": r.T_map_base.astype(np.float64),
            "source": r.source.astype(np.uint8),
        },
    )
    write_map(seq.grid, folder / MAP_YAML, image_name=MAP_PGM)
    write_cloud(folder / CLOUD_FILE, seq.cloud)
    if seq.keyframes:
        (folder / KEYFRAMES_DIR).mkdir()
    for keyframe in seq.keyframes:
        (folder / keyframe.name).write_bytes(keyframe.jpeg)
    names = [*DATA_FILES, *(k.name for k in seq.keyframes)]
    files = {name: {"sha256": sha256_file(folder / name), "bytes": (folder / name).stat().st_size} for name in names}
    manifest = manifest_of(seq, files)
    write_json(folder / MANIFEST, manifest)
    return manifest


def write_sequence(seq: Sequence, out: Path) -> Path:
    """Write a canonical sequence folder atomically (aside, then renamed).

    Raises:
        OutputExistsError: `out` exists already.
    """
    with atomic_dir(out) as tmp:
        write_sequence_files(seq, tmp)
    return out


class SequenceReader:
    """Lazy, read-only access to a sequence folder; each part loads on first use.

    Loading checks structure (keys, shapes) enough to build the records; `realim.format.validate` checks the rest.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not (self.path / MANIFEST).is_file():
            msg = f"{self.path}: not a realim sequence (no {MANIFEST})"
            raise FormatError(msg)

    @cached_property
    def manifest(self) -> dict[str, Any]:
        """The parsed sequence.json."""
        manifest = read_json(self.path / MANIFEST)
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_NAME:
            msg = f"{self.path / MANIFEST}: field 'format' must be '{FORMAT_NAME}'"
            raise FormatError(msg)
        if manifest.get("format_version") != FORMAT_VERSION:
            msg = (
                f"{self.path / MANIFEST}: format_version {manifest.get('format_version')!r} is not supported "
                f"by realim {__version__} (reads {FORMAT_VERSION})"
            )
            raise FormatError(msg)
        return manifest

    @property
    def id(self) -> str:
        """Sequence id."""
        return str(self.manifest["id"])

    @cached_property
    def meta(self) -> SequenceMeta:
        """The manifest as a record."""
        m = self.manifest
        return SequenceMeta(
            id=m["id"],
            building=m["building"],
            actor=m["actor"],
            rig=m["rig"],
            styles=tuple(m.get("styles", ())),
            joints_present=tuple(m["joints_present"]),
            source=m.get("source", {}),
            report=m.get("report", {}),
            description=m.get("description", ""),
            cameras={k: MountedCamera.from_json(v) for k, v in m.get("cameras", {}).items()},
        )

    def _arrays(self, name: str, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
        arrays = read_npz(self.path / name)
        for key in keys:
            if key not in arrays:
                msg = f"{self.path / name}: array '{key}' is missing"
                raise FormatError(msg)
        return arrays

    @cached_property
    def human(self) -> HumanTrack:
        """The person's track."""
        a = self._arrays(HUMAN_FILE, ("t", "joints", "conf"))
        interp = a.get("interpolated", np.zeros(a["t"].shape, dtype=bool))
        try:
            return HumanTrack(t=a["t"], joints_map=a["joints"], conf=a["conf"], interpolated=interp)
        except ValueError as err:
            msg = f"{self.path / HUMAN_FILE}: {err}"
            raise FormatError(msg) from err

    @cached_property
    def robot(self) -> RobotTrack:
        """The robot's track."""
        a = self._arrays(ROBOT_FILE, ("t", "T_map_base", "source"))
        try:
            return RobotTrack(t=a["t"], T_map_base=a["T_map_base"], source=a["source"])
        except ValueError as err:
            msg = f"{self.path / ROBOT_FILE}: {err}"
            raise FormatError(msg) from err

    @cached_property
    def grid(self) -> OccupancyGrid:
        """The global occupancy map."""
        return read_map(self.path / MAP_YAML)

    @cached_property
    def cloud(self) -> PointCloud:
        """The environment point cloud."""
        return read_cloud(self.path / CLOUD_FILE)

    @cached_property
    def keyframes(self) -> tuple[Keyframe, ...]:
        """The keyframe images of the `keyframes/` folder, by camera, then in time order (none if absent)."""
        found = find_keyframes(self.path)
        return tuple(
            _read_keyframe(path, int(t), camera)
            for camera, frames in sorted(found.items())
            for t, path in zip(frames.stamps_ns, frames.paths, strict=True)
        )

    def load(self) -> Sequence:
        """Every part in memory."""
        return Sequence(meta=self.meta, human=self.human, robot=self.robot, grid=self.grid, cloud=self.cloud,
                        keyframes=self.keyframes)  # fmt: skip


def _read_keyframe(path: Path, stamp_ns: int, camera: Camera) -> Keyframe:
    try:
        return Keyframe(stamp_ns=stamp_ns, camera=camera, jpeg=path.read_bytes())
    except FormatError as err:
        msg = f"{path}: {err}"
        raise FormatError(msg) from err


def read_sequence(path: Path) -> Sequence:
    """Read a whole sequence folder into memory.

    Raises:
        FormatError: the folder or one of its files is missing or malformed.
    """
    return SequenceReader(path).load()
