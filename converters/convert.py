"""`realim convert`: one raw recording (ROS bags + rtabmap database) -> one canonical sequence.

One streaming pass over the bags, in header-stamp order, reads only what is needed: the keypoint topic, the
rear aligned depth of the frames that have a person (decoded on worker threads, sampled at the keypoints),
the camera_info of both cameras (models, and receive-time floors for the clock sync), the odometry and
/tf_static. Then: the rear camera's clock is mapped into the front's; robot poses come from rtabmap's
optimised keyframes plus odometry; keypoints are lifted to 3D and put into `map` with the pose at their
corrected stamp; the environment cloud and map come from the database. The sequence is written atomically
with a conversion report. docs/convert.md is the user guide.
"""

import dataclasses
import itertools
import shutil
import threading
import uuid
from collections import deque
from collections.abc import Sequence as Seq
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from realim.converters.depthimage import sample_depth
from realim.converters.detector import KeypointDetector
from realim.converters.environment import CloudParams, keyframe_cloud, map_from_cloud
from realim.converters.lift import (
    LiftParams,
    bone_lengths_of,
    fill_gaps,
    lift_keypoints,
    refine_with_bones,
    reject_jumps,
    self_occluded,
    surface_depth,
    with_root,
)
from realim.converters.poses import KeyframePoses, keyframe_poses, robot_track
from realim.converters.tftree import StaticTree
from realim.converters.timesync import IDENTITY, ClockMap, fit_floor, relative_clock
from tqdm import tqdm

from realim.errors import ConvertError
from realim.format.camera import MountedCamera, PinholeCamera
from realim.format.keyframes import JPEG_MAGIC, Camera, Keyframe
from realim.format.maps import OccupancyGrid
from realim.format.sequence import (
    HumanTrack,
    PointCloud,
    PoseSource,
    RobotTrack,
    Sequence,
    SequenceMeta,
    write_sequence,
)
from realim.format.skeleton import ROOT, Joint
from realim.geometry import interpolate_poses
from realim.io import refuse_existing, sha256_file
from realim.raw.bags import Message, Recording, TopicInfo
from realim.raw.rig import RigProfile, Transport, load_rig, transport_topic
from realim.raw.rosmsgs import (
    KEYPOINTS_TYPE,
    TFMESSAGE,
    camera_from_info,
    transforms_from_quaternions,
)
from realim.raw.rtabmap.codecs import Calibration, CorruptBlobError, decode_image, encode_image
from realim.raw.rtabmap.grid import GridParams
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.typing import NDArrayF32, NDArrayF64, NDArrayInt, NDArrayU8

IMAGE: Final = "sensor_msgs/msg/Image"
COMPRESSED: Final = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO: Final = "sensor_msgs/msg/CameraInfo"
ODOMETRY: Final = "nav_msgs/msg/Odometry"
_MAX_IN_FLIGHT: Final = 16  # decoded depth frames waiting at most: bounds memory
KEYFRAME_GAP_S: Final = 2.0  # keyframe images: at most one every 2 s of recording per camera
KEYFRAMES_PER_CAMERA: Final = 150  # and at most this many (a 10-minute recording spread evenly)
JPEG_QUALITY: Final = 90  # for keyframes re-encoded from raw images
_REAR_KEYFRAME_TOLERANCE_S: Final = 0.25  # a rear image further than this from a front keyframe is not kept
# A header's frame_id and what follows start at byte 12 in ROS 1 (seq, stamp) and in CDR (encapsulation, stamp).
_AFTER_STAMP: Final = 12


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
    progress: bool = False

    def __post_init__(self) -> None:
        if self.keyframes < 0 or self.threads < 1:
            msg = f"convert: keyframes {self.keyframes}, threads {self.threads}; use keyframes >= 0, threads >= 1"
            raise ConvertError(msg)


@dataclass
class _Stream:
    """Stamps of one topic as read (for rates, drops and the clock sync)."""

    stamp_ns: list[int] = field(default_factory=list)
    bag_ns: list[int] = field(default_factory=list)
    seq: list[int] = field(default_factory=list)

    def add(self, m: Message) -> None:
        self.stamp_ns.append(m.stamp_ns)
        self.bag_ns.append(m.bag_ns)
        self.seq.append(m.seq)


@dataclass
class _KeypointFrame:
    """One keypoint message (or detector run): the chosen person and the depth sampled around its keypoints."""

    stamp_ns: int
    uv: NDArrayF32  # (17, 2)
    conf: NDArrayF32  # (17,)
    camera: int  # index into the camera models seen
    person: bool
    windows: "Future[NDArrayF32] | None" = None
    depth_gap_ns: int = -1  # |stamp - matched depth stamp|, -1 when no depth matched


def _hash_inputs(paths: list[Path], out: dict[str, dict[str, Any]]) -> None:
    """sha256 and size of every input file (folders: each file inside), run on a thread beside the conversion."""
    for path in paths:
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for f in files:
            name = f.relative_to(path.parent).as_posix()
            out[name] = {"name": name, "sha256": sha256_file(f, chunk=1 << 22), "bytes": f.stat().st_size}


class _Converter:
    """One conversion (see `convert_recording`)."""

    def __init__(self, bags: list[Path], database: Path, out: Path, options: ConvertOptions) -> None:
        self.bags, self.database, self.out, self.o = bags, database, out, options
        self.rig = options.rig
        self.warnings: list[str] = []
        self.streams: dict[str, _Stream] = {}
        self.frames: list[_KeypointFrame] = []
        self.cameras: list[PinholeCamera] = []
        self.camera_frame_id = ""
        self.odometry: list[tuple[int, tuple[float, ...]]] = []  # (stamp_ns, x y z qx qy qz qw)
        self.odom_child = ""
        self.tree = StaticTree()
        self.depth_matches = 0
        self.color: list[Message] = []  # rear colour images, bytes left unread (candidates for keyframes)

    # --- topics --------------------------------------------------------------------------------------------
    def _need(
        self, rec: Recording, what: str, candidates: list[str], types: set[str], *, required: bool = True
    ) -> str | None:
        """The first candidate topic present, its type checked; None if absent and optional."""
        for topic in candidates:
            info = rec.topics.get(topic)
            if info is None:
                continue
            if info.msgtype not in types:
                msg = (
                    f"{rec.files[0].name}: topic {topic} ({what}) has type {info.msgtype}; rig {self.rig.name} "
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
        if len(have) > 400:
            have = have[:400] + ", ..."
        msg = (
            f"{rec.files[0].name}: no topic {' or '.join(candidates)} ({what}, rig {self.rig.name}); the recording "
            f"has: {have}; pass --rig for another profile"
        )
        raise ConvertError(msg)

    def _topics(self, rec: Recording) -> dict[str, str]:
        rig, rear = self.rig, self.rig.rear
        depth = [
            rear.depth.topic,
            transport_topic(rear.depth.topic, Transport.COMPRESSED_DEPTH),
            transport_topic(rear.depth.topic, Transport.COMPRESSED),
        ]
        t: dict[str, str | None] = {
            "depth": self._need(rec, "rear aligned depth", depth, {IMAGE, COMPRESSED}),
            "info": self._need(rec, "rear camera_info", [rear.depth.info_topic, rear.color.info_topic], {CAMERA_INFO}),
            "front_info": self._need(
                rec,
                "front camera_info",
                [rig.front.color.info_topic, rig.front.depth.info_topic],
                {CAMERA_INFO},
                required=False,
            ),
            "odometry": self._need(rec, "odometry", [rig.odometry.topic], {ODOMETRY}),
            "tf_static": self._need(rec, "static transforms", [rig.tf_static_topic], {TFMESSAGE}),
        }
        if self.o.detector is None:
            t["keypoints"] = self._need(rec, "2D keypoints", [rig.keypoints.topic], {KEYPOINTS_TYPE})
        if self.o.detector is not None or self.o.keyframes:
            color = [transport_topic(rear.color.topic, Transport.COMPRESSED), rear.color.topic]
            t["color"] = self._need(
                rec, "rear colour", color, {IMAGE, COMPRESSED}, required=self.o.detector is not None
            )
            if t["color"] is None:
                self.warnings.append(f"no rear colour topic ({' or '.join(color)}): no rear keyframe images")
        if t["front_info"] is None:
            self.warnings.append("no front camera_info topic: the two cameras' clocks are taken as one")
        return {k: v for k, v in t.items() if v is not None}

    # --- streaming -----------------------------------------------------------------------------------------
    def stream(self, rec: Recording) -> None:
        """The one pass over the recording."""
        topics = self._topics(rec)
        self.topics = topics
        names = {v: k for k, v in topics.items()}
        total = sum(rec.topics[t].count for t in topics.values())
        radius = None
        recent: deque[Message] = deque()  # rear depth messages of the last second
        waiting: deque[_KeypointFrame] = deque()  # keypoint frames whose depth may still come
        rear_period_ns = int(1e9 / self.rig.rear.rate_hz)
        tolerance = rear_period_ns // 4
        pool = ThreadPoolExecutor(max(1, self.o.threads))
        in_flight: deque[Future[NDArrayF32]] = deque()
        every = max(1, round(self.rig.rear.rate_hz / self.rig.keypoints.rate_hz))
        last_info = b""

        def submit(frame: _KeypointFrame, depth: Message) -> None:
            nonlocal radius
            cam = self.cameras[frame.camera]
            radius = radius or max(1, round(self.o.lift.window_frac * cam.width))
            frame.depth_gap_ns = abs(depth.stamp_ns - frame.stamp_ns)
            valid = frame.conf >= self.o.lift.min_conf
            frame.windows = pool.submit(self._windows, rec, depth, frame.uv, valid, radius, (cam.height, cam.width))
            in_flight.append(frame.windows)
            while len(in_flight) > _MAX_IN_FLIGHT:
                in_flight.popleft().result()
            self.depth_matches += 1

        def settle(now_ns: int) -> None:  # frames whose depth can no longer arrive take the best one seen
            while waiting and waiting[0].stamp_ns < now_ns - tolerance:
                frame = waiting.popleft()
                best = min(recent, key=lambda d: abs(d.stamp_ns - frame.stamp_ns), default=None)
                if best is not None and abs(best.stamp_ns - frame.stamp_ns) <= tolerance:
                    submit(frame, best)
            while recent and recent[0].stamp_ns < now_ns - 2 * rear_period_ns - tolerance:
                recent.popleft()

        with tqdm(
            total=total, desc="convert", unit="msg", disable=not self.o.progress, dynamic_ncols=True, mininterval=0.5
        ) as bar:
            try:
                lazy = [topics["depth"], *([topics["color"]] if "color" in topics else [])]
                for m in rec.stamped(topics.values(), lazy=lazy):
                    kind = names[m.topic]
                    self.streams.setdefault(kind, _Stream()).add(m)
                    settle(m.stamp_ns)
                    if kind == "depth":
                        recent.append(m)
                    elif kind == "keypoints":
                        frame = self._keypoint_frame(rec, m)
                        if frame.person:
                            waiting.append(frame)
                    elif kind == "color":
                        if self.o.keyframes:  # bytes read in place later, or found again by a second pass
                            self.color.append(m if m.offset >= 0 else m._replace(data=b""))
                        if self.o.detector is not None and m.seq % every == 0:
                            frame = self._detector_frame(rec, m, self.o.detector)
                            if frame.person:
                                waiting.append(frame)
                    elif kind == "info" and m.data[_AFTER_STAMP:] != last_info:
                        last_info = m.data[_AFTER_STAMP:]  # the same model as the last message is not decoded again
                        self._camera(rec.deserialize(m))
                    elif kind == "odometry":
                        odo = rec.deserialize(m)
                        self.odom_child = str(odo.child_frame_id).lstrip("/")
                        self.odometry.append((m.stamp_ns, _pose_of(odo.pose.pose)))
                    elif kind == "tf_static":
                        self.tree.add_message(rec.deserialize(m))
                    bar.update()
                settle(2**62)
                for frame in self.frames:
                    if frame.windows is not None:
                        frame.windows.result()
            finally:
                pool.shutdown(wait=True, cancel_futures=True)

    def _windows(
        self, rec: Recording, depth: Message, uv: NDArrayF32, valid: np.ndarray, radius: int, shape: tuple[int, int]
    ) -> NDArrayF32:
        """Sample one depth message around the keypoints (runs on a worker thread)."""
        return sample_depth(rec.deserialize(depth), depth.msgtype, uv, valid, radius, shape)

    def _camera(self, info: Any) -> None:
        cam = camera_from_info(info, self.topics["info"])
        if not self.cameras or self.cameras[-1] != cam:
            self.cameras.append(cam)
        self.camera_frame_id = str(info.header.frame_id).lstrip("/")

    def _person(self, people: NDArrayF32, scores: NDArrayF32) -> tuple[NDArrayF32, NDArrayF32, bool]:
        """The person to follow: the highest-scoring one with enough confident keypoints."""
        if people.shape[0] == 0:
            return np.zeros((17, 2), np.float32), np.zeros(17, np.float32), False
        good = (people[:, :, 2] >= self.o.lift.min_conf).sum(axis=1)
        score = np.where(good >= 3, scores, -1.0)
        best = int(np.argmax(score))
        return people[best, :, :2], people[best, :, 2], bool(score[best] >= 0)

    def _add_frame(self, stamp: int, people: NDArrayF32, scores: NDArrayF32) -> _KeypointFrame:
        uv, conf, person = self._person(people, scores)
        frame = _KeypointFrame(stamp, uv, conf, max(len(self.cameras) - 1, 0), person and bool(self.cameras))
        self.frames.append(frame)
        return frame

    def _keypoint_frame(self, rec: Recording, m: Message) -> _KeypointFrame:
        msg = rec.deserialize(m)
        kp = np.asarray(msg.keypoints, dtype=np.float32)
        n = int(kp.size // 51)
        scores = np.asarray(msg.scores, dtype=np.float32)
        if scores.size != n:
            scores = np.ones(n, np.float32)
        return self._add_frame(m.stamp_ns, kp[: n * 51].reshape(n, 17, 3), scores)

    def _detector_frame(self, rec: Recording, m: Message, detector: KeypointDetector) -> _KeypointFrame:
        people, scores = detector.detect(_rgb_of(rec.deserialize(m), m))
        return self._add_frame(
            m.stamp_ns, np.asarray(people, np.float32).reshape(-1, 17, 3), np.asarray(scores, np.float32)
        )

    # --- after the stream ------------------------------------------------------------------------------------
    def clock(self) -> ClockMap:
        """The rear camera's clock in the front camera's, from the two camera_info streams."""
        rear, front = self.streams.get("info"), self.streams.get("front_info")
        if rear is None or front is None:
            return IDENTITY
        t0 = front.stamp_ns[0] * 1e-9
        lines = [fit_floor(np.array(s.stamp_ns) * 1e-9, np.array(s.bag_ns) * 1e-9, t0) for s in (rear, front)]
        if lines[0] is None or lines[1] is None:
            self.warnings.append("recording too short to fit the cameras' clocks (under 3 bins); taken as one")
            return IDENTITY
        return relative_clock(lines[0], lines[1])

    def robot(self, db: RtabmapDatabase) -> RobotTrack:
        """Robot poses from the optimised keyframes and odometry."""
        if not self.odometry:
            msg = f"{self.topics['odometry']}: no odometry messages; robot poses need them"
            raise ConvertError(msg)
        if self.odom_child and self.odom_child != self.rig.base_frame:
            self.warnings.append(
                f"odometry child frame is '{self.odom_child}', not the rig's base "
                f"'{self.rig.base_frame}'; used as the base"
            )
        stamps = np.array([s for s, _ in self.odometry], dtype=np.int64)
        keep = np.concatenate([[True], np.diff(stamps) > 0])  # strictly increasing stamps
        pose = np.array([p for _, p in self.odometry], dtype=np.float64)[keep]
        T_odom_base = transforms_from_quaternions(pose[:, :3], pose[:, 3:], self.topics["odometry"])
        keyframes, optimised = _keyframes(db)
        if not optimised:
            self.warnings.append(
                f"{db.path.name}: no optimised poses (Admin.opt_* empty: rtabmap did not shut down "
                "cleanly); robot poses are odometry only and drift"
            )
        return robot_track(stamps[keep] * 1e-9, T_odom_base, keyframes if optimised else None)

    def human(self, robot: RobotTrack, clock: ClockMap) -> tuple[HumanTrack, dict[str, Any]]:
        """The person's 3D track in `map` from the keypoint frames."""
        frames = self.frames
        if not frames:
            msg = "the recording has no keypoint messages; nothing to lift"
            raise ConvertError(msg)
        p = self.o.lift
        f = len(frames)
        t = clock.apply(np.array([fr.stamp_ns for fr in frames]) * 1e-9)
        observed = np.array([fr.windows is not None for fr in frames])
        uv = np.stack([fr.uv for fr in frames]).astype(np.float64)
        conf = np.stack([fr.conf for fr in frames]).astype(np.float32)
        first = next((fr.windows.result() for fr in frames if fr.windows is not None), np.zeros((17, 1), np.float32))
        windows = np.stack([fr.windows.result() if fr.windows is not None else np.zeros_like(first) for fr in frames])
        z = surface_depth(windows, p)
        confident = (conf >= p.min_conf) & observed[:, None]
        no_depth = float((confident & ~np.isfinite(z)).sum() / max(int(confident.sum()), 1))
        z[~confident] = np.nan
        cam_index = np.array([fr.camera for fr in frames])
        joints_cam, rays = np.full((f, 17, 3), np.nan), np.full((f, 17, 3), np.nan)
        hidden = np.zeros(z.shape, dtype=bool)
        for c, cam in enumerate(self.cameras):
            sel = cam_index == c
            hidden[sel] = self_occluded(uv[sel], z[sel], conf[sel], 0.5 * (cam.fx + cam.fy))
        occluder_m = np.where(hidden, z, np.nan)  # a hidden joint lies behind what covers it
        z[hidden] = np.nan
        for c, cam in enumerate(self.cameras):
            sel = cam_index == c
            joints_cam[sel], rays[sel] = lift_keypoints(uv[sel], z[sel], cam)
        lengths = bone_lengths_of(joints_cam, conf)
        have = np.where(observed[:, None], conf, 0.0)
        joints_cam, moved = refine_with_bones(joints_cam, rays, have, lengths, p, occluder_m)
        T_base_optical = self.tree.lookup(self.rig.base_frame, self.camera_frame_id)
        in_span = (t >= robot.t[0]) & (t <= robot.t[-1])
        T_map_optical = np.einsum("nij,jk->nik", interpolate_poses(t, robot.t, robot.T_map_base), T_base_optical)
        joints = with_root(
            np.einsum("nij,nkj->nki", T_map_optical[:, :3, :3], joints_cam) + T_map_optical[:, None, :3, 3]
        )
        kept = observed & in_span & np.isfinite(joints[:, ROOT]).all(axis=1)
        clean, jumped = reject_jumps(joints[kept], p)
        joints_k, conf_k, t_k = clean[~jumped], conf[kept][~jumped], t[kept][~jumped]
        if t_k.size < 2:
            msg = f"the person was lifted in {t_k.size} frame(s) of {f}; a sequence needs at least 2"
            raise ConvertError(msg)
        conf18 = np.concatenate(
            [conf_k, np.minimum(conf_k[:, Joint.LEFT_HIP], conf_k[:, Joint.RIGHT_HIP])[:, None]], axis=1
        )
        period = 1.0 / self.rig.keypoints.rate_hz
        t_out, j_out, c_out, filled = fill_gaps(t_k, joints_k, conf18, period, p.max_gap_s)
        known = np.isfinite(j_out).all(axis=-1)
        j_out[~known] = np.nan
        c_out = np.where(known, c_out, 0.0).astype(np.float32)
        stats = {
            "messages": f,
            "with_person": int(sum(fr.person for fr in frames)),
            "depth_matched": int(observed.sum()),
            "lifted_frames": int(t_k.size),
            "confident_keypoints_without_depth": round(no_depth, 4),
            "joints_rejected_in_time": int((np.isfinite(joints[kept]).all(-1) & ~np.isfinite(clean).all(-1)).sum()),
            "frames_rejected_in_time": int(jumped.sum()),
            "keypoints_hidden_by_the_body": int(hidden.sum()),
            "joints_placed_by_bone_length": int(moved.sum()),
            "interpolated_frames": int(filled.sum()),
            "outside_robot_poses": int((observed & ~in_span).sum()),
        }
        human = HumanTrack(t=t_out, joints_map=j_out.astype(np.float32), conf=c_out, interpolated=filled)
        return human, stats

    def rear_keyframes(self, rec: Recording, clock: ClockMap, front_s: NDArrayF64) -> tuple[Keyframe, ...]:
        """The rear colour images nearest the front keyframes' stamps, stamped in the front camera's clock."""
        if not self.color or front_s.size == 0:
            return ()
        t_s = clock.apply(np.array([m.stamp_ns for m in self.color]) * 1e-9)
        picked = np.unique(_nearest(t_s, front_s, _REAR_KEYFRAME_TOLERANCE_S))
        chosen = [self.color[i] for i in picked.tolist()]
        try:
            return tuple(
                Keyframe.at(float(t_s[i]), Camera.REAR, _jpeg_of(rec.deserialize(m), m))
                for i, m in zip(picked.tolist(), self._with_bytes(rec, chosen), strict=True)
            )
        except ConvertError as err:  # an image encoding the keyframes cannot use costs them, not the sequence
            self.warnings.append(f"no rear keyframe images: {err}")
            return ()

    def _with_bytes(self, rec: Recording, chosen: list[Message]) -> list[Message]:
        """The chosen messages with their bytes: read in place, or found by a second pass over their topic."""
        if all(m.offset >= 0 for m in chosen):
            return chosen
        wanted = {(m.source, m.bag_ns, m.stamp_ns): k for k, m in enumerate(chosen)}
        out = list(chosen)
        for m in rec.messages([self.topics["color"]]):
            k = wanted.get((m.source, m.bag_ns, m.stamp_ns))
            if k is not None:
                out[k] = m
        return out

    # --- report ----------------------------------------------------------------------------------------------
    def _drops(self, rec: Recording) -> dict[str, int]:
        rates = {
            "depth": self.rig.rear.rate_hz,
            "info": self.rig.rear.rate_hz,
            "front_info": self.rig.front.rate_hz,
            "keypoints": self.rig.keypoints.rate_hz,
            "odometry": self.rig.odometry.rate_hz,
            "color": self.rig.rear.rate_hz,
        }
        out = {}
        for kind, s in self.streams.items():
            if kind not in rates:
                continue
            seq = np.array(s.seq)
            if seq.size > 1 and (seq >= 0).all():
                gaps = np.diff(np.sort(seq)) - 1
            else:  # no seq (ROS 2): count missing periods
                steps = np.diff(np.sort(np.array(s.stamp_ns))) * 1e-9 * rates[kind]
                gaps = np.where(steps > 1.5, np.rint(steps) - 1, 0)
            out[self.topics[kind]] = int(gaps[gaps > 0].sum())
        return out

    def _topic_report(self, rec: Recording) -> dict[str, Any]:
        out = {}
        for kind, s in self.streams.items():
            stamps = np.array(s.stamp_ns)
            by_bag = stamps[np.argsort(np.array(s.bag_ns), kind="stable")]
            dt = np.diff(np.sort(stamps)) * 1e-9
            info: TopicInfo = rec.topics[self.topics[kind]]
            out[self.topics[kind]] = {
                "type": info.msgtype,
                "messages": len(s.stamp_ns),
                "rate_hz": round(float(1.0 / np.median(dt)), 3) if dt.size and np.median(dt) > 0 else 0.0,
                "stamps_out_of_receive_order": int((np.diff(by_bag) < 0).sum()),
            }
        return out

    def mounted_cameras(self, front: MountedCamera | None) -> dict[str, MountedCamera]:
        """The cameras to record: the rear as its camera_info and /tf_static give it, the front as rtabmap's."""
        cameras = {"front": front} if front is not None else {}
        if self.cameras:
            T_base_optical = self.tree.lookup(self.rig.base_frame, self.camera_frame_id)
            cameras["rear"] = MountedCamera(camera=self.cameras[-1], T_base_optical=T_base_optical)
        return cameras

    def report(
        self,
        rec: Recording,
        db: RtabmapDatabase,
        clock: ClockMap,
        robot: RobotTrack,
        human_stats: dict[str, Any],
        map_from: str,
        cloud: PointCloud,
        keyframes: tuple[Keyframe, ...],
    ) -> dict[str, Any]:
        gaps = np.array([fr.depth_gap_ns for fr in self.frames if fr.depth_gap_ns >= 0]) * 1e-6
        links = db.links()
        kinds, counts = np.unique(links.types, return_counts=True)
        sources = {s.name.lower(): int((robot.source == s).sum()) for s in PoseSource if s is not PoseSource.TRUTH}
        params = db.parameters
        return {
            "dropped_frames": self._drops(rec),
            "sync_residual_ms": {
                "keypoints_to_depth": _spread(gaps),
                "clock_fit": round(clock.residual_s * 1e3, 3),
            },
            "track_coverage": round(human_stats["lifted_frames"] / max(human_stats["messages"], 1), 4),
            "warnings": [*self.warnings, *rec.warnings, *db.warnings],
            "clock": {
                "rear_offset_ms": round(clock.offset_s * 1e3, 3),
                "rear_drift_ppm": round(clock.drift * 1e6, 2),
                "reference": "front camera",
            },
            "keypoints": human_stats,
            "robot": {"poses": int(robot.t.size), **sources},
            "rtabmap": {
                "version": db.version_text,
                "nodes": db.count("Node"),
                "links": {str(int(k)): int(c) for k, c in zip(kinds, counts, strict=True)},
                "optimised_poses": db.optimized_poses() is not None,
                "optimised_map": map_from == "opt_map",
                "depth_format": db.depth_format(),
                "parameters": {k: params[k] for k in sorted(params) if k.startswith(("Grid/", "Rtabmap/", "Reg/"))},
            },
            "environment": {"cloud_points": int(cloud.points_map.shape[0]), "map_from": map_from},
            "keyframes": {c.value: sum(k.camera is c for k in keyframes) for c in Camera},
            "topics": self._topic_report(rec),
            "late_messages": rec.late,
            "tolerant_scan": self.o.tolerant,
        }

    def run(self) -> Path:
        """Convert and write."""
        if not self.o.force:
            refuse_existing(self.out)
        seq_id = self.o.sequence_id or self.out.name
        hashes: dict[str, dict[str, Any]] = {}
        hasher = threading.Thread(target=_hash_inputs, args=([*self.bags, self.database], hashes), daemon=True)
        hasher.start()
        # The environment needs only the database: it is built on a thread of its own beside the stream.
        env_pool, stop = ThreadPoolExecutor(1), threading.Event()
        try:
            env = env_pool.submit(
                _from_database, self.database, self.o.cloud, self.rig.rtabmap_parameters, self.o.keyframes, stop
            )
            with Recording(list(self.bags), tolerant=self.o.tolerant) as rec, RtabmapDatabase(self.database) as db:
                self.stream(rec)
                clock = self.clock()
                robot = self.robot(db)
                human, human_stats = self.human(robot, clock)
                built = env.result()
                self.warnings.extend(built.warnings)
                db.warnings.extend(built.db_warnings)
                front_s = np.array([k.stamp_s for k in built.front])
                keyframes = (*built.front, *self.rear_keyframes(rec, clock, front_s))
                report = self.report(rec, db, clock, robot, human_stats, built.map_from, built.cloud, keyframes)
                kind = rec.kind.value
        finally:
            stop.set()  # on an error or Ctrl-C the cloud is not needed: stop after the current keyframe
            env_pool.shutdown(wait=True, cancel_futures=True)
        hasher.join()
        meta = SequenceMeta(
            id=seq_id,
            building=self.o.building or seq_id.split("_")[0],
            actor=self.o.actor,
            rig=self.rig.name,
            source={
                "kind": kind,
                "files": [hashes[k] for k in sorted(hashes)],
                "rtabmap": {"version": report["rtabmap"]["version"], "file": self.database.name},
            },
            report=report,
            description=f"converted by realim from {', '.join(p.name for p in self.bags)} and {self.database.name}",
            cameras=self.mounted_cameras(built.front_camera),
        )
        seq = Sequence(meta=meta, human=human, robot=robot, grid=built.grid, cloud=built.cloud, keyframes=keyframes)
        return _write(seq, self.out, force=self.o.force)


def _keyframes(db: RtabmapDatabase) -> tuple[KeyframePoses, bool]:
    """rtabmap's keyframes with their optimised poses, or their odometry poses (False) without Admin.opt_*.

    Raises:
        ConvertError: the database has no node with a pose.
    """
    nodes = db.nodes()
    if nodes.ids.size == 0:
        msg = f"{db.path}: the rtabmap database has no nodes with a pose"
        raise ConvertError(msg)
    opt = db.optimized_poses()
    if opt is None:
        return KeyframePoses(nodes.ids, nodes.stamp_s, nodes.T_odom_base), False
    return keyframe_poses(nodes.ids, nodes.stamp_s, *opt), True


@dataclass(frozen=True)
class _FromDatabase:
    """What the database alone gives (built beside the stream).

    Attributes:
        cloud: the environment cloud.
        grid: the occupancy map.
        map_from: "opt_map" or "cloud".
        front: the front keyframe images, in time order.
        warnings: the conversion's warnings.
        db_warnings: the database's, after those of reading nodes and poses (which the main connection reports).
    """

    cloud: PointCloud
    grid: OccupancyGrid
    map_from: str
    front: tuple[Keyframe, ...]
    front_camera: MountedCamera | None
    warnings: list[str]
    db_warnings: list[str]


def _from_database(
    database: Path, params: CloudParams, rig_parameters: dict[str, str], keyframes_at_most: int, stop: threading.Event
) -> _FromDatabase:
    """Cloud from the keyframes, map from opt_map (else from the cloud), front keyframe images.

    It runs on a thread of its own, so it opens its own connection to the database; once `stop` is set it
    stops reading keyframes (its result is then not used).
    """
    with RtabmapDatabase(database) as db:
        keyframes, _ = _keyframes(db)
        seen = len(db.warnings)
        pose = dict(zip(keyframes.ids.tolist(), keyframes.T_map_base, strict=True))
        stored = itertools.takewhile(lambda _: not stop.is_set(), db.keyframes(keyframes.ids))
        frames = ((pose[k.id], k.depth_m, k.rgb, k.calibration[0]) for k in stored)
        cloud = keyframe_cloud(frames, params)
        grid = db.optimized_map()
        warnings = []
        map_from = "opt_map"
        if grid is None:
            warnings.append("no Admin.opt_map: the occupancy map is rasterised from the cloud (Grid/* height limits)")
            grid = map_from_cloud(cloud, GridParams.from_parameters(db.parameters or rig_parameters))
            map_from = "cloud"
        front = _front_keyframes(db, keyframes, keyframes_at_most)
        models = db.first_calibration()  # the camera model only: no image decoded again
        camera = _mounted(models[0]) if models else None
        return _FromDatabase(cloud, grid, map_from, front, camera, warnings, db.warnings[seen:])


def _mounted(cal: Calibration) -> MountedCamera | None:
    """A keyframe's rtabmap camera model as the sequence records it (plumb-bob or no distortion only)."""
    if cal.width <= 0 or cal.D.size not in {0, 5}:
        return None
    K = cal.K
    k1, k2, p1, p2, k3 = (float(v) for v in cal.D) if cal.D.size else (0.0,) * 5
    camera = PinholeCamera(
        width=cal.width,
        height=cal.height,
        fx=float(K[0, 0]),
        fy=float(K[1, 1]),
        cx=float(K[0, 2]),
        cy=float(K[1, 2]),
        distortion=(k1, k2, p1, p2, k3),
    )
    return MountedCamera(camera=camera, T_base_optical=cal.T_base_optical)


def _front_keyframes(db: RtabmapDatabase, keyframes: KeyframePoses, at_most: int) -> tuple[Keyframe, ...]:
    """rtabmap's keyframe images (JPEG as stored; re-encoded if stored otherwise), thinned in time."""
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


def _nearest(t_s: NDArrayF64, targets_s: NDArrayF64, tolerance_s: float) -> NDArrayInt:
    """For each target, the index of the nearest stamp in `t_s` (any order), if within the tolerance."""
    order = np.argsort(t_s, kind="stable")
    sorted_s = t_s[order]
    right = np.clip(np.searchsorted(sorted_s, targets_s), 0, sorted_s.size - 1)
    left = np.clip(right - 1, 0, sorted_s.size - 1)
    best = np.where(np.abs(sorted_s[left] - targets_s) <= np.abs(sorted_s[right] - targets_s), left, right)
    close = np.abs(sorted_s[best] - targets_s) <= tolerance_s
    return order[best[close]]


def _jpeg_of(msg: Any, m: Message) -> bytes:
    """A colour image message as JPEG: a compressed image's own JPEG payload, else encoded from its pixels."""
    if m.msgtype == COMPRESSED:
        data = bytes(msg.data)
        if data.startswith(JPEG_MAGIC):
            return data
    return encode_image(_rgb_of(msg, m), quality=JPEG_QUALITY)


def _pose_of(pose: Any) -> tuple[float, ...]:
    """A geometry_msgs/Pose as (x, y, z, qx, qy, qz, qw)."""
    p, q = pose.position, pose.orientation
    return float(p.x), float(p.y), float(p.z), float(q.x), float(q.y), float(q.z), float(q.w)


def _rgb_of(msg: Any, m: Message) -> NDArrayU8:
    """(H, W, 3) RGB of a decoded sensor_msgs/Image (rgb8/bgr8) or CompressedImage.

    Raises:
        ConvertError: a raw image in another encoding, or a compressed image that does not decode.
    """
    if m.msgtype == IMAGE:
        if str(msg.encoding) not in {"rgb8", "bgr8"}:
            text = f"{m.topic}: colour image encoding '{msg.encoding}' is not supported; detectors read rgb8, bgr8"
            raise ConvertError(text)
        rows = np.frombuffer(msg.data, np.uint8).reshape(int(msg.height), int(msg.step))
        pixels = rows[:, : 3 * int(msg.width)].reshape(int(msg.height), int(msg.width), 3)
        return np.ascontiguousarray(pixels[..., ::-1] if str(msg.encoding) == "bgr8" else pixels)
    try:
        return decode_image(bytes(msg.data))
    except CorruptBlobError as err:
        text = f"{m.topic}: a colour image at stamp {m.stamp_ns} ns does not decode; the recording is corrupt"
        raise ConvertError(text) from err


def _spread(values: np.ndarray) -> dict[str, float]:
    """Median, 95th percentile and maximum, rounded (empty for no values)."""
    if values.size == 0:
        return {}
    return {
        "median": round(float(np.median(values)), 3),
        "p95": round(float(np.percentile(values, 95)), 3),
        "max": round(float(values.max()), 3),
    }


def _write(seq: Sequence, out: Path, *, force: bool) -> Path:
    """Write atomically; with force, an existing folder is replaced only once the new one is complete."""
    if not (force and out.exists()):
        return write_sequence(seq, out)
    tmp = out.parent / f".{out.name}.new-{uuid.uuid4().hex[:8]}"
    write_sequence(seq, tmp)
    old = out.parent / f".{out.name}.old-{uuid.uuid4().hex[:8]}"
    out.rename(old)
    tmp.rename(out)
    shutil.rmtree(old, ignore_errors=True)
    return out


def convert_recording(bags: Seq[Path], database: Path, out: Path, options: ConvertOptions = ConvertOptions()) -> Path:
    """Convert one recording into a canonical sequence folder.

    Args:
        bags: the recording's ROS1 bags (all parts of a split recording), or one rosbag2 folder or MCAP file.
        database: its rtabmap database (opened read-only).
        out: the sequence folder to write (written aside and renamed into place).
        options: rig, names and settings.

    Returns:
        `out`.

    Raises:
        ConvertError: the recording cannot be converted (missing topic, wrong type, unindexed or damaged bag,
            unsupported database schema, no person lifted, ...); nothing is written.
        OutputExistsError: `out` exists and `options.force` is off.
    """
    return _Converter([Path(b) for b in bags], Path(database), Path(out), options).run()


def find_recording(folder: Path) -> tuple[list[Path], Path]:
    """The bags and database of a recording folder: ROS1 bags if any, else one rosbag2 folder, else one MCAP.

    Raises:
        ConvertError: no or several databases, or no bags.
    """
    dbs = sorted(folder.glob("*.db"))
    if len(dbs) != 1:
        msg = f"{folder}: expected one rtabmap .db in the recording folder, found {len(dbs)}; pass BAG... --rtabmap DB"
        raise ConvertError(msg)
    ros1 = sorted([*folder.glob("*.bag"), *folder.glob("*.bag.active")])
    ros2 = sorted(p for p in folder.iterdir() if p.is_dir() and (p / "metadata.yaml").is_file())
    mcap = sorted(folder.glob("*.mcap"))
    for found in (ros1, ros2[:1], mcap[:1]):
        if found:
            return found, dbs[0]
    msg = f"{folder}: no .bag, rosbag2 folder or .mcap in the recording folder"
    raise ConvertError(msg)


def _convert_job(args: tuple[list[Path], Path, Path, ConvertOptions]) -> Path:
    return convert_recording(*args)


def convert_many(jobs: list[tuple[list[Path], Path, Path]], options: ConvertOptions, *, workers: int) -> list[Path]:
    """Convert several recordings, `workers` at a time in separate processes (each names its own output)."""
    per_job = [
        (bags, db, out, dataclasses.replace(options, sequence_id=None, progress=False)) for bags, db, out in jobs
    ]
    if workers <= 1 or len(jobs) <= 1 or options.detector is not None:  # a loaded model stays in this process
        return [_convert_job(j) for j in per_job]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(_convert_job, per_job))


__all__ = [
    "KEYFRAMES_PER_CAMERA",
    "KEYFRAME_GAP_S",
    "ConvertOptions",
    "convert_many",
    "convert_recording",
    "find_recording",
    "pick_keyframes",
]
