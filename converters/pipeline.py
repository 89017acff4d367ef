"""One raw recording (ROS bags + rtabmap database) -> one canonical sequence: the stages, in order.

1. topics (`topics`), 2. the streaming pass with depth pairing (`stream`, `pairing`), 3. the rear clock
(`clock`), 4. robot poses (`robot`, `poses`), 5. the person lifted and cleaned (`person`, `lift`), 6. the
environment and front keyframes from the database, built on a thread beside 2-5 (`database`, `environment`),
7. rear keyframe images (`keyframes`), 8. the report (`report`), 9. the sequence written atomically (`output`),
with the inputs' sha256 hashed on a thread of its own (`provenance`). Each stage takes what it needs as
arguments and returns frozen records. docs/convert.md is the user guide.
"""

import threading
from collections.abc import Sequence as Seq
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from realim.converters.cameras import recorded_cameras
from realim.converters.clock import rear_clock
from realim.converters.database import DatabaseProducts, from_database
from realim.converters.keyframes import rear_keyframes
from realim.converters.options import ConvertOptions
from realim.converters.output import write_replacing
from realim.converters.person import person_track
from realim.converters.provenance import InputHashes
from realim.converters.report import (
    ClockReport,
    ConversionReport,
    EnvironmentReport,
    KeyframeCounts,
    RobotReport,
    RtabmapReport,
    Spread,
    SyncResiduals,
    stream_reports,
)
from realim.converters.robot import robot_poses
from realim.converters.stream import stream_recording
from realim.converters.topics import Stream, resolve_topics
from realim.format.camera import MountedCamera
from realim.format.keyframes import Keyframe
from realim.format.maps import OccupancyGrid
from realim.format.sequence import HumanTrack, PointCloud, RobotTrack, Sequence, SequenceMeta
from realim.io import refuse_existing
from realim.raw.bags import Recording
from realim.raw.rtabmap.reader import RtabmapDatabase

__all__ = ["convert_recording"]


@dataclass(frozen=True)
class _Converted:
    """Everything of the sequence but its provenance."""

    human: HumanTrack
    robot: RobotTrack
    grid: OccupancyGrid
    cloud: PointCloud
    keyframes: tuple[Keyframe, ...]
    cameras: dict[str, MountedCamera]
    report: ConversionReport


def _convert_open(
    rec: Recording, db: RtabmapDatabase, products: "Future[DatabaseProducts]", options: ConvertOptions
) -> _Converted:
    """Stages 1-8 on the open recording and database, `products` being built beside them."""
    rig, o = options.rig, options
    topics = resolve_topics(rec, rig, detector=o.detector is not None, keyframes=o.keyframes > 0)
    streamed = stream_recording(
        rec,
        topics.topic,
        rig,
        lift=o.lift,
        threads=o.threads,
        detector=o.detector,
        keep_color=o.keyframes > 0,
        progress=o.progress,
    )
    clock = rear_clock(streamed.stamps.get(Stream.INFO), streamed.stamps.get(Stream.FRONT_INFO))
    robot = robot_poses(streamed.odometry, db, base_frame=rig.base_frame, odometry_topic=topics.topic[Stream.ODOMETRY])
    T_base_rear = streamed.tree.lookup(rig.base_frame, streamed.camera_frame)
    human, keypoint_stats = person_track(
        streamed.frames,
        streamed.windows,
        streamed.cameras,
        clock.clock,
        robot.track,
        T_base_rear,
        rig.keypoints.rate_hz,
        o.lift,
    )
    built = products.result()
    front_s = np.array([k.stamp_s for k in built.front])
    rear = rear_keyframes(rec, streamed.color, topics.topic.get(Stream.COLOR, ""), clock.clock, front_s)
    keyframes = (*built.front, *rear.keyframes)
    drops, topic_reports = stream_reports(streamed.stamps, topics.topic, rec.topics, rig)
    gaps_ms = streamed.depth_gap_ns[streamed.depth_gap_ns >= 0] * 1e-6
    report = ConversionReport(
        dropped_frames=drops,
        sync_residual_ms=SyncResiduals(
            keypoints_to_depth=Spread.of(gaps_ms), clock_fit=round(clock.clock.residual_s * 1e3, 3)
        ),
        track_coverage=round(keypoint_stats.lifted_frames / max(keypoint_stats.messages, 1), 4),
        warnings=(
            *topics.warnings,
            *clock.warnings,
            *robot.warnings,
            *built.warnings,
            *rear.warnings,
            *rec.warnings,
            *db.warnings,
            *built.db_warnings,
        ),
        clock=ClockReport.of(clock.clock),
        keypoints=keypoint_stats,
        robot=RobotReport.of(robot.track),
        rtabmap=RtabmapReport.of(db, optimised_poses=robot.optimised, map_from=built.map_from),
        environment=EnvironmentReport(cloud_points=int(built.cloud.points_map.shape[0]), map_from=built.map_from),
        keyframes=KeyframeCounts.of(keyframes),
        topics=topic_reports,
        late_messages=rec.late,
        tolerant_scan=o.tolerant,
    )
    cameras = recorded_cameras(built.front_camera, streamed.cameras, T_base_rear)
    return _Converted(human, robot.track, built.grid, built.cloud, keyframes, cameras, report)


def convert_recording(bags: Seq[Path], database: Path, out: Path, options: ConvertOptions | None = None) -> Path:
    """Convert one recording into a canonical sequence folder.

    Args:
        bags: the recording's ROS1 bags (all parts of a split recording), or one rosbag2 folder or MCAP file.
        database: its rtabmap database (opened read-only).
        out: the sequence folder to write (written aside and renamed into place).
        options: rig, names and settings (default `ConvertOptions()`: the default rig).

    Returns:
        `out`.

    Raises:
        ConvertError: the recording cannot be converted (missing topic, wrong type, unindexed or damaged bag,
            unsupported database schema, no person lifted, ...); nothing is written.
        OutputExistsError: `out` exists and `options.force` is off.
    """
    bags, database, out = [Path(b) for b in bags], Path(database), Path(out)
    options = options or ConvertOptions()
    if not options.force:
        refuse_existing(out)
    seq_id = options.sequence_id or out.name
    hashes = InputHashes([*bags, database])
    # The environment needs only the database: it is built on a thread of its own beside the stream.
    env_pool, stop = ThreadPoolExecutor(1), threading.Event()
    try:
        products = env_pool.submit(
            from_database,
            database,
            options.cloud,
            options.rig.rtabmap_parameters,
            options.keyframes,
            stop,
            map_fallback=options.map_fallback,
        )
        with Recording(bags, tolerant=options.tolerant) as rec, RtabmapDatabase(database) as db:
            done = _convert_open(rec, db, products, options)
            kind = rec.kind.value
    finally:
        stop.set()  # on an error or Ctrl-C the cloud is not needed: stop after the current keyframe
        env_pool.shutdown(wait=True, cancel_futures=True)
    meta = SequenceMeta(
        id=seq_id,
        building=options.building or seq_id.split("_")[0],
        actor=options.actor,
        rig=options.rig.name,
        source={
            "kind": kind,
            "files": [f.as_json() for f in hashes.result()],
            "rtabmap": {"version": done.report.rtabmap.version, "file": database.name},
        },
        report=done.report.as_json(),
        description=f"converted by realim from {', '.join(p.name for p in bags)} and {database.name}",
        cameras=done.cameras,
    )
    seq = Sequence(
        meta=meta, human=done.human, robot=done.robot, grid=done.grid, cloud=done.cloud, keyframes=done.keyframes
    )
    return write_replacing(seq, out, force=options.force)
