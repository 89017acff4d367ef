"""recording.json: what a simulated raw recording holds and how it was made (rig, containers, faults, seeds)."""

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from realim.sim.keypoints import KeypointModel
from realim.sim.rosout import BagFormat, Compression

__all__ = ["RECORDING_FILE", "Faults", "RecordedFile", "RecordingManifest"]

RECORDING_FILE: Final = "recording.json"
FORMAT: Final = "realim-raw-recording"
FORMAT_VERSION: Final = 1


@dataclass(frozen=True)
class Faults:
    """The faults a recording was made with (docs/convert.md).

    Attributes:
        drop_rate: chance that the recorder dropped an image message.
        clock_offset_ms: rear camera clock ahead of the front's at the start, ms.
        clock_drift_ppm: rear camera clock running fast, parts per million.
        compression: ROS1 chunk compression.
        split_mb: ROS1 bags split every this many MB (0: one bag).
        unindexed: the last ROS1 bag is unfinished (`.bag.active`).
        unclean_shutdown: rtabmap was killed (no optimised poses, map or Info in the database).
    """

    drop_rate: float
    clock_offset_ms: float
    clock_drift_ppm: float
    compression: Compression
    split_mb: float
    unindexed: bool
    unclean_shutdown: bool


@dataclass(frozen=True)
class RecordedFile:
    """A file or folder of the recording and its size in bytes (a folder's: all its files)."""

    name: str
    bytes: int

    @classmethod
    def of(cls, path: Path) -> "RecordedFile":
        """The entry of a written file or folder."""
        size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size
        return cls(path.name, size)


@dataclass(frozen=True)
class RecordingManifest:
    """One recording's recording.json.

    Attributes:
        id: the sequence id.
        building: building code.
        actor: actor name.
        rig: rig profile name.
        start_s: first stamp, seconds since epoch.
        duration_s: span of the truth, seconds.
        formats: the containers written.
        files: every file and folder written (bags, MCAP, rosbag2 folders, database).
        rtabmap_version: the release the database claims.
        keyframes: rtabmap nodes.
        faults: the faults simulated.
        keypoints: the detector's noise model.
        raw_images: images recorded as sensor_msgs/Image rather than compressed.
        render_block: block edge of the coarse static render.
        seed: seed of every random choice of the recording.
        truth: folder of the canonical truth sequence, relative to the recording.
    """

    id: str
    building: str
    actor: str
    rig: str
    start_s: float
    duration_s: float
    formats: tuple[BagFormat, ...]
    files: tuple[RecordedFile, ...]
    rtabmap_version: str
    keyframes: int
    faults: Faults
    keypoints: KeypointModel
    raw_images: bool
    render_block: int
    seed: tuple[int, ...]
    truth: str

    def to_json(self) -> dict[str, Any]:
        """The JSON document."""
        faults = dataclasses.asdict(self.faults)
        faults["compression"] = self.faults.compression.value
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "id": self.id,
            "building": self.building,
            "actor": self.actor,
            "rig": self.rig,
            "start_s": self.start_s,
            "duration_s": self.duration_s,
            "formats": [f.value for f in self.formats],
            "files": [{"name": f.name, "bytes": f.bytes} for f in self.files],
            "rtabmap": {
                "version": self.rtabmap_version,
                "keyframes": self.keyframes,
                "clean_shutdown": not self.faults.unclean_shutdown,
            },
            "faults": faults,
            "keypoints": dataclasses.asdict(self.keypoints),
            "images": "raw" if self.raw_images else "compressed",
            "render_block": self.render_block,
            "seed": list(self.seed),
            "truth": self.truth,
        }
