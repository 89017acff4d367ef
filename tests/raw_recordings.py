"""Small raw recordings made by the project's own simulator, shared by the sim and converter tests.

Each is made once per test session (cached here, so test modules in several folders share it) under the
session's temporary directory. Resolution is lowered (the rig scaled by RIG_SCALE, same field of view) where
a test is about logic or accuracy rather than format fidelity; tests of the default rig's format read its
profile, not a recording.
"""

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Final

import pytest

from realim.raw.rig import RigProfile, load_rig, scaled_rig
from realim.sim.keypoints import NOISE_FREE, KeypointModel
from realim.sim.recording import RawConfig, synth_raw
from realim.sim.rosout import BagFormat, Compression
from realim.sim.synth import SynthConfig

RIG_SCALE: Final = 0.25
ACCURACY_SCALE: Final = 0.5
SEQ: Final = "ha_f1_seq1"

_CACHE: dict[str, Path] = {}


def small_rig(scale: float = RIG_SCALE) -> RigProfile:
    """The default rig at lower resolution."""
    return scaled_rig(load_rig(), scale)


@dataclass(frozen=True)
class Recipe:
    """How one of RECORDINGS is made.

    Attributes:
        minutes: length of the simulated sequence, minutes.
        seed: the simulation's seed.
        rig_scale: resolution of the rig the recording is made with, relative to the default rig.
        raw: the recorder's options; its rig is replaced by the scaled rig.
    """

    minutes: float
    seed: int
    rig_scale: float
    raw: RawConfig = field(default_factory=RawConfig)

    def configs(self) -> tuple[SynthConfig, RawConfig]:
        """The simulation's and the recorder's settings, the recorder on the scaled rig."""
        synth = SynthConfig(buildings=1, sequences_per_building=1, minutes=self.minutes, seed=self.seed)
        return synth, replace(self.raw, rig=small_rig(self.rig_scale))


RECORDINGS: Final[dict[str, Recipe]] = {
    # every container, default detector noise: format and reader tests
    "formats": Recipe(
        0.1,
        3,
        RIG_SCALE,
        RawConfig(formats=(BagFormat.ROS1, BagFormat.ROS2_SQLITE3, BagFormat.ROS2_MCAP, BagFormat.MCAP)),
    ),
    # every fault at once: dropped frames, clock offset and drift, LZ4 split bags with an unfinished last part,
    # RVL depth, rtabmap killed before its clean shutdown
    "faulty": Recipe(
        0.1,
        4,
        RIG_SCALE,
        RawConfig(
            compression=Compression.LZ4,
            split_mb=2.0,
            unindexed=True,
            drop_rate=0.05,
            clock_offset_ms=40.0,
            clock_drift_ppm=100.0,
            rvl=True,
            unclean_shutdown=True,
        ),
    ),
    "bz2": Recipe(0.1, 5, RIG_SCALE, RawConfig(compression=Compression.BZ2)),
    # accuracy against truth, at half resolution
    "noise_free": Recipe(0.15, 1, ACCURACY_SCALE, RawConfig(keypoints=NOISE_FREE)),
    "noisy": Recipe(0.15, 2, ACCURACY_SCALE, RawConfig(keypoints=KeypointModel(), clock_offset_ms=25.0)),
}


def recording(factory: pytest.TempPathFactory, name: str) -> Path:
    """The recording folder of one of RECORDINGS (made on first use in this session)."""
    if name not in _CACHE:
        out = factory.getbasetemp() / "raw" / name
        synth_raw(out, *RECORDINGS[name].configs(), progress=False)
        _CACHE[name] = out / SEQ
    return _CACHE[name]


def rig_of(name: str) -> RigProfile:
    """The rig a recording was made with."""
    return small_rig(RECORDINGS[name].rig_scale)


def converted(factory: pytest.TempPathFactory, name: str, container: str = "ros1") -> Path:
    """The canonical sequence converted from one container of a recording (made on first use)."""
    from realim.converters.convert import ConvertOptions, convert_recording

    key = f"{name}:{container}"
    if key not in _CACHE:
        rec = recording(factory, name)
        inputs = {
            "ros1": sorted([*rec.glob("*.bag"), *rec.glob("*.bag.active")]),
            "ros2-sqlite3": [rec / f"{SEQ}_ros2_sqlite3"],
            "ros2-mcap": [rec / f"{SEQ}_ros2_mcap"],
            "mcap": [rec / f"{SEQ}.mcap"],
        }[container]
        out = factory.getbasetemp() / "converted" / name / container / SEQ
        tolerant = any(p.name.endswith(".active") for p in inputs)
        convert_recording(inputs, rec / f"{SEQ}.db", out, ConvertOptions(rig=rig_of(name), tolerant=tolerant))
        _CACHE[key] = out
    return _CACHE[key]


def empty_bag(path: Path, rig: RigProfile) -> Path:
    """A ROS1 bag with the rig's keypoint and rear depth connections but no messages (a recorder stopped at once)."""
    from rosbags.rosbag1 import Writer

    from realim.raw.rosmsgs import KEYPOINTS_TYPE, RosVersion, typestore

    with Writer(path) as w:
        for topic, msgtype in (
            (rig.keypoints.topic, KEYPOINTS_TYPE),
            (rig.rear.depth.recorded_topic, "sensor_msgs/msg/CompressedImage"),
        ):
            w.add_connection(topic, msgtype, typestore=typestore(RosVersion.ROS1))
    return path
