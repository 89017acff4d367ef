"""Every event of a recording in the order the recorder sees it: what arrives, when, and which sample it carries.

A message is received at its stamp plus a transport latency (a floor plus an exponential tail, kept in order per
topic: one TCP stream); keypoints arrive after inference; rtabmap's outputs after its processing delay. The
recorder drops image messages at random when asked to. rtabmap adding a node to its database is an event too
(not a message). Ties in receive time go in `EventKind` order, then by index.
"""

from dataclasses import dataclass
from enum import IntEnum, unique
from typing import Final

import numpy as np

from realim.sim.keypoints import KeypointModel, publish_latency_s
from realim.sim.schedule import CameraId, Schedule
from realim.sim.slam import PROCESSING_DELAY_S, SlamRun
from realim.typing import NDArrayF64, NDArrayFloat, NDArrayInt

__all__ = [
    "CAMERA_KINDS",
    "FRAME_OF",
    "INFO_KINDS",
    "REAR_KINDS",
    "EventKind",
    "Events",
    "make_events",
    "stamp_ns",
]

# Transport latencies (floor, mean of the exponential tail), seconds.
LATENCY_INFO_S: Final = (0.004, 0.002)
LATENCY_IMAGE_S: Final = (0.012, 0.004)
LATENCY_SMALL_S: Final = (0.002, 0.001)


@unique
class EventKind(IntEnum):
    """What an event of the recording is (ties in receive time are ordered by this value)."""

    TF_STATIC = 0
    FRONT_COLOR_INFO = 1
    FRONT_DEPTH_INFO = 2
    FRONT_COLOR = 3
    FRONT_DEPTH = 4
    REAR_COLOR_INFO = 5
    REAR_DEPTH_INFO = 6
    REAR_COLOR = 7
    REAR_DEPTH = 8
    KEYPOINTS = 9
    IMU = 10
    ODOM = 11
    TF_ODOM = 12
    VISUAL_ODOM = 13
    TF_MAP = 14
    GRID_MAP = 15
    DB_NODE = 16  # rtabmap adds a node: not a message


K = EventKind
REAR_KINDS: Final = frozenset({K.REAR_COLOR, K.REAR_DEPTH, K.REAR_COLOR_INFO, K.REAR_DEPTH_INFO, K.KEYPOINTS})
INFO_KINDS: Final = frozenset({K.REAR_COLOR_INFO, K.REAR_DEPTH_INFO, K.FRONT_COLOR_INFO, K.FRONT_DEPTH_INFO})
CAMERA_KINDS: Final = REAR_KINDS | INFO_KINDS | {K.FRONT_COLOR, K.FRONT_DEPTH}
IMAGE_KINDS: Final = frozenset({K.FRONT_COLOR, K.FRONT_DEPTH, K.REAR_COLOR, K.REAR_DEPTH})
# Events that need a rendered camera frame, and whose: the index of such an event is its frame's index.
FRAME_OF: Final = {
    K.FRONT_COLOR: CameraId.FRONT,
    K.FRONT_DEPTH: CameraId.FRONT,
    K.REAR_COLOR: CameraId.REAR,
    K.REAR_DEPTH: CameraId.REAR,
    K.KEYPOINTS: CameraId.REAR,
    K.DB_NODE: CameraId.FRONT,
}
# Per camera: its colour, depth, colour camera_info and depth camera_info kinds.
CAMERA_STREAMS: Final = {
    CameraId.REAR: (K.REAR_COLOR, K.REAR_DEPTH, K.REAR_COLOR_INFO, K.REAR_DEPTH_INFO),
    CameraId.FRONT: (K.FRONT_COLOR, K.FRONT_DEPTH, K.FRONT_COLOR_INFO, K.FRONT_DEPTH_INFO),
}


def stamp_ns(t_s: NDArrayFloat | float) -> NDArrayInt:
    """Seconds -> integer nanoseconds (rounded), element-wise."""
    return np.rint(np.asarray(t_s) * 1e9).astype(np.int64)


def _arrivals(t_s: NDArrayF64, latency_s: tuple[float, float], rng: np.random.Generator) -> NDArrayInt:
    """Receive times (ns) of a topic's messages: stamp + floor + exponential tail, in order (one TCP stream)."""
    recv = t_s + latency_s[0] + rng.exponential(latency_s[1], t_s.size)
    return stamp_ns(np.maximum.accumulate(recv))


@dataclass(frozen=True, eq=False)
class Events:
    """The recording's events in order.

    Attributes:
        recv_ns: (E,) receive time, nanoseconds since epoch (the time the message is recorded at).
        kind: (E,) `EventKind` values.
        index: (E,) index into the kind's schedule (its camera frame, IMU sample, odometry sample, ...).
    """

    recv_ns: NDArrayInt
    kind: NDArrayInt
    index: NDArrayInt

    def items(self) -> list[tuple[int, EventKind, int]]:
        """(receive ns, kind, index) of every event, in order."""
        kinds = [EventKind(k) for k in self.kind.tolist()]
        return list(zip(self.recv_ns.tolist(), kinds, self.index.tolist(), strict=True))

    def frame_uses(self) -> list[tuple[CameraId, int]]:
        """(camera, frame index) of each event that needs a rendered frame, in order (with repeats)."""
        return [(FRAME_OF[k], i) for _, k, i in self.items() if k in FRAME_OF]


def make_events(
    schedule: Schedule,
    slam: SlamRun,
    rng: np.random.Generator,
    *,
    keypoints: KeypointModel,
    drop_rate: float = 0.0,
) -> Events:
    """Every event of a recording, in recording order, dropped images left out.

    Args:
        schedule: the sample times.
        slam: odometry times and keyframes.
        rng: randomness of latencies and drops (drawn in a fixed order, so the same state gives the same events).
        drop_rate: chance that the recorder drops an image message.
        keypoints: the detector's publishing latency.

    Returns:
        The events.
    """
    parts: list[tuple[NDArrayInt, EventKind, NDArrayInt]] = []

    def add(kind: EventKind, recv: NDArrayInt, index: NDArrayInt | None = None) -> None:
        idx = np.arange(recv.size) if index is None else index
        if kind in IMAGE_KINDS and drop_rate > 0:
            keep = rng.random(recv.size) >= drop_rate
            recv, idx = recv[keep], idx[keep]
        parts.append((recv, kind, idx))

    add(K.TF_STATIC, stamp_ns(np.full(3, schedule.t0)))
    for cam in (CameraId.REAR, CameraId.FRONT):
        color, depth, color_info, depth_info = CAMERA_STREAMS[cam]
        t_s = schedule.camera_t[cam]
        add(color_info, _arrivals(t_s, LATENCY_INFO_S, rng))
        add(depth_info, _arrivals(t_s, LATENCY_INFO_S, rng))
        add(color, _arrivals(t_s, LATENCY_IMAGE_S, rng))
        add(depth, _arrivals(t_s, LATENCY_IMAGE_S, rng))
    kp_t = schedule.rear_t[schedule.keypoint_frames]
    kp_recv_s = kp_t + publish_latency_s(kp_t.size, rng, keypoints)
    add(K.KEYPOINTS, stamp_ns(np.maximum.accumulate(kp_recv_s)), schedule.keypoint_frames)
    if schedule.imu_t.size:
        add(K.IMU, _arrivals(schedule.imu_t, LATENCY_SMALL_S, rng))
    odom_recv = _arrivals(slam.odom.t, LATENCY_SMALL_S, rng)
    add(K.ODOM, odom_recv)
    add(K.TF_ODOM, odom_recv + 1)
    add(K.VISUAL_ODOM, _arrivals(schedule.front_t, LATENCY_IMAGE_S, rng))
    add(K.TF_MAP, stamp_ns(schedule.tf_map_t))
    add(K.GRID_MAP, stamp_ns(schedule.grid_t + PROCESSING_DELAY_S))
    add(K.DB_NODE, stamp_ns(slam.keyframe_t + PROCESSING_DELAY_S), slam.keyframes)
    recv = np.concatenate([p[0] for p in parts])
    kind = np.concatenate([np.full(p[0].size, int(p[1])) for p in parts])
    index = np.concatenate([p[2] for p in parts])
    order = np.lexsort((index, kind, recv))
    return Events(recv_ns=recv[order], kind=kind[order], index=index[order])
