"""Raw recordings of the Sim-IM rig (`realim synth raw`): real-format ROS bags, an rtabmap database, the truth.

One recording per simulated sequence, in its own folder:

```
<out>/<id>/
  <id>_<UTC start>.bag            ROS1 bag(s) (split: _0.bag, _1.bag, ...; unfinished: .bag.active)
  <id>.db                         rtabmap database, schema 0.20, 0.22 or 0.23 (--rtabmap-schema)
  <id>.mcap                       plain MCAP, ROS 1 profile            (--formats mcap)
  <id>_ros2_sqlite3/, <id>_ros2_mcap/   rosbag2 folders             (--formats ros2-sqlite3,ros2-mcap)
  recording.json                  what was simulated: rig, formats, faults, seeds, files
  truth/                          the canonical sequence the recording was made from
```

A recording is made in stages, each a function of the ones before (docs/sim/README.md, "Raw recordings"):
the rig's sample times (`realim.sim.schedule`), the localisation stack's odometry and keyframes
(`realim.sim.slam`), the IMU (`realim.sim.imu`), every event in receive order (`realim.sim.events`); then one
pass over the events renders each camera frame once (`realim.sim.frames`, ahead of use in worker processes:
`realim.sim.prefetch`), builds each message (`realim.sim.messages`) into every container
(`realim.sim.rosout`) and each keyframe into the database (`realim.sim.database`); last the manifest
(`realim.sim.manifest`). The topics, rates, frames, message types and cameras are the rig profile's
(realim/raw/rigs/jiang2024.yaml by default). docs/convert.md describes the recording.
"""

import dataclasses
import datetime
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, TypeVar

import numpy as np
from tqdm import tqdm

from realim.errors import SimError
from realim.format.sequence import Sequence, write_sequence
from realim.io import atomic_dir, write_json
from realim.raw.rig import RigProfile
from realim.raw.rosmsgs import RosVersion
from realim.raw.rtabmap.grid import GridParams
from realim.sim.actor import ActorBody
from realim.sim.building import Building
from realim.sim.database import DatabaseRecorder, RtabmapRelease
from realim.sim.events import FRAME_OF, EventKind, Events, make_events
from realim.sim.frames import FrameMaker, FrameOptions
from realim.sim.imu import simulate_imu
from realim.sim.keypoints import KeypointModel
from realim.sim.manifest import RECORDING_FILE, Faults, RecordedFile, RecordingManifest
from realim.sim.messages import MessageMaker, recorded_topics
from realim.sim.prefetch import Prefetcher
from realim.sim.realsense import T_base_imu
from realim.sim.robot import SIM_IM_RIG
from realim.sim.rosout import BagFormat, Compression, MessageFactory, Sink, Topic, open_sinks
from realim.sim.schedule import make_schedule
from realim.sim.slam import SlamRun, simulate_slam
from realim.sim.synth import SynthConfig, simulated_sequences

__all__ = ["RECORDING_FILE", "TRUTH_DIR", "RawConfig", "parse_formats", "record_sequence", "synth_raw"]

TRUTH_DIR: Final = "truth"


@dataclass(frozen=True)
class RawConfig:
    """How `realim synth raw` records.

    Attributes:
        rig: the rig profile (topics, rates, cameras); default Sim-IM's, realim/raw/rigs/jiang2024.yaml.
        formats: containers to write the same messages into.
        compression: ROS1 chunk compression.
        split_mb: split the ROS1 bag every this many MB of messages (0: one bag).
        drop_rate: chance that the recorder drops an image message (seq gaps), per message.
        clock_offset_ms: rear camera clock ahead of the front's at the start, ms.
        clock_drift_ppm: rear camera clock running fast by this much, parts per million.
        unindexed: leave the last ROS1 bag unfinished (`.bag.active`, no index), as a killed recorder does.
        unclean_shutdown: rtabmap killed: no Admin.opt_* and no Info row in the database.
        rvl: store keyframe depth as RVL (rtabmap 0.21.10+) rather than 16-bit PNG; None: the release's default
            (RVL from 0.21). Always set once made.
        rtabmap_schema: the rtabmap release (schema generation) the database comes from; None: 0.21 with RVL
            depth, else 0.20. Always set once made.
        raw_images: record sensor_msgs/Image instead of the compressed transports.
        keypoints: the simulated detector's noise and misses.
        render_block: cast the building on blocks of this many pixels (upsampled); the person and rtabmap's
            keyframes are always rendered per pixel.
        png_level: zlib level of compressedDepth PNGs (compressed_depth_image_transport `png_level`).
        workers: processes rendering frames ahead (1: render in this process).
    """

    rig: RigProfile = SIM_IM_RIG
    formats: tuple[BagFormat, ...] = (BagFormat.ROS1,)
    compression: Compression = Compression.NONE
    split_mb: float = 0.0
    drop_rate: float = 0.0
    clock_offset_ms: float = 0.0
    clock_drift_ppm: float = 0.0
    unindexed: bool = False
    unclean_shutdown: bool = False
    rvl: bool | None = None
    rtabmap_schema: RtabmapRelease | None = None
    raw_images: bool = False
    keypoints: KeypointModel = field(default_factory=KeypointModel)
    render_block: int = 2
    png_level: int = 1
    workers: int = 1

    def __post_init__(self) -> None:
        try:  # plain strings are accepted too: "ros1", "lz4"
            object.__setattr__(self, "formats", tuple(BagFormat(f) for f in self.formats))
            object.__setattr__(self, "compression", Compression(self.compression))
        except ValueError as err:
            raise SimError(_choice_message(err)) from err
        self._resolve_rtabmap()
        if not self.formats or len(set(self.formats)) != len(self.formats):
            msg = f"synth raw: --formats {','.join(self.formats)} must name each format once, at least one"
            raise SimError(msg)
        if not 0 <= self.drop_rate <= 0.5:
            msg = f"synth raw: --drop-rate {self.drop_rate} is outside 0..0.5"
            raise SimError(msg)
        if self.split_mb < 0 or not math.isfinite(self.split_mb):
            msg = f"synth raw: --split-mb {self.split_mb} must be >= 0 (0: no split)"
            raise SimError(msg)
        if abs(self.clock_offset_ms) > 10_000 or abs(self.clock_drift_ppm) > 10_000:
            msg = "synth raw: --clock-offset-ms and --clock-drift-ppm must be within +-10000"
            raise SimError(msg)
        if (self.unindexed or self.split_mb or self.compression is not Compression.NONE) and (
            BagFormat.ROS1 not in self.formats
        ):
            msg = "synth raw: --unindexed, --split-mb and --compression apply to ROS1 bags; add ros1 to --formats"
            raise SimError(msg)
        if not (1 <= self.workers <= 16 and 0 <= self.png_level <= 9 and 1 <= self.render_block <= 8):
            msg = "synth raw: workers 1-16, png_level 0-9 and render_block 1-8"
            raise SimError(msg)

    def _resolve_rtabmap(self) -> None:
        """Fill in the release and depth codec left to their defaults (0.20 PNG; 0.21 and later RVL)."""
        release = self.rtabmap_schema
        if release is None:
            release = RtabmapRelease.V0_21 if self.rvl else RtabmapRelease.V0_20
        try:
            release = RtabmapRelease(release)
        except ValueError:
            choices = ", ".join(r.value for r in RtabmapRelease)
            msg = f"synth raw: --rtabmap-schema {release} is not one of {choices}"
            raise SimError(msg) from None
        rvl = release.has_rvl if self.rvl is None else self.rvl
        if rvl and not release.has_rvl:
            msg = "synth raw: RVL depth needs rtabmap 0.21.10+; use --rtabmap-schema 0.21 or later, or --png-depth"
            raise SimError(msg)
        object.__setattr__(self, "rtabmap_schema", release)
        object.__setattr__(self, "rvl", rvl)

    @property
    def rtabmap_version(self) -> str:
        """The release the database's Admin.version names (`rtabmap_schema` is set once the config is made)."""
        return (self.rtabmap_schema or RtabmapRelease.V0_20).version

    @property
    def faults(self) -> Faults:
        """The faults asked for, as the manifest records them."""
        return _fields_of(self, Faults)

    @property
    def frame_options(self) -> FrameOptions:
        """How camera frames are encoded."""
        return _fields_of(self, FrameOptions)


_Part = TypeVar("_Part", Faults, FrameOptions)


def _fields_of(config: RawConfig, cls: type[_Part]) -> _Part:
    """The record `cls` made of the configuration's fields of the same names (a stage takes only its part)."""
    return cls(**{f.name: getattr(config, f.name) for f in dataclasses.fields(cls)})


def _choice_message(err: ValueError) -> str:
    return (
        f"synth raw: {err}; formats are {', '.join(f.value for f in BagFormat)}, "
        f"compressions {', '.join(c.value for c in Compression)}"
    )


def parse_formats(text: str) -> tuple[BagFormat, ...]:
    """The containers of a comma-separated list ("ros1,mcap"), as `--formats` gives them.

    Raises:
        SimError: a name is not a format.
    """
    try:
        return tuple(BagFormat(f.strip()) for f in text.split(",") if f.strip())
    except ValueError as err:
        raise SimError(_choice_message(err)) from err


def _write_pass(
    events: Events,
    frames: Prefetcher,
    messages: MessageMaker,
    topics: dict[EventKind, Topic],
    sinks: dict[RosVersion, list[Sink]],
    db: DatabaseRecorder,
    slam: SlamRun,
    bar: "tqdm[None]",
) -> None:
    """Every event in receive order: each message serialised once per ROS version into its sinks, each node
    into the database (so a grid map message shows the nodes processed before it)."""
    factories = {version: MessageFactory(version) for version in sinks}
    for recv_ns, kind, i in events.items():
        product = frames.get((FRAME_OF[kind], i)) if kind in FRAME_OF else None
        if kind is EventKind.DB_NODE:
            if product is None or product.node is None or product.cells_base is None:
                msg = f"front frame {i} is a keyframe but was made without its node"
                raise SimError(msg)
            db.add_node(product.node, product.cells_base, slam.T_map_base_key[product.node.id - 1])
        else:
            grid = db.grid() if kind is EventKind.GRID_MAP else None
            for version, f in factories.items():
                data = f.serialize(messages.message(f, kind, i, product, grid))
                for sink in sinks[version]:
                    sink.write(topics[kind], recv_ns, data)
        bar.update()


def _record(
    folder: Path,
    truth: Sequence,
    building: Building,
    body: ActorBody,
    raw: RawConfig,
    seed: tuple[int, ...],
    *,
    progress: bool,
) -> RecordingManifest:
    """Write a recording's bags and database into an existing folder; returns its manifest."""
    rig, robot, sequence_id = raw.rig, truth.robot, truth.meta.id
    schedule = make_schedule(robot.t, rig, clock_offset_ms=raw.clock_offset_ms, clock_drift_ppm=raw.clock_drift_ppm)
    slam = simulate_slam(robot, schedule, rig, seed)
    imu = simulate_imu(
        schedule.imu_t, robot.t, robot.T_map_base, T_base_imu(rig), np.random.default_rng([*seed, 0x1A0])
    )
    events = make_events(
        schedule, slam, np.random.default_rng([*seed, 0x5A11]), keypoints=raw.keypoints, drop_rate=raw.drop_rate
    )
    start = datetime.datetime.fromtimestamp(schedule.t0, tz=datetime.UTC)
    sinks = open_sinks(
        folder,
        sequence_id,
        f"{sequence_id}_{start:%Y-%m-%d-%H-%M-%S}",
        raw.formats,
        compression=raw.compression,
        split_bytes=int(raw.split_mb * 1e6),
        unindexed_last=raw.unindexed,
    )
    version = raw.rtabmap_version
    cell_m = GridParams.from_parameters(rig.rtabmap_parameters).cell_m
    db = DatabaseRecorder(folder / f"{sequence_id}.db", version, cell_m, np.random.default_rng([*seed, 0x57A7]))
    maker = FrameMaker(truth, building, body, rig, schedule, slam, raw.frame_options, seed)
    with (
        Prefetcher(maker, events.frame_uses(), raw.workers) as frames,
        tqdm(
            total=events.kind.size,
            desc=sequence_id,
            unit="msg",
            disable=not progress,
            dynamic_ncols=True,
            mininterval=0.5,
        ) as bar,
    ):
        topics = recorded_topics(rig, raw_images=raw.raw_images)
        _write_pass(events, frames, MessageMaker(rig, schedule, slam, imu), topics, sinks, db, slam, bar)
    paths = [p for group in sinks.values() for sink in group for p in sink.close()]
    closed_s = float(robot.t[-1]) + 1.0
    paths.append(db.close(slam, rig, clean=not raw.unclean_shutdown, rvl=bool(raw.rvl), closed_s=closed_s))
    return RecordingManifest(
        id=sequence_id,
        building=truth.meta.building,
        actor=truth.meta.actor,
        rig=rig.name,
        start_s=schedule.t0,
        duration_s=float(robot.t[-1] - schedule.t0),
        formats=raw.formats,
        files=tuple(RecordedFile.of(p) for p in paths),
        rtabmap_version=version,
        keyframes=int(slam.keyframes.size),
        faults=raw.faults,
        keypoints=raw.keypoints,
        raw_images=raw.raw_images,
        render_block=raw.render_block,
        seed=seed,
        truth=TRUTH_DIR,
    )


def record_sequence(
    folder: Path,
    truth: Sequence,
    building: Building,
    body: ActorBody,
    raw: RawConfig,
    seed: tuple[int, ...],
    *,
    progress: bool = False,
) -> Path:
    """Write one raw recording of a simulated sequence into a new folder (see the module docstring).

    Args:
        folder: the recording folder to create (must not exist).
        truth: the simulated sequence (truth tracks, building map), simulated with `raw.rig`'s cameras.
        building: its building (mesh for rendering).
        body: the actor.
        raw: how to record.
        seed: seed of every random choice of the recording.
        progress: show a progress bar.

    Returns:
        The folder.

    Raises:
        OutputExistsError: the folder exists.
        SimError: the truth records other cameras than the rig's.
    """
    rig_cameras = {"rear": raw.rig.rear.mounted, "front": raw.rig.front.mounted}
    if truth.meta.cameras != rig_cameras:
        msg = (
            f"truth {truth.meta.id} records other cameras than rig {raw.rig.name}; "
            "simulate it with simulated_sequences(config, rig=raw.rig)"
        )
        raise SimError(msg)
    with atomic_dir(folder) as tmp:
        manifest = _record(tmp, truth, building, body, raw, seed, progress=progress)
        write_sequence(truth, tmp / TRUTH_DIR)
        write_json(tmp / RECORDING_FILE, manifest.to_json())
    return folder


def synth_raw(out: Path, config: SynthConfig, raw: RawConfig, *, progress: bool = True) -> Path:
    """Simulate every sequence of a configuration as a raw recording under `out` (written atomically); the
    truth beside each records the cameras of `raw.rig`.

    Raises:
        OutputExistsError: `out` exists already.
    """
    with atomic_dir(out) as tmp:
        for plan, building, body, truth in simulated_sequences(config, rig=raw.rig):
            record_sequence(tmp / plan.id, truth, building, body, raw, (*plan.seed, 0x4A57), progress=progress)
    return out
