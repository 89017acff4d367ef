"""The one streaming pass over a recording, in header-stamp order.

It reads only what the conversion needs: the keypoints (or runs the detector on rear colour images at the
keypoint rate), the rear camera models from camera_info (a message is decoded only when its bytes after the
stamp differ from the previous one's), the odometry and /tf_static, and the stamps and receive times of every
stream (for rates, drops and the clock sync). Each keypoint frame with a person is paired with its rear depth
image (`realim.converters.pairing`); the depth is decoded on worker threads and sampled only around the
keypoints, at most `MAX_IN_FLIGHT` frames ahead, and the results are taken in stamp order, so the output does
not depend on the threads. Rear colour images are kept as stamps and file offsets (their bytes unread) for the
keyframe images chosen later.
"""

from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from tqdm import tqdm

from realim.converters.depthimage import sample_depth
from realim.converters.detector import KeypointDetector
from realim.converters.images import rgb_of
from realim.converters.keypoints import KeypointFrame, follow_person, people_in_image, people_of_message
from realim.converters.lift import LiftParams
from realim.converters.pairing import END_NS, DepthPairing
from realim.converters.tftree import StaticTree
from realim.converters.topics import Stream
from realim.format.camera import PinholeCamera
from realim.raw.bags import Message, Recording
from realim.raw.rig import RigProfile
from realim.raw.rosmsgs import camera_from_info
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayI64

__all__ = ["MAX_IN_FLIGHT", "OdometryLog", "StampLog", "StreamResult", "stream_recording"]

MAX_IN_FLIGHT: Final = 16  # decoded depth frames waiting at most: bounds memory
# A header's frame_id and what follows start at byte 12 in ROS 1 (seq, stamp) and in CDR (encapsulation, stamp).
_AFTER_STAMP: Final = 12


@dataclass(frozen=True)
class StampLog:
    """Stamps of one stream as read, in stream (header-stamp) order.

    Attributes:
        stamp_ns: (N,) header stamps, ns.
        bag_ns: (N,) receive (bag) times, ns.
        seq: (N,) header seq numbers (-1 where the serialisation has none: ROS 2).
    """

    stamp_ns: NDArrayI64
    bag_ns: NDArrayI64
    seq: NDArrayI64


@dataclass(frozen=True)
class OdometryLog:
    """The odometry as read: 7 numbers per message.

    Attributes:
        stamp_ns: (M,) header stamps, ns.
        pose: (M, 7) x y z (metres, odom frame) and qx qy qz qw of T_odom_base.
        child_frame: the messages' child_frame_id (the frame the odometry moves), "" without messages.
    """

    stamp_ns: NDArrayI64
    pose: NDArrayF64
    child_frame: str


@dataclass(frozen=True)
class StreamResult:
    """What the pass read.

    Attributes:
        stamps: stamps per stream, streams in the order of their first message.
        frames: every keypoint message (or detector run), in stamp order.
        windows: per frame, (17, P) rear depth around its keypoints, metres (0 invalid); None without depth.
        depth_gap_ns: per frame, |frame stamp - paired depth stamp|, ns; -1 where no depth was paired.
        cameras: the rear camera models in the order they came into force (`KeypointFrame.camera` indexes them).
        camera_frame: the rear camera's optical frame (camera_info's frame_id).
        odometry: the odometry.
        tree: /tf_static merged.
        color: rear colour messages (bytes unread where they can be read in place later); empty if not wanted.
    """

    stamps: dict[Stream, StampLog]
    frames: tuple[KeypointFrame, ...]
    windows: tuple[NDArrayF32 | None, ...]
    depth_gap_ns: NDArrayI64
    cameras: tuple[PinholeCamera, ...]
    camera_frame: str
    odometry: OdometryLog
    tree: StaticTree
    color: tuple[Message, ...]


@dataclass
class _Log:
    """Stamps of one stream while the pass reads it."""

    stamp_ns: list[int] = field(default_factory=list)
    bag_ns: list[int] = field(default_factory=list)
    seq: list[int] = field(default_factory=list)

    def add(self, m: Message) -> None:
        self.stamp_ns.append(m.stamp_ns)
        self.bag_ns.append(m.bag_ns)
        self.seq.append(m.seq)

    def frozen(self) -> StampLog:
        return StampLog(*(np.array(v, dtype=np.int64) for v in (self.stamp_ns, self.bag_ns, self.seq)))


def _pose_of(pose: Any) -> tuple[float, ...]:
    """A geometry_msgs/Pose as (x, y, z, qx, qy, qz, qw)."""
    p, q = pose.position, pose.orientation
    return float(p.x), float(p.y), float(p.z), float(q.x), float(q.y), float(q.z), float(q.w)


class _DepthSampler:
    """Depth windows around keypoints, computed on worker threads with a bounded number in flight."""

    def __init__(self, rec: Recording, threads: int, lift: LiftParams) -> None:
        self.rec, self.lift = rec, lift
        self.pool = ThreadPoolExecutor(max(1, threads))
        self.in_flight: deque[Future[NDArrayF32]] = deque()
        self.radius_px = 0  # fixed by the first camera used: the same window size for the whole sequence

    def submit(self, frame: KeypointFrame, camera: PinholeCamera, depth: Message) -> "Future[NDArrayF32]":
        self.radius_px = self.radius_px or max(1, round(self.lift.window_frac * camera.width))
        valid = frame.conf >= self.lift.min_conf
        shape = (camera.height, camera.width)
        future = self.pool.submit(self._windows, depth, frame.uv, valid, self.radius_px, shape)
        self.in_flight.append(future)
        while len(self.in_flight) > MAX_IN_FLIGHT:
            self.in_flight.popleft().result()
        return future

    def close(self) -> None:
        """Wait for the frames in flight (after an error: drop those not started)."""
        self.pool.shutdown(wait=True, cancel_futures=True)

    def _windows(
        self, depth: Message, uv: NDArrayFloat, valid: NDArrayBool, radius_px: int, shape: tuple[int, int]
    ) -> NDArrayF32:
        """Sample one depth message around the keypoints (runs on a worker thread)."""
        return sample_depth(self.rec.deserialize(depth), depth.msgtype, uv, valid, radius_px, shape)


def stream_recording(
    rec: Recording,
    topics: dict[Stream, str],
    rig: RigProfile,
    *,
    lift: LiftParams,
    threads: int,
    detector: KeypointDetector | None,
    keep_color: bool,
    progress: bool = False,
) -> StreamResult:
    """Read a recording in one pass (see the module docstring).

    Args:
        rec: the open recording.
        topics: the topic of each stream to read (`realim.converters.topics.resolve_topics`).
        rig: the rig (rates of the rear camera and the keypoints, the camera_info topic).
        lift: lifting settings (confidence cut-off, depth window size).
        threads: worker threads decoding depth.
        detector: run this on rear colour images instead of reading keypoints.
        keep_color: keep the rear colour messages (for keyframe images).
        progress: show a progress bar.

    Raises:
        ConvertError: a message does not decode, or a depth or colour encoding is not supported.
    """
    stream_of = {v: k for k, v in topics.items()}
    logs: dict[Stream, _Log] = {}
    frames: list[KeypointFrame] = []
    futures: dict[int, Future[NDArrayF32]] = {}
    gaps: dict[int, int] = {}
    cameras: list[PinholeCamera] = []
    camera_frame, odom_child, last_info = "", "", b""
    odometry: list[tuple[int, tuple[float, ...]]] = []
    tree = StaticTree()
    color: list[Message] = []
    pairing = DepthPairing(rig.rear.rate_hz)
    sampler = _DepthSampler(rec, threads, lift)
    every = max(1, round(rig.rear.rate_hz / rig.keypoints.rate_hz))

    def add_frame(stamp_ns: int, people: NDArrayF32, scores: NDArrayF32) -> None:
        uv, conf, person = follow_person(people, scores, lift.min_conf)
        frame = KeypointFrame(stamp_ns, uv, conf, max(len(cameras) - 1, 0), person and bool(cameras))
        frames.append(frame)
        if frame.person:
            pairing.add_frame(len(frames) - 1, stamp_ns)

    def settle(now_ns: int) -> None:
        for index, depth in pairing.settle(now_ns):
            frame = frames[index]
            gaps[index] = abs(depth.stamp_ns - frame.stamp_ns)
            futures[index] = sampler.submit(frame, cameras[frame.camera], depth)

    total = sum(rec.topics[t].count for t in topics.values())
    lazy = [topics[Stream.DEPTH], *([topics[Stream.COLOR]] if Stream.COLOR in topics else [])]
    bar = tqdm(total=total, desc="convert", unit="msg", disable=not progress, dynamic_ncols=True, mininterval=0.5)
    try:
        for m in rec.stamped(topics.values(), lazy=lazy):
            kind = stream_of[m.topic]
            logs.setdefault(kind, _Log()).add(m)
            settle(m.stamp_ns)
            if kind is Stream.DEPTH:
                pairing.add_depth(m)
            elif kind is Stream.KEYPOINTS:
                add_frame(m.stamp_ns, *people_of_message(rec.deserialize(m)))
            elif kind is Stream.COLOR:
                if keep_color:  # bytes read in place later, or found again by a second pass
                    color.append(m if m.offset >= 0 else m._replace(data=b""))
                if detector is not None and m.seq % every == 0:
                    add_frame(m.stamp_ns, *people_in_image(detector, rgb_of(rec.deserialize(m), m)))
            elif kind is Stream.INFO and m.data[_AFTER_STAMP:] != last_info:
                last_info = m.data[_AFTER_STAMP:]  # the same model as the last message is not decoded again
                info = rec.deserialize(m)
                camera = camera_from_info(info, topics[Stream.INFO])
                if not cameras or cameras[-1] != camera:
                    cameras.append(camera)
                camera_frame = str(info.header.frame_id).lstrip("/")
            elif kind is Stream.ODOMETRY:
                odo = rec.deserialize(m)
                odom_child = str(odo.child_frame_id).lstrip("/")
                odometry.append((m.stamp_ns, _pose_of(odo.pose.pose)))
            elif kind is Stream.TF_STATIC:
                tree.add_message(rec.deserialize(m))
            bar.update()
        settle(END_NS)
        windows = tuple(futures[i].result() if i in futures else None for i in range(len(frames)))
    finally:
        bar.close()
        sampler.close()
    return StreamResult(
        stamps={k: log.frozen() for k, log in logs.items()},
        frames=tuple(frames),
        windows=windows,
        depth_gap_ns=np.array([gaps.get(i, -1) for i in range(len(frames))], dtype=np.int64),
        cameras=tuple(cameras),
        camera_frame=camera_frame,
        odometry=OdometryLog(
            stamp_ns=np.array([s for s, _ in odometry], dtype=np.int64),
            pose=np.array([p for _, p in odometry], dtype=np.float64).reshape(-1, 7),
            child_frame=odom_child,
        ),
        tree=tree,
        color=tuple(color),
    )
