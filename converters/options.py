"""How to convert a recording: `ConvertOptions`."""

from dataclasses import dataclass, field

from realim.converters.detector import KeypointDetector
from realim.converters.environment import CloudParams, MapFallback
from realim.converters.keyframes import KEYFRAMES_PER_CAMERA
from realim.converters.lift import LiftParams
from realim.errors import ConvertError
from realim.raw.rig import RigProfile, load_rig

__all__ = ["ConvertOptions"]


@dataclass(frozen=True)
class ConvertOptions:
    """How to convert a recording.

    Attributes:
        rig: the rig profile (topics and roles).
        sequence_id: id of the sequence; default the output folder's name.
        building: building code; default the id up to its first underscore.
        actor: actor id.
        tolerant: read unindexed or truncated bags with the tolerant scan.
        force: replace an existing output folder.
        detector: run this detector on rear colour images instead of reading the keypoint topic.
        lift: lifting settings.
        cloud: environment cloud settings.
        threads: threads decoding depth images.
        keyframes: keyframe images kept per camera at most (`KEYFRAME_GAP_S` apart at least); 0 keeps none.
        map_fallback: where the occupancy map comes from when the database has no Admin.opt_map.
        progress: show a progress bar.
    """

    rig: RigProfile = field(default_factory=load_rig)
    sequence_id: str | None = None
    building: str | None = None
    actor: str = "unknown"
    tolerant: bool = False
    force: bool = False
    detector: KeypointDetector | None = None
    lift: LiftParams = field(default_factory=LiftParams)
    cloud: CloudParams = field(default_factory=CloudParams)
    threads: int = 2
    keyframes: int = KEYFRAMES_PER_CAMERA
    map_fallback: MapFallback = MapFallback.AUTO
    progress: bool = False

    def __post_init__(self) -> None:
        if self.keyframes < 0 or self.threads < 1:
            msg = f"convert: keyframes {self.keyframes}, threads {self.threads}; use keyframes >= 0, threads >= 1"
            raise ConvertError(msg)
