"""Which topic of a recording plays which part: the rig's candidates, checked for presence, type and messages.

A rig names each stream by its base topic; a recording may carry it under any of its transports (raw,
`compressed`, `compressedDepth`) or, for camera_info, under the colour or the aligned-depth namespace. The
first candidate present wins; its type must be one the converter reads.
"""

from dataclasses import dataclass
from enum import StrEnum
from typing import Final

from realim.errors import ConvertError
from realim.raw.bags import Recording
from realim.raw.rig import RigProfile, Transport, transport_topic
from realim.raw.rosmsgs import KEYPOINTS_TYPE, TFMESSAGE

__all__ = ["CAMERA_INFO", "COMPRESSED", "IMAGE", "ODOMETRY", "Stream", "Topics", "resolve_topics"]

IMAGE: Final = "sensor_msgs/msg/Image"
COMPRESSED: Final = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO: Final = "sensor_msgs/msg/CameraInfo"
ODOMETRY: Final = "nav_msgs/msg/Odometry"
_LISTED_AT_MOST: Final = 400  # characters of the recording's topic list quoted in an error


class Stream(StrEnum):
    """The part a topic plays in the conversion."""

    DEPTH = "depth"  # rear aligned depth images
    INFO = "info"  # rear camera_info
    FRONT_INFO = "front_info"  # front camera_info (its receive times give the front clock)
    ODOMETRY = "odometry"
    TF_STATIC = "tf_static"
    KEYPOINTS = "keypoints"  # the 2D keypoint topic (absent when a detector runs)
    COLOR = "color"  # rear colour images (for the detector and the rear keyframe images)


@dataclass(frozen=True)
class Topics:
    """The topic read for each stream, and what resolving them assumed.

    Attributes:
        topic: topic name per stream present, in `Stream` order.
        warnings: optional streams that are missing, and what the conversion does without them.
    """

    topic: dict[Stream, str]
    warnings: tuple[str, ...]


def _need(
    rec: Recording, rig: RigProfile, what: str, candidates: list[str], types: set[str], *, required: bool = True
) -> str | None:
    """The first candidate topic present, its type checked; None if absent and optional.

    Raises:
        ConvertError: the topic has another type, has no messages, or (if required) none of the candidates is there.
    """
    for topic in candidates:
        info = rec.topics.get(topic)
        if info is None:
            continue
        if info.msgtype not in types:
            msg = (
                f"{rec.files[0].name}: topic {topic} ({what}) has type {info.msgtype}; rig {rig.name} "
                f"expects {' or '.join(sorted(types))}"
            )
            raise ConvertError(msg)
        if required and info.count == 0:
            msg = f"{rec.files[0].name}: topic {topic} ({what}) has no messages; the recording is empty"
            raise ConvertError(msg)
        return topic
    if not required:
        return None
    have = ", ".join(sorted(rec.topics)) or "no topics at all"
    if len(have) > _LISTED_AT_MOST:
        have = have[:_LISTED_AT_MOST] + ", ..."
    msg = (
        f"{rec.files[0].name}: no topic {' or '.join(candidates)} ({what}, rig {rig.name}); the recording "
        f"has: {have}; pass --rig for another profile"
    )
    raise ConvertError(msg)


def resolve_topics(rec: Recording, rig: RigProfile, *, detector: bool, keyframes: bool) -> Topics:
    """The topics to read from a recording.

    Args:
        rec: the open recording.
        rig: the rig profile naming the topics.
        detector: a detector runs on rear colour images (then colour is required and no keypoint topic is read).
        keyframes: rear keyframe images are wanted (colour is read if present).

    Raises:
        ConvertError: a required topic is missing, empty or of the wrong type (one line naming it and the rig).
    """
    rear = rig.rear
    depth = [
        rear.depth.topic,
        transport_topic(rear.depth.topic, Transport.COMPRESSED_DEPTH),
        transport_topic(rear.depth.topic, Transport.COMPRESSED),
    ]
    found: dict[Stream, str | None] = {
        Stream.DEPTH: _need(rec, rig, "rear aligned depth", depth, {IMAGE, COMPRESSED}),
        Stream.INFO: _need(rec, rig, "rear camera_info", [rear.depth.info_topic, rear.color.info_topic], {CAMERA_INFO}),
        Stream.FRONT_INFO: _need(
            rec,
            rig,
            "front camera_info",
            [rig.front.color.info_topic, rig.front.depth.info_topic],
            {CAMERA_INFO},
            required=False,
        ),
        Stream.ODOMETRY: _need(rec, rig, "odometry", [rig.odometry.topic], {ODOMETRY}),
        Stream.TF_STATIC: _need(rec, rig, "static transforms", [rig.tf_static_topic], {TFMESSAGE}),
    }
    warnings = []
    if not detector:
        found[Stream.KEYPOINTS] = _need(rec, rig, "2D keypoints", [rig.keypoints.topic], {KEYPOINTS_TYPE})
    if detector or keyframes:
        color = [transport_topic(rear.color.topic, Transport.COMPRESSED), rear.color.topic]
        found[Stream.COLOR] = _need(rec, rig, "rear colour", color, {IMAGE, COMPRESSED}, required=detector)
        if found[Stream.COLOR] is None:
            warnings.append(f"no rear colour topic ({' or '.join(color)}): no rear keyframe images")
    if found[Stream.FRONT_INFO] is None:
        warnings.append("no front camera_info topic: the two cameras' clocks are taken as one")
    return Topics({k: v for k, v in found.items() if v is not None}, tuple(warnings))
