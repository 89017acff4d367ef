"""The canonical sequence, format v1.1: records, writer and reader (docs/format.md is the specification).

v1.1 adds, backwards compatibly, sequences without a robot track or without a point cloud (`absent` in the
manifest) and sequences that refer to an environment stored once per dataset (`environment`); a writer states
1.1 only when a sequence uses one of these, so every other sequence stays a v1 sequence older readers read.
"""

from dataclasses import dataclass, field
from enum import IntEnum, StrEnum, unique
from functools import cached_property
from pathlib import Path
from typing import Any, Final

import numpy as np

from realim import __version__
from realim.errors import FormatError
from realim.format.camera import MountedCamera
from realim.format.cloud import PointCloud, read_cloud, write_cloud
from realim.format.environment import (
    CLOUD_FILE,
    ENVIRONMENTS,
    ENVIRONMENTS_DIR,
    MAP_PGM,
    MAP_YAML,
    EnvironmentReader,
    cloud_description,
    file_records,
    map_record,
    write_environment_files,
)
from realim.format.keyframes import KEYFRAMES_DIR, Camera, Keyframe, find_keyframes
from realim.format.maps import OccupancyGrid, read_map
from realim.format.skeleton import JOINT_NAMES, LAYOUT_NAME, NUM_JOINTS, ROOT
from realim.io import atomic_dir, read_json, read_npz, write_json, write_npz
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
    "READ_VERSIONS",
    "ROBOT_FILE",
    "HumanTrack",
    "Part",
    "PointCloud",
    "PoseSource",
    "RobotTrack",
    "Sequence",
    "SequenceData",
    "SequenceMeta",
    "SequenceReader",
    "Style",
    "array_descriptions",
    "data_files",
    "dataset_root_of",
    "manifest_of",
    "read_cloud",
    "read_complete_sequence",
    "read_sequence",
    "write_cloud",
    "write_sequence",
    "write_sequence_files",
]

FORMAT_NAME: Final = "realim-sequence"
FORMAT_VERSION: Final = 1.1
V1: Final = 1  # what a sequence states when it uses nothing v1.1 added
READ_VERSIONS: Final = (V1, FORMAT_VERSION)
MANIFEST: Final = "sequence.json"
HUMAN_FILE: Final = "human.npz"
ROBOT_FILE: Final = "robot.npz"
DATA_FILES: Final = (HUMAN_FILE, ROBOT_FILE, MAP_YAML, MAP_PGM, CLOUD_FILE)  # a v1 sequence's data files


@unique
class Part(StrEnum):
    """The parts a v1.1 sequence may go without (listed in the manifest's `absent`)."""

    ROBOT = "robot"  # path-only public data sets record no robot
    CLOUD = "cloud"  # floor-plan-only buildings have a map but no point cloud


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
class SequenceData:
    """Any canonical sequence held in memory (format v1.1: the robot track and the cloud may be absent).

    Importers of data recorded without a robot, or of buildings known only by a floor plan, build this with
    `robot=None` or `cloud=None`; `write_sequence` and `DatasetBuilder.add` write it as it is.

    Attributes:
        meta: what the manifest records.
        human: the person's track.
        robot: the robot's track, or None for data recorded without a robot (path-only public data sets).
        grid: the global occupancy map.
        cloud: the environment point cloud, or None for a building known only by its floor plan.
        keyframes: keyframe images for the viewer.
        environment: id of the dataset's shared environment the grid and cloud are (see
            `realim.format.dataset.DatasetBuilder.add_environment`), or None when the sequence stores its own.
    """

    meta: SequenceMeta
    human: HumanTrack
    robot: RobotTrack | None
    grid: OccupancyGrid
    cloud: PointCloud | None
    keyframes: tuple[Keyframe, ...] = ()
    environment: str | None = None

    @property
    def absent(self) -> tuple[Part, ...]:
        """The optional parts the sequence goes without, in `Part` order."""
        held = {Part.ROBOT: self.robot is not None, Part.CLOUD: self.cloud is not None}
        return tuple(part for part in Part if not held[part])


@dataclass(frozen=True)
class Sequence(SequenceData):
    """A sequence with every part, robot track and point cloud included (what the simulator and the converter
    make, and what code that needs a robot takes).

    Raises:
        ValueError: built without a robot track or a cloud (use `SequenceData` for those).
    """

    robot: RobotTrack
    cloud: PointCloud

    def __post_init__(self) -> None:
        if self.robot is None or self.cloud is None:
            msg = f"sequence '{self.meta.id}': a Sequence holds a robot and a cloud; use SequenceData without them"
            raise ValueError(msg)


def _rate_hz(t: NDArrayF64) -> float:
    """Median sampling rate of stamps, Hz (0 for fewer than two stamps)."""
    return float(1.0 / np.median(np.diff(t))) if t.size > 1 else 0.0


def array_descriptions(seq: SequenceData) -> dict[str, dict[str, Any]]:
    """Shape, dtype, frame, unit and layout of every array the sequence's own files store."""
    n = seq.human.t.size
    stamp = {"unit": "s", "meaning": "header stamp, seconds since the Unix epoch"}
    out: dict[str, dict[str, Any]] = {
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
    }
    if seq.robot is not None:
        m = seq.robot.t.size
        out |= {
            "robot.npz:t": {"shape": [m], "dtype": "float64", **stamp},
            "robot.npz:T_map_base": {"shape": [m, 4, 4], "dtype": "float64", "frame": "map<-base_link", "unit": "m"},
            "robot.npz:source": {
                "shape": [m],
                "dtype": "uint8",
                "meaning": {s.name.lower(): int(s) for s in PoseSource},
            },
        }
    if seq.cloud is not None and seq.environment is None:  # a shared cloud is described by its environment
        out[f"{CLOUD_FILE}:vertex"] = cloud_description(seq.cloud)
    return out


def data_files(manifest: dict[str, Any]) -> list[str]:
    """The data files a sequence folder must hold, by what its manifest says it has (v1: all five)."""
    absent = manifest.get("absent", [])
    shared = "environment" in manifest
    return [
        name
        for name, needed in (
            (HUMAN_FILE, True),
            (ROBOT_FILE, Part.ROBOT not in absent),
            (MAP_YAML, not shared),
            (MAP_PGM, not shared),
            (CLOUD_FILE, not shared and Part.CLOUD not in absent),
        )
        if needed
    ]


def manifest_of(
    seq: SequenceData, files: dict[str, dict[str, Any]], *, environment_sha256: str | None = None
) -> dict[str, Any]:
    """The sequence.json content for a sequence whose data files have the given checksums.

    Args:
        seq: the sequence.
        files: `{name: {sha256, bytes}}` of the files in its folder.
        environment_sha256: sha256 of the shared environment's environment.json (when `seq.environment` is set).
    """
    t = seq.human.t
    meta = seq.meta
    uses_v1_1 = bool(seq.absent) or seq.environment is not None
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION if uses_v1_1 else V1,
        "id": meta.id,
        "building": meta.building,
        "actor": meta.actor,
        "rig": meta.rig,
        "description": meta.description,
        "styles": list(meta.styles),
        "time": {"start": float(t[0]), "end": float(t[-1]), "duration_s": float(t[-1] - t[0])},
        "rates_hz": {
            "human": round(_rate_hz(t), 6),
            "robot": 0.0 if seq.robot is None else round(_rate_hz(seq.robot.t), 6),
        },
        **({"absent": [part.value for part in seq.absent]} if seq.absent else {}),
        **(
            {"environment": {"id": seq.environment, "manifest_sha256": environment_sha256}}
            if seq.environment is not None
            else {}
        ),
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
        "map": map_record(seq.grid),
        "arrays": array_descriptions(seq),
        "files": files,
        "source": meta.source,
        "converter": {"name": "realim", "version": __version__},
        "report": meta.report,
        **({"cameras": {k: v.to_json() for k, v in sorted(meta.cameras.items())}} if meta.cameras else {}),
    }


def write_sequence_files(seq: SequenceData, folder: Path, *, environment_sha256: str | None = None) -> dict[str, Any]:
    """Write a sequence's files into an existing empty folder; returns the manifest written.

    A sequence without a robot or a cloud writes no robot.npz or cloud.ply; one that refers to a shared
    environment writes no map or cloud (a dataset writer stores the environment once: `DatasetBuilder`).

    Args:
        seq: the sequence.
        folder: the empty sequence folder.
        environment_sha256: sha256 of the shared environment's environment.json, needed when `seq.environment`
            is set.

    Raises:
        ValueError: the sequence refers to a shared environment but no `environment_sha256` is given.
    """
    if seq.environment is not None and environment_sha256 is None:
        msg = (
            f"sequence '{seq.meta.id}' refers to the shared environment '{seq.environment}': write it with a "
            "dataset writer holding that environment (DatasetBuilder.add_environment), or set environment=None"
        )
        raise ValueError(msg)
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
    names = [HUMAN_FILE]
    if r is not None:
        write_npz(
            folder / ROBOT_FILE,
            {
                "t": r.t.astype(np.float64),
                "T_map_base": r.T_map_base.astype(np.float64),
                "source": r.source.astype(np.uint8),
            },
        )
        names.append(ROBOT_FILE)
    if seq.environment is None:
        names += write_environment_files(seq.grid, seq.cloud, folder)
    if seq.keyframes:
        (folder / KEYFRAMES_DIR).mkdir()
    for keyframe in seq.keyframes:
        (folder / keyframe.name).write_bytes(keyframe.jpeg)
    files = file_records(folder, [*names, *(k.name for k in seq.keyframes)])
    manifest = manifest_of(seq, files, environment_sha256=environment_sha256)
    write_json(folder / MANIFEST, manifest)
    return manifest


def write_sequence(seq: SequenceData, out: Path) -> Path:
    """Write a canonical sequence folder atomically (aside, then renamed).

    A sequence with or without a robot track and a cloud (`Sequence.robot`, `Sequence.cloud` None) is written
    as it is; one referring to a shared environment needs a dataset writer (`realim.format.dataset`).

    Raises:
        OutputExistsError: `out` exists already.
        ValueError: the sequence refers to a shared environment.
    """
    with atomic_dir(out) as tmp:
        write_sequence_files(seq, tmp)
    return out


def dataset_root_of(folder: Path) -> Path | None:
    """The nearest folder above a sequence folder that holds a dataset.json, or None."""
    for parent in folder.resolve().parents:
        if (parent / "dataset.json").is_file():  # realim.format.dataset.DATASET_FILE, which imports this module
            return parent
    return None


class SequenceReader:
    """Lazy, read-only access to a sequence folder; each part loads on first use.

    Loading checks structure (keys, shapes) enough to build the records; `realim.format.validate` checks the rest.
    """

    def __init__(self, path: Path, *, environments: Path | None = None) -> None:
        """Open a sequence folder.

        Args:
            path: the sequence folder.
            environments: the dataset's `environments/` folder, where a sequence sharing its environment finds
                it (default: under the nearest folder above holding a dataset.json).

        Raises:
            FormatError: the folder holds no sequence.json.
        """
        self.path = Path(path)
        self._environments = environments
        if not (self.path / MANIFEST).is_file():
            msg = f"{self.path}: not a realim sequence (no {MANIFEST})"
            raise FormatError(msg)

    @cached_property
    def manifest(self) -> dict[str, Any]:
        """The parsed sequence.json (format_version 1 or 1.1)."""
        manifest = read_json(self.path / MANIFEST)
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_NAME:
            msg = f"{self.path / MANIFEST}: field 'format' must be '{FORMAT_NAME}'"
            raise FormatError(msg)
        version = manifest.get("format_version")
        if isinstance(version, bool) or version not in READ_VERSIONS:
            msg = (
                f"{self.path / MANIFEST}: format_version {version!r} is not supported "
                f"by realim {__version__} (reads {', '.join(map(str, READ_VERSIONS))})"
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

    @property
    def absent(self) -> frozenset[Part]:
        """The optional parts the sequence goes without (the manifest's `absent`; none for v1)."""
        return frozenset(Part(p) for p in self.manifest.get("absent", []))

    @property
    def has_robot(self) -> bool:
        """True when the sequence holds a robot track."""
        return Part.ROBOT not in self.absent

    @property
    def has_cloud(self) -> bool:
        """True when the sequence has an environment point cloud (its own or its shared environment's)."""
        return Part.CLOUD not in self.absent

    @property
    def environment_id(self) -> str | None:
        """Id of the shared environment the sequence refers to, or None when it stores its own."""
        ref = self.manifest.get("environment")
        return None if ref is None else str(ref["id"])

    @property
    def environment_key(self) -> str:
        """Names the environment's storage: the same for every sequence sharing one, so callers that derive
        something from the map or cloud (local-map obstacle points) can do it once per environment."""
        shared = self.shared_environment
        return str((shared.path if shared is not None else self.path).resolve())

    @cached_property
    def shared_environment(self) -> EnvironmentReader | None:
        """The shared environment the sequence refers to (opened through `ENVIRONMENTS`, so every sequence of
        it reads its files once), or None when the sequence stores its own.

        Raises:
            FormatError: the sequence is outside its dataset, or the environment is missing or changed.
        """
        ref = self.manifest.get("environment")
        if ref is None:
            return None
        root = self._environments
        if root is None:
            dataset = dataset_root_of(self.path)
            if dataset is None:
                msg = (
                    f"{self.path}: the sequence shares environment '{ref['id']}' of its dataset, but no folder "
                    "above it holds a dataset.json; open it inside its dataset"
                )
                raise FormatError(msg)
            root = dataset / ENVIRONMENTS_DIR
        return ENVIRONMENTS.open(root / str(ref["id"]), str(ref["manifest_sha256"]))

    @cached_property
    def robot(self) -> RobotTrack:
        """The robot's track.

        Raises:
            FormatError: the sequence has none (check `has_robot` first), or robot.npz is malformed.
        """
        if not self.has_robot:
            msg = f"{self.path}: sequence has no robot track (its manifest's 'absent' lists 'robot')"
            raise FormatError(msg)
        a = self._arrays(ROBOT_FILE, ("t", "T_map_base", "source"))
        try:
            return RobotTrack(t=a["t"], T_map_base=a["T_map_base"], source=a["source"])
        except ValueError as err:
            msg = f"{self.path / ROBOT_FILE}: {err}"
            raise FormatError(msg) from err

    @cached_property
    def grid(self) -> OccupancyGrid:
        """The global occupancy map (the shared environment's, where the sequence refers to one)."""
        shared = self.shared_environment
        return shared.grid if shared is not None else read_map(self.path / MAP_YAML)

    @cached_property
    def cloud(self) -> PointCloud:
        """The environment point cloud (the shared environment's, where the sequence refers to one).

        Raises:
            FormatError: the sequence has none (a map only: check `has_cloud` first), or the file is malformed.
        """
        if not self.has_cloud:
            msg = f"{self.path}: sequence has no point cloud, a map only (its manifest's 'absent' lists 'cloud')"
            raise FormatError(msg)
        shared = self.shared_environment
        return shared.cloud if shared is not None else read_cloud(self.path / CLOUD_FILE)

    @cached_property
    def keyframes(self) -> tuple[Keyframe, ...]:
        """The keyframe images of the `keyframes/` folder, by camera, then in time order (none if absent)."""
        found = find_keyframes(self.path)
        return tuple(
            _read_keyframe(path, int(t), camera)
            for camera, frames in sorted(found.items())
            for t, path in zip(frames.stamps_ns, frames.paths, strict=True)
        )

    def load(self) -> SequenceData:
        """Every part the sequence has, in memory."""
        return SequenceData(
            meta=self.meta,
            human=self.human,
            robot=self.robot if self.has_robot else None,
            grid=self.grid,
            cloud=self.cloud if self.has_cloud else None,
            keyframes=self.keyframes,
            environment=self.environment_id,
        )


def _read_keyframe(path: Path, stamp_ns: int, camera: Camera) -> Keyframe:
    try:
        return Keyframe(stamp_ns=stamp_ns, camera=camera, jpeg=path.read_bytes())
    except FormatError as err:
        msg = f"{path}: {err}"
        raise FormatError(msg) from err


def read_sequence(path: Path) -> SequenceData:
    """Read a whole sequence folder into memory (`robot`, `cloud` None where the sequence has none).

    Raises:
        FormatError: the folder or one of its files is missing or malformed.
    """
    return SequenceReader(path).load()


def read_complete_sequence(path: Path) -> Sequence:
    """Read a sequence folder that must hold every part, robot track and cloud included.

    Raises:
        FormatError: a part is absent (one line naming it), or the folder or a file is missing or malformed.
    """
    reader = SequenceReader(path)
    return Sequence(
        meta=reader.meta,
        human=reader.human,
        robot=reader.robot,
        grid=reader.grid,
        cloud=reader.cloud,
        keyframes=reader.keyframes,
        environment=reader.environment_id,
    )
