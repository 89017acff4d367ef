"""Keyframe images for the viewer: a few per camera, stamped in the front camera's clock.

Front: rtabmap's keyframe images (`Data.image`, the JPEG as stored; re-encoded if stored otherwise) at their
node stamps, greedily at least `KEYFRAME_GAP_S` apart, then thinned evenly to at most N. Rear: for each front
keyframe, the rear colour image nearest in time once the rear clock is mapped into the front's, if one lies
within `REAR_KEYFRAME_TOLERANCE_S`; its file name carries the mapped stamp, not its raw header stamp.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.converters.images import JPEG_QUALITY, jpeg_of
from realim.converters.poses import KeyframePoses
from realim.converters.timesync import ClockMap
from realim.errors import ConvertError
from realim.format.keyframes import JPEG_MAGIC, Camera, Keyframe
from realim.raw.bags import Message, Recording
from realim.raw.rtabmap.codecs import CorruptBlobError, decode_image, encode_image
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.typing import NDArrayF64, NDArrayInt

__all__ = [
    "KEYFRAMES_PER_CAMERA",
    "KEYFRAME_GAP_S",
    "REAR_KEYFRAME_TOLERANCE_S",
    "RearKeyframes",
    "front_keyframes",
    "nearest",
    "pick_keyframes",
    "rear_keyframes",
]

KEYFRAME_GAP_S: Final = 2.0  # keyframe images: at most one every 2 s of recording per camera
KEYFRAMES_PER_CAMERA: Final = 150  # and at most this many (a 10-minute recording spread evenly)
REAR_KEYFRAME_TOLERANCE_S: Final = 0.25  # a rear image further than this from a front keyframe is not kept


def pick_keyframes(stamp_s: NDArrayF64, gap_s: float, at_most: int) -> NDArrayInt:
    """Which images to keep: greedily at least `gap_s` apart in time, then thinned evenly to `at_most`.

    Args:
        stamp_s: (N,) increasing stamps, seconds.
        gap_s: least time between two kept images, seconds.
        at_most: most images kept.

    Returns:
        (K,) increasing indices into `stamp_s`, K <= at_most.
    """
    keep, last = [], -np.inf
    for i, t in enumerate(stamp_s.tolist()):  # keyframes come at about 1 Hz: a few hundred at most
        if t >= last + gap_s:
            keep.append(i)
            last = t
    idx = np.array(keep, dtype=np.int64)
    if idx.size <= at_most:
        return idx
    return idx[np.unique(np.linspace(0, idx.size - 1, at_most).round().astype(np.int64))]


def front_keyframes(db: RtabmapDatabase, keyframes: KeyframePoses, at_most: int) -> tuple[Keyframe, ...]:
    """rtabmap's keyframe images (JPEG as stored; re-encoded if stored otherwise), thinned in time.

    An image that does not decode is skipped with a warning in `db.warnings`.
    """
    chosen = pick_keyframes(keyframes.stamp_s, KEYFRAME_GAP_S, at_most)
    stamp_s = dict(zip(keyframes.ids.tolist(), keyframes.stamp_s.tolist(), strict=True))
    out = []
    for node_id, blob in db.images(keyframes.ids[chosen]):
        try:
            jpeg = blob if blob.startswith(JPEG_MAGIC) else encode_image(decode_image(blob), quality=JPEG_QUALITY)
        except CorruptBlobError as err:
            db.warnings.append(f"rtabmap node {node_id}: image {err}; no keyframe image")
            continue
        out.append(Keyframe.at(stamp_s[node_id], Camera.FRONT, jpeg))
    return tuple(out)


def nearest(t_s: NDArrayF64, targets_s: NDArrayF64, tolerance_s: float) -> NDArrayInt:
    """For each target, the index of the nearest stamp in `t_s` (any order), if within the tolerance.

    Args:
        t_s: (N,) stamps, seconds, N >= 1.
        targets_s: (Q,) stamps to match, seconds.
        tolerance_s: largest distance of a match, seconds.

    Returns:
        (K,) indices into `t_s`, one per matched target, in target order.
    """
    order = np.argsort(t_s, kind="stable")
    sorted_s = t_s[order]
    right = np.clip(np.searchsorted(sorted_s, targets_s), 0, sorted_s.size - 1)
    left = np.clip(right - 1, 0, sorted_s.size - 1)
    best = np.where(np.abs(sorted_s[left] - targets_s) <= np.abs(sorted_s[right] - targets_s), left, right)
    close = np.abs(sorted_s[best] - targets_s) <= tolerance_s
    return order[best[close]]


@dataclass(frozen=True)
class RearKeyframes:
    """The rear keyframe images, and why there are none if so.

    Attributes:
        keyframes: rear images, in time order, stamped in the front clock.
        warnings: what cost the rear images (an encoding they cannot use).
    """

    keyframes: tuple[Keyframe, ...]
    warnings: tuple[str, ...]


def _with_bytes(rec: Recording, chosen: list[Message], topic: str) -> list[Message]:
    """The chosen messages with their bytes: read in place, or found by a second pass over their topic."""
    if all(m.offset >= 0 for m in chosen):
        return chosen
    wanted = {(m.source, m.bag_ns, m.stamp_ns): k for k, m in enumerate(chosen)}
    out = list(chosen)
    for m in rec.messages([topic]):
        k = wanted.get((m.source, m.bag_ns, m.stamp_ns))
        if k is not None:
            out[k] = m
    return out


def rear_keyframes(
    rec: Recording, color: Sequence[Message], topic: str, clock: ClockMap, front_s: NDArrayF64
) -> RearKeyframes:
    """The rear colour images nearest the front keyframes' stamps, stamped in the front camera's clock.

    Args:
        rec: the open recording.
        color: the rear colour messages as streamed (bytes possibly unread).
        topic: their topic (for a second pass where the bytes cannot be read in place).
        clock: rear stamps -> front clock.
        front_s: (K,) stamps of the front keyframes, seconds.
    """
    if not color or front_s.size == 0:
        return RearKeyframes((), ())
    t_s = clock.apply(np.array([m.stamp_ns for m in color]) * 1e-9)
    picked = np.unique(nearest(t_s, front_s, REAR_KEYFRAME_TOLERANCE_S))
    chosen = [color[i] for i in picked.tolist()]
    try:
        keyframes = tuple(
            Keyframe.at(float(t_s[i]), Camera.REAR, jpeg_of(rec.deserialize(m), m))
            for i, m in zip(picked.tolist(), _with_bytes(rec, chosen, topic), strict=True)
        )
    except ConvertError as err:  # an image encoding the keyframes cannot use costs them, not the sequence
        return RearKeyframes((), (f"no rear keyframe images: {err}",))
    return RearKeyframes(keyframes, ())
