"""The conversion report: typed records, built from what the stages returned, written as `sequence.json` `report`.

Every record is a frozen dataclass; `ConversionReport.as_json` gives the JSON object that
`schemas/report.schema.json` describes (field names are the JSON keys, in field order; enums as their values).
docs/convert.md lists the fields; units are in the names (`_ms`, `_ppm`, `_hz`).
"""

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any, Final

import numpy as np

from realim.converters.environment import OccupancyMapSource
from realim.converters.person import KeypointStats
from realim.converters.stream import StampLog
from realim.converters.timesync import ClockMap
from realim.converters.topics import Stream
from realim.format.keyframes import Camera, Keyframe
from realim.format.sequence import PoseSource, RobotTrack
from realim.raw.bags import TopicInfo
from realim.raw.rig import RigProfile
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.typing import NDArrayFloat

__all__ = [
    "CLOCK_REFERENCE",
    "REPORTED_PARAMETERS",
    "ClockReport",
    "ConversionReport",
    "EnvironmentReport",
    "KeyframeCounts",
    "RobotReport",
    "RtabmapReport",
    "Spread",
    "SyncResiduals",
    "TopicReport",
    "dropped_frames",
    "stream_rates_hz",
    "stream_reports",
]

CLOCK_REFERENCE: Final = "front camera"  # the time base of every converted sequence
REPORTED_PARAMETERS: Final = ("Grid/", "Rtabmap/", "Reg/")  # rtabmap parameter groups copied into the report
_MISSING_PERIODS: Final = 1.5  # a stamp step over this many periods counts frames as dropped (no seq numbers)


@dataclass(frozen=True)
class Spread:
    """Median, 95th percentile and maximum of some values (rounded to 3 decimals)."""

    median: float
    p95: float
    max: float

    @classmethod
    def of(cls, values: NDArrayFloat) -> "Spread":
        """The spread of (N,) values, N >= 1."""
        return cls(
            median=round(float(np.median(values)), 3),
            p95=round(float(np.percentile(values, 95)), 3),
            max=round(float(values.max()), 3),
        )


@dataclass(frozen=True)
class SyncResiduals:
    """How well streams were put on one clock, milliseconds.

    Attributes:
        keypoints_to_depth: gaps between keypoint stamps and the stamps of the depth images they were paired with.
        clock_fit: RMS residual of the two cameras' clock fits.
    """

    keypoints_to_depth: Spread
    clock_fit: float


@dataclass(frozen=True)
class ClockReport:
    """The rear camera's clock against the reference camera's.

    Attributes:
        rear_offset_ms: added to rear stamps at the start of the recording, ms (negative: the rear clock is ahead).
        rear_drift_ppm: rate of that offset, parts per million (negative: the rear clock runs fast).
        reference: the camera whose clock the sequence's stamps are in.
    """

    rear_offset_ms: float
    rear_drift_ppm: float
    reference: str = CLOCK_REFERENCE

    @classmethod
    def of(cls, clock: ClockMap) -> "ClockReport":
        """The report of a clock map (rounded to microseconds and 0.01 ppm)."""
        return cls(rear_offset_ms=round(clock.offset_s * 1e3, 3), rear_drift_ppm=round(clock.drift * 1e6, 2))


@dataclass(frozen=True)
class RobotReport:
    """The robot's poses, by source (`realim.format.sequence.PoseSource`)."""

    poses: int
    optimised_keyframe: int
    interpolated: int
    odometry: int

    @classmethod
    def of(cls, robot: RobotTrack) -> "RobotReport":
        """Counts of a robot track's poses."""

        def count(source: PoseSource) -> int:
            return int((robot.source == source).sum())

        return cls(
            poses=int(robot.t.size),
            optimised_keyframe=count(PoseSource.OPTIMISED_KEYFRAME),
            interpolated=count(PoseSource.INTERPOLATED),
            odometry=count(PoseSource.ODOMETRY),
        )


@dataclass(frozen=True)
class RtabmapReport:
    """The rtabmap database.

    Attributes:
        version: `Admin.version`.
        nodes: rows of the Node table.
        links: links by type number ("0" neighbour, "1" global closure, ...), pairs stored both ways counted once.
        optimised_poses: `Admin.opt_poses` were there and used.
        optimised_map: `Admin.opt_map` was there and used.
        depth_format: how keyframe depth is stored ("png", "rvl"), None without depth.
        parameters: the `Grid/`, `Rtabmap/` and `Reg/` parameters of the last `Info` row (empty without one).
    """

    version: str
    nodes: int
    links: dict[str, int]
    optimised_poses: bool
    optimised_map: bool
    depth_format: str | None
    parameters: dict[str, str]

    @classmethod
    def of(cls, db: RtabmapDatabase, *, optimised_poses: bool, map_from: OccupancyMapSource) -> "RtabmapReport":
        """The report of an open database, given what the conversion used of it."""
        kinds, counts = np.unique(db.links().types, return_counts=True)
        params = db.parameters
        return cls(
            version=db.version_text,
            nodes=db.count("Node"),
            links={str(int(k)): int(c) for k, c in zip(kinds, counts, strict=True)},
            optimised_poses=optimised_poses,
            optimised_map=map_from is OccupancyMapSource.OPT_MAP,
            depth_format=db.depth_format(),
            parameters={k: params[k] for k in sorted(params) if k.startswith(REPORTED_PARAMETERS)},
        )


@dataclass(frozen=True)
class EnvironmentReport:
    """The environment cloud and where the map came from."""

    cloud_points: int
    map_from: OccupancyMapSource


@dataclass(frozen=True)
class KeyframeCounts:
    """Keyframe images kept, per camera."""

    rear: int
    front: int

    @classmethod
    def of(cls, keyframes: Sequence[Keyframe]) -> "KeyframeCounts":
        """Counts of a sequence's keyframe images."""
        return cls(
            rear=sum(k.camera is Camera.REAR for k in keyframes), front=sum(k.camera is Camera.FRONT for k in keyframes)
        )


@dataclass(frozen=True)
class TopicReport:
    """One topic as read.

    Attributes:
        type: message type (ROS 2 style name, `pkg/msg/Name`).
        messages: messages read.
        rate_hz: median rate from the header stamps, Hz (0 for fewer than 2 distinct stamps).
        stamps_out_of_receive_order: messages whose stamp is older than the one received before it.
    """

    type: str
    messages: int
    rate_hz: float
    stamps_out_of_receive_order: int

    @classmethod
    def of(cls, info: TopicInfo, log: StampLog) -> "TopicReport":
        """The report of one stream's stamps."""
        by_bag = log.stamp_ns[np.argsort(log.bag_ns, kind="stable")]
        dt = np.diff(np.sort(log.stamp_ns)).astype(np.float64) * 1e-9
        return cls(
            type=info.msgtype,
            messages=int(log.stamp_ns.size),
            rate_hz=round(float(1.0 / np.median(dt)), 3) if dt.size and np.median(dt) > 0 else 0.0,
            stamps_out_of_receive_order=int((np.diff(by_bag) < 0).sum()),
        )


@dataclass(frozen=True)
class ConversionReport:
    """The report of one conversion (docs/convert.md, "The conversion report").

    Attributes:
        dropped_frames: per topic read (but /tf_static), frames missing by seq gaps (ROS 1) or stamp steps (ROS 2).
        sync_residual_ms: residuals of the stamp pairing and the clock fits, ms.
        track_coverage: lifted frames over keypoint messages, 0-1.
        warnings: what was skipped or assumed, one line each.
        clock: the rear camera's clock against the front's.
        keypoints: what became of the keypoint frames.
        robot: the robot's poses by source.
        rtabmap: the database.
        environment: the cloud and the map's origin.
        keyframes: keyframe images per camera.
        topics: per topic read.
        late_messages: messages whose stamp fell behind the reorder window.
        tolerant_scan: the bags were read with the tolerant scan (`--tolerant`).
    """

    dropped_frames: dict[str, int]
    sync_residual_ms: SyncResiduals
    track_coverage: float
    warnings: tuple[str, ...]
    clock: ClockReport
    keypoints: KeypointStats
    robot: RobotReport
    rtabmap: RtabmapReport
    environment: EnvironmentReport
    keyframes: KeyframeCounts
    topics: dict[str, TopicReport]
    late_messages: int
    tolerant_scan: bool

    def as_json(self) -> dict[str, Any]:
        """The report as a JSON object (schemas/report.schema.json)."""
        return {f.name: _jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)}


def _jsonable(value: Any) -> Any:
    """Records as objects (fields in order), enums as their values, tuples as lists."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def stream_rates_hz(rig: RigProfile) -> dict[Stream, float]:
    """The nominal rate of each stream whose drops are counted (not /tf_static), Hz."""
    return {
        Stream.DEPTH: rig.rear.rate_hz,
        Stream.INFO: rig.rear.rate_hz,
        Stream.FRONT_INFO: rig.front.rate_hz,
        Stream.KEYPOINTS: rig.keypoints.rate_hz,
        Stream.ODOMETRY: rig.odometry.rate_hz,
        Stream.COLOR: rig.rear.rate_hz,
    }


def dropped_frames(log: StampLog, rate_hz: float) -> int:
    """Frames missing from one stream: by seq gaps where every message has a seq (ROS 1), else by stamp steps.

    Args:
        log: the stream's stamps.
        rate_hz: its nominal rate (a step over 1.5 periods misses round(step / period) - 1 frames), Hz.
    """
    if log.seq.size > 1 and (log.seq >= 0).all():
        gaps = np.diff(np.sort(log.seq)) - 1
    else:  # no seq (ROS 2): count missing periods
        steps = np.diff(np.sort(log.stamp_ns)).astype(np.float64) * 1e-9 * rate_hz
        gaps = np.where(steps > _MISSING_PERIODS, np.rint(steps) - 1, 0)
    return int(gaps[gaps > 0].sum())


def stream_reports(
    stamps: Mapping[Stream, StampLog], topics: Mapping[Stream, str], infos: Mapping[str, TopicInfo], rig: RigProfile
) -> tuple[dict[str, int], dict[str, TopicReport]]:
    """Dropped frames and topic reports of the streams read, by topic, streams in the order of `stamps`."""
    rates = stream_rates_hz(rig)
    drops = {topics[s]: dropped_frames(log, rates[s]) for s, log in stamps.items() if s in rates}
    return drops, {topics[s]: TopicReport.of(infos[topics[s]], log) for s, log in stamps.items()}
