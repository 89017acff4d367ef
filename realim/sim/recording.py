"""Raw recordings of the Sim-IM rig (`realim synth --raw`): real-format ROS bags, an rtabmap database, the truth.

One recording per simulated sequence, in its own folder:

```
<out>/<id>/
  <id>_<UTC start>.bag            ROS1 bag(s) (split: _0.bag, _1.bag, ...; unfinished: .bag.active)
  <id>.db                         rtabmap database, schema 0.20
  <id>.mcap                       plain MCAP, ROS 1 profile            (--formats mcap)
  <id>_ros2_sqlite3/, <id>_ros2_mcap/   rosbag2 folders             (--formats ros2-sqlite3,ros2-mcap)
  recording.json                  what was simulated: rig, formats, faults, seeds, files
  truth/                          the canonical sequence the recording was made from
```

Every message carries a header stamp in its sensor's clock and is recorded at its receive time (stamp plus a
transport latency; keypoints arrive after inference). The topics, rates, frames and message types are the
rig profile's (realim/raw/rigs/jiang2024.yaml by default). docs/convert.md describes the recording.
"""

import dataclasses
import datetime
import math
import multiprocessing
import zlib
from collections import Counter
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import Any, Final

import numpy as np
from tqdm import tqdm

from realim.errors import SimError
from realim.format.sequence import Sequence, write_sequence
from realim.geometry import interpolate_poses, invert, planar_pose, se3, transform_points, wrap_angle, yaw_of
from realim.io import atomic_dir, write_json
from realim.raw.rig import CameraSpec, RigProfile, Transport, load_rig
from realim.raw.rosmsgs import KEYPOINTS_TYPE, TFMESSAGE, RosVersion
from realim.raw.rtabmap.codecs import (
    Calibration,
    compress_data,
    encode_calibration,
    encode_image,
    encode_png16,
    rvl_encode,
)
from realim.raw.rtabmap.grid import GridParams, backproject, grid_from_cells, local_grid
from realim.raw.rtabmap.writer import LinkType, NodeRecord, RtabmapWriter
from realim.sim.actor import ActorBody
from realim.sim.building import Building
from realim.sim.imu import simulate_imu
from realim.sim.keypoints import Detection, KeypointModel, detect_person, publish_latency_s
from realim.sim.odometry import UKF_DRIFT, VISUAL_DRIFT, simulate_odometry
from realim.sim.robot import CameraMount
from realim.sim.rosout import (
    COLOR_FORMAT,
    COMPRESSED_DEPTH_HEADER,
    DEPTH_FORMAT,
    BagFormat,
    Compression,
    McapSink,
    MessageFactory,
    Ros1BagSink,
    Ros2BagSink,
    Sink,
    Topic,
)
from realim.sim.sensors import CameraRays, SceneRenderer, body_capsules, camera_rays
from realim.sim.synth import SynthConfig, simulated_sequences
from realim.sim.walker import smooth_noise
from realim.typing import NDArrayF64, NDArrayFloat, NDArrayInt

RECORDING_FILE: Final = "recording.json"
TRUTH_DIR: Final = "truth"
VERSION_PNG: Final = "0.20.23"  # Noetic's last 0.20 release: 16-bit PNG depth
VERSION_RVL: Final = "0.21.13"  # Noetic 0.21.10+: RVL depth
_REAR, _FRONT = 0, 1
# realsense-ros frames: the colour sensor sits 15 mm to the left of the camera link; optical frames turn
# x forward / y left / z up into z forward / x right / y down.
_R_FRAME_OPTICAL: Final = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_LINK_COLOR_M: Final = (0.0, 0.015, 0.0)
_LINK_GYRO_M: Final = (-0.0117, -0.0055, 0.0051)
# Transport latencies (base, mean of an exponential tail), seconds, and rtabmap's processing delay.
_LATENCY_INFO: Final = (0.004, 0.002)
_LATENCY_IMAGE: Final = (0.012, 0.004)
_LATENCY_SMALL: Final = (0.002, 0.001)
_RTABMAP_DELAY_S: Final = 0.1
_GRID_MAP_EVERY_S: Final = 5.0
_LOOP_MIN_GAP_S: Final = 20.0
_LOOP_MAX_M: Final = 1.0
# Error of rtabmap's optimised keyframe poses (smooth over the graph).
_OPT_SD_M: Final = 0.004
_OPT_SD_RAD: Final = math.radians(0.08)
_JPEG_QUALITY: Final = 80  # compressed_image_transport's default
_KEYFRAME_MOVE: Final = (0.1, 0.1)  # RGBD/LinearUpdate (m), RGBD/AngularUpdate (rad)
_OBSTACLE_SHARE: Final = 0.5  # a cell is occupied when at least half the keyframes that saw it saw an obstacle


@dataclass(frozen=True)
class RawConfig:
    """How `realim synth --raw` records.

    Attributes:
        rig: the rig profile (topics, rates, cameras); default realim/raw/rigs/jiang2024.yaml.
        formats: containers to write the same messages into.
        compression: ROS1 chunk compression.
        split_mb: split the ROS1 bag every this many MB of messages (0: one bag).
        drop_rate: chance that the recorder drops an image message (seq gaps), per message.
        clock_offset_ms: rear camera clock ahead of the front's at the start, ms.
        clock_drift_ppm: rear camera clock running fast by this much, parts per million.
        unindexed: leave the last ROS1 bag unfinished (`.bag.active`, no index), as a killed recorder does.
        unclean_shutdown: rtabmap killed: no Admin.opt_* and no Info row in the database.
        rvl: store keyframe depth as RVL (rtabmap 0.21.10+) rather than 16-bit PNG.
        raw_images: record sensor_msgs/Image instead of the compressed transports.
        keypoints: the simulated detector's noise and misses.
        render_block: cast the building on blocks of this many pixels (upsampled); the person and rtabmap's
            keyframes are always rendered per pixel.
        png_level: zlib level of compressedDepth PNGs (compressed_depth_image_transport `png_level`).
        workers: processes rendering frames ahead (1: render in this process).
    """

    rig: RigProfile = field(default_factory=load_rig)
    formats: tuple[BagFormat, ...] = (BagFormat.ROS1,)
    compression: Compression = Compression.NONE
    split_mb: float = 0.0
    drop_rate: float = 0.0
    clock_offset_ms: float = 0.0
    clock_drift_ppm: float = 0.0
    unindexed: bool = False
    unclean_shutdown: bool = False
    rvl: bool = False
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
        if not self.formats or len(set(self.formats)) != len(self.formats):
            msg = f"synth --raw: --formats {','.join(self.formats)} must name each format once, at least one"
            raise SimError(msg)
        if not 0 <= self.drop_rate <= 0.5:
            msg = f"synth --raw: --drop-rate {self.drop_rate} is outside 0..0.5"
            raise SimError(msg)
        if self.split_mb < 0 or not math.isfinite(self.split_mb):
            msg = f"synth --raw: --split-mb {self.split_mb} must be >= 0 (0: no split)"
            raise SimError(msg)
        if abs(self.clock_offset_ms) > 10_000 or abs(self.clock_drift_ppm) > 10_000:
            msg = "synth --raw: --clock-offset-ms and --clock-drift-ppm must be within +-10000"
            raise SimError(msg)
        if (self.unindexed or self.split_mb or self.compression is not Compression.NONE) and (
            BagFormat.ROS1 not in self.formats
        ):
            msg = "synth --raw: --unindexed, --split-mb and --compression apply to ROS1 bags; add ros1 to --formats"
            raise SimError(msg)
        if not (1 <= self.workers <= 16 and 0 <= self.png_level <= 9 and 1 <= self.render_block <= 8):
            msg = "synth --raw: workers 1-16, png_level 0-9 and render_block 1-8"
            raise SimError(msg)


def _choice_message(err: ValueError) -> str:
    return (
        f"synth --raw: {err}; formats are {', '.join(f.value for f in BagFormat)}, "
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


def mount_of(cam: CameraSpec) -> CameraMount:
    """The simulator's mount of a rig camera."""
    m = cam.mount
    return CameraMount(
        camera=cam.camera,
        xyz_base_m=m.xyz_m,
        yaw_rad=math.radians(m.yaw_deg),
        tilt_up_rad=math.radians(m.tilt_up_deg),
        roll_rad=math.radians(m.roll_deg),
        depth_max_m=cam.depth_max_m,
    )


def _frame(R: NDArrayF64 | None = None, t: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> NDArrayF64:
    return se3(np.eye(3) if R is None else R, np.asarray(t))


def static_transforms(rig: RigProfile) -> list[list[tuple[str, str, NDArrayF64]]]:
    """The rig's static tf tree, one list per publisher: robot_state_publisher, then each realsense node.

    The aligned depth frame is a second parent of the colour optical frame, with identical values, as
    realsense-ros publishes it with align_depth.
    """
    base: list[tuple[str, str, NDArrayF64]] = []
    cameras = []
    for cam in (rig.front, rig.rear):
        T_link_color = _frame(t=_LINK_COLOR_M)
        T_color_optical = _frame(_R_FRAME_OPTICAL)
        T_base_link = mount_of(cam).T_base_optical @ invert(T_link_color @ T_color_optical)
        base.append((rig.base_frame, cam.frame("link"), T_base_link))
        tree = [
            (cam.frame("link"), cam.frame("color"), T_link_color),
            (cam.frame("color"), cam.optical_frame, T_color_optical),
            (cam.frame("link"), cam.frame("aligned_depth_to_color"), T_link_color),
            (cam.frame("aligned_depth_to_color"), cam.optical_frame, T_color_optical),
            (cam.frame("link"), cam.frame("depth"), _frame()),
            (cam.frame("depth"), cam.frame("depth_optical"), _frame(_R_FRAME_OPTICAL)),
        ]
        if cam.imu_topic:
            tree += [
                (cam.frame("link"), cam.frame("gyro"), _frame(t=_LINK_GYRO_M)),
                (cam.frame("gyro"), cam.frame("imu_optical"), _frame(_R_FRAME_OPTICAL)),
            ]
        cameras.append(tree)
    return [base, *cameras]


def T_base_imu(rig: RigProfile) -> NDArrayF64:
    """(4, 4) the front camera's IMU optical frame in base."""
    cam = rig.front
    T_link_optical = _frame(t=_LINK_COLOR_M) @ _frame(_R_FRAME_OPTICAL)
    T_base_link = mount_of(cam).T_base_optical @ invert(T_link_optical)
    return T_base_link @ _frame(t=_LINK_GYRO_M) @ _frame(_R_FRAME_OPTICAL)


class _Kind(IntEnum):
    """What an event of the recording is (sorted by receive time, ties in this order)."""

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


_REAR_KINDS: Final = (_Kind.REAR_COLOR, _Kind.REAR_DEPTH, _Kind.REAR_COLOR_INFO, _Kind.REAR_DEPTH_INFO, _Kind.KEYPOINTS)
_CAMERA_KINDS: Final = (
    *_REAR_KINDS,
    _Kind.FRONT_COLOR,
    _Kind.FRONT_DEPTH,
    _Kind.FRONT_COLOR_INFO,
    _Kind.FRONT_DEPTH_INFO,
)
_IMAGE_KINDS: Final = (_Kind.FRONT_COLOR, _Kind.FRONT_DEPTH, _Kind.REAR_COLOR, _Kind.REAR_DEPTH)
_FRAME_KINDS: Final = {
    _Kind.FRONT_COLOR: _FRONT,
    _Kind.FRONT_DEPTH: _FRONT,
    _Kind.REAR_COLOR: _REAR,
    _Kind.REAR_DEPTH: _REAR,
    _Kind.KEYPOINTS: _REAR,
    _Kind.DB_NODE: _FRONT,
}


def _frame_times(t0: float, t1: float, rate_hz: float) -> NDArrayF64:
    return t0 + np.arange(math.floor((t1 - t0) * rate_hz + 1e-9) + 1) / rate_hz


def _arrivals(t_s: NDArrayF64, latency: tuple[float, float], rng: np.random.Generator) -> NDArrayInt:
    """Receive times (ns) of a topic's messages: stamp + base + exponential tail, in order (one TCP stream)."""
    recv = t_s + latency[0] + rng.exponential(latency[1], t_s.size)
    return np.rint(np.maximum.accumulate(recv) * 1e9).astype(np.int64)


def _ns(t_s: NDArrayFloat | float) -> Any:
    return np.rint(np.asarray(t_s) * 1e9).astype(np.int64)


def _interp_rows(t_query: NDArrayF64, t: NDArrayF64, values: np.ndarray) -> NDArrayF64:
    """Linear interpolation of (N, ...) samples at (Q,) times (clamped at the ends)."""
    i = np.clip(np.searchsorted(t, t_query) - 1, 0, t.size - 2)
    w = np.clip((t_query - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0).reshape(-1, *([1] * (values.ndim - 1)))
    return (1 - w) * values[i] + w * values[i + 1]


@dataclass(frozen=True)
class _Product:
    """What one camera frame contributes: message payloads, the detection, a keyframe's database pieces."""

    color: bytes | np.ndarray
    depth: bytes | np.ndarray
    detection: Detection | None = None
    node: NodeRecord | None = None
    cells_base: tuple[np.ndarray, np.ndarray] | None = None


_WORKER: dict[str, "_Recorder"] = {}  # the recorder of a frame-making worker process


def _init_worker(args: tuple[Any, ...]) -> None:
    _WORKER["recorder"] = _Recorder(Path(), *args)


def _make_in_worker(cam: int, k: int) -> "_Product":
    return _WORKER["recorder"].make_frame(cam, k)


class _Prefetcher:
    """Makes frames ahead of use in first-use order, in worker processes when `workers` > 1 (rendering holds
    the GIL, so threads would not overlap); each frame is dropped after its last use.

    Workers rebuild the recorder from its arguments: every frame's randomness is its own, so any worker makes
    the same bytes as the main process would.
    """

    def __init__(
        self, recorder: "_Recorder", order: list[tuple[int, int]], uses: Counter[tuple[int, int]], workers: int
    ) -> None:
        self.recorder, self.order, self.uses = recorder, order, uses
        self.pool = (
            ProcessPoolExecutor(
                workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker,
                initargs=(recorder.args,),
            )
            if workers > 1
            else None
        )
        self.ahead = 3 * workers
        self.pending: dict[tuple[int, int], Future[_Product] | _Product] = {}
        self.position = {k: i for i, k in enumerate(order)}
        self.next = 0

    def get(self, key: tuple[int, int]) -> "_Product":
        """The frame `key` = (camera, index), made now or collected from a worker."""
        # Keep `ahead` frames submitted beyond the one asked for (frames are first asked for in `order`).
        until = self.position[key] + 1 + (self.ahead if self.pool else 0)
        while self.next < min(until, len(self.order)):
            k = self.order[self.next]
            self.next += 1
            self.pending[k] = self.pool.submit(_make_in_worker, *k) if self.pool else self.recorder.make_frame(*k)
        item = self.pending[key]
        product = item.result() if isinstance(item, Future) else item
        self.uses[key] -= 1
        if self.uses[key] == 0:
            del self.pending[key]
        return product

    def close(self) -> None:
        """Stop the workers (pending frames are abandoned)."""
        if self.pool:
            self.pool.shutdown(cancel_futures=True)


@dataclass(frozen=True)
class _Timeline:
    """All the rig's clocks and schedules of one recording (true times, seconds)."""

    t0: float
    camera_t: tuple[NDArrayF64, NDArrayF64]  # rear, front frame times
    rear_stamp: NDArrayF64  # the rear camera's clock at its frames
    keypoint_frames: NDArrayInt  # rear frames YOLO runs on
    keyframes: NDArrayInt  # front frames that become rtabmap nodes
    imu_t: NDArrayF64
    tf_map_t: NDArrayF64
    grid_t: NDArrayF64


class _Recorder:
    """Writes one recording (see `record_sequence`)."""

    def __init__(
        self, folder: Path, truth: Sequence, building: Building, body: ActorBody, raw: RawConfig, seed: tuple[int, ...]
    ) -> None:
        self.folder, self.truth, self.body, self.raw, self.rig = folder, truth, body, raw, raw.rig
        self.seed = list(seed)
        self.rng = np.random.default_rng([*self.seed, 0x5A11])
        rig = self.rig
        self.cams = (rig.rear, rig.front)
        self.T_base_optical = (mount_of(rig.rear).T_base_optical, mount_of(rig.front).T_base_optical)
        self.rays: tuple[CameraRays, CameraRays] = (
            camera_rays(rig.rear.camera, raw.render_block),
            camera_rays(rig.front.camera, raw.render_block),
        )
        self.args = (truth, building, body, raw, seed)
        self.building = building
        self._renderer: SceneRenderer | None = None
        self.grid_params = GridParams.from_parameters(rig.rtabmap_parameters)
        self.timeline = self._timeline()
        self._odometry()
        self._optimised_poses()

    # --- schedules -----------------------------------------------------------------------------------
    def _timeline(self) -> _Timeline:
        rig, t = self.rig, self.truth.robot.t
        t0, t1 = float(t[0]), float(t[-1])
        rear_t, front_t = _frame_times(t0, t1, rig.rear.rate_hz), _frame_times(t0, t1, rig.front.rate_hz)
        offset, drift = self.raw.clock_offset_ms * 1e-3, self.raw.clock_drift_ppm * 1e-6
        every = max(1, round(rig.rear.rate_hz / rig.keypoints.rate_hz))
        return _Timeline(
            t0=t0,
            camera_t=(rear_t, front_t),
            rear_stamp=rear_t + offset + drift * (rear_t - t0),
            keypoint_frames=np.arange(0, rear_t.size, every),
            keyframes=np.zeros(0, np.int64),  # chosen once odometry exists
            imu_t=_frame_times(t0, t1, rig.front.imu_rate_hz) if rig.front.imu_topic else np.zeros(0),
            tf_map_t=_frame_times(t0, t1, rig.tf_rate_hz),
            grid_t=_frame_times(t0 + _GRID_MAP_EVERY_S, t1, 1.0 / _GRID_MAP_EVERY_S),
        )

    def _odometry(self) -> None:
        rig, robot = self.rig, self.truth.robot
        tl = self.timeline
        odom_t = _frame_times(tl.t0, float(robot.t[-1]), rig.odometry.rate_hz)
        truth_odom = interpolate_poses(odom_t, robot.t, robot.T_map_base)
        self.odom = simulate_odometry(odom_t, truth_odom, np.random.default_rng([*self.seed, 0x0D0]), UKF_DRIFT)
        front_t = tl.camera_t[_FRONT]
        self.vo = simulate_odometry(
            front_t,
            interpolate_poses(front_t, robot.t, robot.T_map_base),
            np.random.default_rng([*self.seed, 0x0D1]),
            VISUAL_DRIFT,
        )
        self.odom_at_front = interpolate_poses(front_t, odom_t, self.odom.T_odom_base)
        step = max(1, round(rig.front.rate_hz / rig.keyframe_rate_hz))
        keep, last = [], None
        for k in range(0, front_t.size, step):  # rtabmap adds a node only after enough motion
            T = self.odom_at_front[k]
            if last is not None:
                rel = invert(last) @ T
                if np.linalg.norm(rel[:2, 3]) < _KEYFRAME_MOVE[0] and abs(yaw_of(rel)) < _KEYFRAME_MOVE[1]:
                    continue
            keep.append(k)
            last = T
        self.timeline = dataclasses.replace(tl, keyframes=np.array(keep, dtype=np.int64))

    def _optimised_poses(self) -> None:
        """rtabmap's optimised keyframe poses: truth plus a small error smooth along the graph."""
        robot, tl = self.truth.robot, self.timeline
        key_t = tl.camera_t[_FRONT][tl.keyframes]
        truth = interpolate_poses(key_t, robot.t, robot.T_map_base)
        rng = np.random.default_rng([*self.seed, 0x0B7])
        n = key_t.size
        err = np.stack([smooth_noise(n, 1.0, 3.0, rng) for _ in range(3)], axis=1) if n else np.zeros((0, 3))
        err *= [_OPT_SD_M, _OPT_SD_M, _OPT_SD_RAD]
        yaw = yaw_of(truth) + err[:, 2]
        self.T_map_base_opt = planar_pose(truth[:, 0, 3] + err[:, 0], truth[:, 1, 3] + err[:, 1], yaw)
        self.T_odom_base_key = self.odom_at_front[tl.keyframes]
        self.correction = self.T_map_base_opt @ invert(self.T_odom_base_key)  # map <- odom at each node

    # --- frames ----------------------------------------------------------------------------------------
    def renderer(self) -> SceneRenderer:
        """The building's ray-casting scene, built on first use (worker processes build their own)."""
        if self._renderer is None:
            self._renderer = SceneRenderer(self.building, clothes_seed=zlib.crc32(self.truth.meta.actor.encode()))
        return self._renderer

    def _truth_at(self, t: float) -> tuple[NDArrayF64, NDArrayF64]:
        robot, human = self.truth.robot, self.truth.human
        T = interpolate_poses(np.array([t]), robot.t, robot.T_map_base)[0]
        joints = _interp_rows(np.array([t]), human.t, human.joints_map.astype(np.float64))[0]
        return T, joints

    def make_frame(self, cam: int, k: int) -> _Product:
        """Render and encode one camera frame (thread-safe: its randomness is its own)."""
        spec, tl = self.cams[cam], self.timeline
        t = float(tl.camera_t[cam][k])
        T_map_base, joints = self._truth_at(t)
        T_map_optical = T_map_base @ self.T_base_optical[cam]
        rng = np.random.default_rng([*self.seed, 0xF00 + cam, k])
        key_index = int(np.searchsorted(tl.keyframes, k)) if cam == _FRONT else -1
        keyframe = cam == _FRONT and key_index < tl.keyframes.size and tl.keyframes[key_index] == k
        frame = self.renderer().render(
            self.rays[cam],
            T_map_optical,
            body_capsules(joints, self.body),
            rng,
            depth_max_m=spec.depth_max_m,
            coarse=not keyframe,
        )
        raw = self.raw.raw_images
        color: bytes | np.ndarray = frame.rgb if raw else encode_image(frame.rgb, quality=_JPEG_QUALITY)
        depth: bytes | np.ndarray = (
            frame.depth_mm
            if raw
            else COMPRESSED_DEPTH_HEADER + encode_png16(frame.depth_mm, level=self.raw.png_level, fast=True)
        )
        detection = None
        if cam == _REAR and k % max(1, round(spec.rate_hz / self.rig.keypoints.rate_hz)) == 0:
            joints_cam = transform_points(invert(T_map_optical), joints[:17])
            detection = detect_person(
                joints_cam,
                spec.camera,
                frame.depth_true_m,
                np.random.default_rng([*self.seed, 0xD37, k]),
                self.raw.keypoints,
            )
        if not keyframe:
            return _Product(color, depth, detection)
        return self._keyframe(key_index, t, frame.rgb, frame.depth_mm, color, depth)

    def _keyframe(
        self,
        i: int,
        t: float,
        rgb: np.ndarray,
        depth_mm: np.ndarray,
        color: bytes | np.ndarray,
        depth: bytes | np.ndarray,
    ) -> _Product:
        """A front keyframe: its rtabmap node (image, depth, calibration, local grid) besides the messages."""
        cam = self.rig.front.camera
        T_base_optical = self.T_base_optical[_FRONT]
        pts, _ = backproject(depth_mm.astype(np.float32) * np.float32(0.001), cam.K, decimation=2)
        ground, obstacles = local_grid(transform_points(T_base_optical, pts), self.grid_params)
        k = int(self.timeline.keyframes[i])
        twist = _interp_rows(np.array([t]), self.odom.t, self.odom.twist)[0]
        node = NodeRecord(
            id=i + 1,
            map_id=0,
            stamp_s=t,
            T_odom_base=self.odom_at_front[k],
            image=encode_image(rgb),
            depth=rvl_encode(depth_mm) if self.raw.rvl else encode_png16(depth_mm, level=3),
            calibration=encode_calibration(
                Calibration(
                    cam.width, cam.height, cam.K, np.array(cam.distortion), T_base_optical, self._version_tuple()
                )
            ),
            ground_cells=compress_data(ground[None]) if ground.size else None,
            obstacle_cells=compress_data(obstacles[None]) if obstacles.size else None,
            cell_size_m=self.grid_params.cell_m,
            view_point_m=(float(T_base_optical[0, 3]), float(T_base_optical[1, 3]), float(T_base_optical[2, 3])),
            velocity=(float(twist[0]), float(twist[1]), 0.0, 0.0, 0.0, float(twist[2])),
        )
        return _Product(color, depth, None, node, (ground, obstacles))

    def _version(self) -> str:
        return VERSION_RVL if self.raw.rvl else VERSION_PNG

    def _version_tuple(self) -> tuple[int, int, int]:
        a, b, c = (int(v) for v in self._version().split("."))
        return a, b, c

    # --- events ------------------------------------------------------------------------------------------
    def events(self) -> tuple[NDArrayInt, NDArrayInt, NDArrayInt]:
        """(E,) receive time ns, kind and index of every event, in recording order; dropped images left out."""
        tl, rng = self.timeline, self.rng
        rear_t, front_t = tl.camera_t
        parts: list[tuple[NDArrayInt, _Kind, NDArrayInt]] = []

        def add(kind: _Kind, recv: NDArrayInt, index: NDArrayInt | None = None) -> None:
            idx = np.arange(recv.size) if index is None else index
            if kind in _IMAGE_KINDS and self.raw.drop_rate > 0:
                keep = rng.random(recv.size) >= self.raw.drop_rate
                recv, idx = recv[keep], idx[keep]
            parts.append((recv, kind, idx))

        add(_Kind.TF_STATIC, _ns(np.full(3, tl.t0)))
        for (color, depth, cinfo, dinfo), t_s in (
            ((_Kind.REAR_COLOR, _Kind.REAR_DEPTH, _Kind.REAR_COLOR_INFO, _Kind.REAR_DEPTH_INFO), rear_t),
            ((_Kind.FRONT_COLOR, _Kind.FRONT_DEPTH, _Kind.FRONT_COLOR_INFO, _Kind.FRONT_DEPTH_INFO), front_t),
        ):
            add(cinfo, _arrivals(t_s, _LATENCY_INFO, rng))
            add(dinfo, _arrivals(t_s, _LATENCY_INFO, rng))
            add(color, _arrivals(t_s, _LATENCY_IMAGE, rng))
            add(depth, _arrivals(t_s, _LATENCY_IMAGE, rng))
        kp_t = rear_t[tl.keypoint_frames]
        self.keypoint_recv_s = kp_t + publish_latency_s(kp_t.size, rng, self.raw.keypoints)
        add(_Kind.KEYPOINTS, _ns(np.maximum.accumulate(self.keypoint_recv_s)), tl.keypoint_frames)
        if tl.imu_t.size:
            add(_Kind.IMU, _arrivals(tl.imu_t, _LATENCY_SMALL, rng))
        odom_recv = _arrivals(self.odom.t, _LATENCY_SMALL, rng)
        add(_Kind.ODOM, odom_recv)
        add(_Kind.TF_ODOM, odom_recv + 1)
        add(_Kind.VISUAL_ODOM, _arrivals(front_t, _LATENCY_IMAGE, rng))
        add(_Kind.TF_MAP, _ns(tl.tf_map_t))
        add(_Kind.GRID_MAP, _ns(tl.grid_t + _RTABMAP_DELAY_S))
        add(_Kind.DB_NODE, _ns(front_t[tl.keyframes] + _RTABMAP_DELAY_S), tl.keyframes)
        recv = np.concatenate([p[0] for p in parts])
        kind = np.concatenate([np.full(p[0].size, int(p[1])) for p in parts])
        index = np.concatenate([p[2] for p in parts])
        order = np.lexsort((index, kind, recv))
        return recv[order], kind[order], index[order]

    def topics(self) -> dict[_Kind, Topic]:
        """The recorded topic of each kind of message."""
        rig, raw = self.rig, self.raw.raw_images
        out: dict[_Kind, Topic] = {_Kind.TF_STATIC: Topic(rig.tf_static_topic, TFMESSAGE, latching=True)}
        for cam, (color, depth, cinfo, dinfo) in (
            (rig.rear, (_Kind.REAR_COLOR, _Kind.REAR_DEPTH, _Kind.REAR_COLOR_INFO, _Kind.REAR_DEPTH_INFO)),
            (rig.front, (_Kind.FRONT_COLOR, _Kind.FRONT_DEPTH, _Kind.FRONT_COLOR_INFO, _Kind.FRONT_DEPTH_INFO)),
        ):
            image_type = "sensor_msgs/msg/Image" if raw else "sensor_msgs/msg/CompressedImage"
            out[color] = Topic(cam.color.topic if raw else cam.color.recorded_topic, image_type)
            out[depth] = Topic(
                cam.depth.topic if raw else cam.depth.topic + "/" + Transport.COMPRESSED_DEPTH.value, image_type
            )
            out[cinfo] = Topic(cam.color.info_topic, "sensor_msgs/msg/CameraInfo")
            out[dinfo] = Topic(cam.depth.info_topic, "sensor_msgs/msg/CameraInfo")
        out[_Kind.KEYPOINTS] = Topic(rig.keypoints.topic, KEYPOINTS_TYPE)
        if rig.front.imu_topic:
            out[_Kind.IMU] = Topic(rig.front.imu_topic, "sensor_msgs/msg/Imu")
        out[_Kind.ODOM] = Topic(rig.odometry.topic, "nav_msgs/msg/Odometry")
        out[_Kind.TF_ODOM] = out[_Kind.TF_MAP] = Topic(rig.tf_topic, TFMESSAGE)
        out[_Kind.VISUAL_ODOM] = Topic(rig.visual_odometry.topic, "nav_msgs/msg/Odometry")
        out[_Kind.GRID_MAP] = Topic(rig.grid_map.topic, "nav_msgs/msg/OccupancyGrid")
        return out

    # --- messages ----------------------------------------------------------------------------------------
    def message(self, f: MessageFactory, kind: _Kind, i: int, product: _Product | None) -> Any:
        """The message of one event (index `i` into its kind's schedule; `product` for camera frames)."""
        rig, tl = self.rig, self.timeline
        if kind is _Kind.TF_STATIC:
            return f.tf([(int(_ns(tl.t0)), parent, child, T) for parent, child, T in static_transforms(rig)[i]])
        if kind in _CAMERA_KINDS:
            return self._camera_message(f, kind, i, product)
        if kind is _Kind.IMU:
            header = f.header(int(_ns(tl.imu_t[i])), rig.front.frame("imu_optical"), i)
            return f.imu(header, self.imu.gyro_rad_s[i], self.imu.accel_mps2[i])
        if kind in (_Kind.ODOM, _Kind.VISUAL_ODOM):
            odo, topic, drift = (
                (self.odom, rig.odometry, UKF_DRIFT)
                if kind is _Kind.ODOM
                else (self.vo, rig.visual_odometry, VISUAL_DRIFT)
            )
            header = f.header(int(_ns(odo.t[i])), rig.odom_frame, i)
            return f.odometry(header, topic.child_frame, odo.T_odom_base[i], odo.twist[i], max(drift.jitter_m, 1e-3))
        if kind is _Kind.GRID_MAP:
            return f.grid(f.header(int(_ns(tl.grid_t[i])), rig.map_frame, i), self._grid())
        if kind is _Kind.TF_ODOM:
            stamp, parent, child, T = self.odom.t[i], rig.odom_frame, rig.base_frame, self.odom.T_odom_base[i]
        else:
            stamp, parent, child, T = tl.tf_map_t[i], rig.map_frame, rig.odom_frame, self._map_to_odom(tl.tf_map_t[i])
        return f.tf([(int(_ns(stamp)), parent, child, T)])

    def _camera_message(self, f: MessageFactory, kind: _Kind, i: int, product: _Product | None) -> Any:
        """Colour, depth, camera_info or keypoints of camera frame `i`."""
        rear = kind in _REAR_KINDS
        cam = self.rig.rear if rear else self.rig.front
        stamp = self.timeline.rear_stamp[i] if rear else self.timeline.camera_t[_FRONT][i]
        if kind is _Kind.KEYPOINTS:
            assert product is not None
            every = max(1, round(cam.rate_hz / self.rig.keypoints.rate_hz))
            header = f.header(int(_ns(stamp)), cam.optical_frame, i // every)
            det = product.detection
            if det is None:
                empty = np.zeros(0, np.float32)
                return f.keypoints(header, cam.width, cam.height, empty, empty, empty)
            return f.keypoints(header, cam.width, cam.height, np.array([det.score]), det.box, det.keypoints)
        header = f.header(int(_ns(stamp)), cam.optical_frame, i)
        if kind in (_Kind.REAR_COLOR_INFO, _Kind.REAR_DEPTH_INFO, _Kind.FRONT_COLOR_INFO, _Kind.FRONT_DEPTH_INFO):
            return f.camera_info(header, cam.camera)
        assert product is not None
        color = kind in (_Kind.REAR_COLOR, _Kind.FRONT_COLOR)
        data = product.color if color else product.depth
        if isinstance(data, np.ndarray):
            return f.image(header, data, "rgb8" if color else "16UC1")
        return f.compressed_image(header, COLOR_FORMAT if color else DEPTH_FORMAT, data)

    def _map_to_odom(self, t: float) -> NDArrayF64:
        """map <- odom as rtabmap publishes it at time t: the correction of the last node processed."""
        key_t = self.timeline.camera_t[_FRONT][self.timeline.keyframes] + _RTABMAP_DELAY_S
        n = int(np.searchsorted(key_t, t, side="right"))
        return self.correction[n - 1] if n else np.eye(4)

    def _grid(self) -> Any:
        """The map rtabmap has: every node inserted so far, at its optimised pose (none yet: one unknown cell)."""
        if not self.node_cells:
            return grid_from_cells(np.zeros((0, 2)), np.zeros((1, 2)), self.grid_params.cell_m)
        ground = np.concatenate([g for g, _ in self.node_cells])
        obstacles = np.concatenate([o for _, o in self.node_cells])
        return grid_from_cells(ground, obstacles, self.grid_params.cell_m, min_obstacle_share=_OBSTACLE_SHARE)

    # --- writing -----------------------------------------------------------------------------------------
    def _sinks(self) -> dict[RosVersion, list[Sink]]:
        tm = self.truth.meta
        start = datetime.datetime.fromtimestamp(self.timeline.t0, tz=datetime.UTC)
        prefix = f"{tm.id}_{start:%Y-%m-%d-%H-%M-%S}"
        out: dict[RosVersion, list[Sink]] = {}
        for fmt in self.raw.formats:
            sink: Sink
            if fmt is BagFormat.ROS1:
                sink = Ros1BagSink(
                    self.folder,
                    prefix,
                    compression=self.raw.compression,
                    split_bytes=int(self.raw.split_mb * 1e6),
                    unindexed_last=self.raw.unindexed,
                )
            elif fmt is BagFormat.MCAP:
                sink = McapSink(self.folder / f"{tm.id}.mcap")
            else:
                sink = Ros2BagSink(
                    self.folder / f"{tm.id}_{fmt.value.replace('-', '_')}", mcap=fmt is BagFormat.ROS2_MCAP
                )
            out.setdefault(fmt.ros, []).append(sink)
        return out

    def record(self, *, progress: bool) -> list[Path]:
        """Write every message and the database; returns the recording's files."""
        tl = self.timeline
        self.imu = simulate_imu(
            tl.imu_t,
            self.truth.robot.t,
            self.truth.robot.T_map_base,
            T_base_imu(self.rig),
            np.random.default_rng([*self.seed, 0x1A0]),
        )
        self.node_cells: list[tuple[np.ndarray, np.ndarray]] = []
        recv, kind, index = self.events()
        keys = [
            (_FRAME_KINDS[_Kind(kd)], int(i))
            for kd, i in zip(kind.tolist(), index.tolist(), strict=True)
            if _Kind(kd) in _FRAME_KINDS
        ]
        uses = Counter(keys)
        prefetch = _Prefetcher(self, list(dict.fromkeys(keys)), uses, self.raw.workers)
        topics = self.topics()
        sinks = self._sinks()
        factories = {v: MessageFactory(v) for v in sinks}
        db = RtabmapWriter(self.folder / f"{self.truth.meta.id}.db", self._version())
        try:
            with tqdm(
                total=recv.size,
                desc=self.truth.meta.id,
                unit="msg",
                disable=not progress,
                dynamic_ncols=True,
                mininterval=0.5,
            ) as bar:
                for r, kd, i in zip(recv.tolist(), kind.tolist(), index.tolist(), strict=True):
                    k = _Kind(kd)
                    product = prefetch.get((_FRAME_KINDS[k], i)) if k in _FRAME_KINDS else None
                    if k is _Kind.DB_NODE:
                        assert product is not None
                        self._add_node(db, product)
                    else:
                        for version, f in factories.items():
                            data = f.serialize(self.message(f, k, i, product))
                            for sink in sinks[version]:
                                sink.write(topics[k], r, data)
                    bar.update()
        finally:
            prefetch.close()
        files = [p for group in sinks.values() for sink in group for p in sink.close()]
        self._finish_database(db)
        return [*files, db.path]

    def _add_node(self, db: RtabmapWriter, product: _Product) -> None:
        node, cells = product.node, product.cells_base
        assert node is not None and cells is not None
        T = self.T_map_base_opt[node.id - 1]
        self.node_cells.append((transform_points(T, cells[0])[:, :2], transform_points(T, cells[1])[:, :2]))
        db.add_node(node, processed_s=node.stamp_s + _RTABMAP_DELAY_S)
        db.add_statistics(
            node.id,
            node.stamp_s,
            {
                "Loop/Id/": 0.0,
                "Memory/Working_memory_size/": float(node.id),
                "Timing/Total/ms": 35.0 + 10.0 * self.rng.random(),
            },
        )

    def _finish_database(self, db: RtabmapWriter) -> None:
        """Links (neighbours and loop closures, both ways), then a clean or unclean shutdown."""
        info = np.diag([1e4, 1e4, 1e4, 1e4, 1e4, 1e4])
        odom, opt = self.T_odom_base_key, self.T_map_base_opt
        n = opt.shape[0]
        for a in range(n - 1):
            rel = invert(odom[a]) @ odom[a + 1]
            db.add_link(a + 1, a + 2, LinkType.NEIGHBOR, rel, info)
            db.add_link(a + 2, a + 1, LinkType.NEIGHBOR, invert(rel), info)
        key_t = self.timeline.camera_t[_FRONT][self.timeline.keyframes]
        for b in range(n):
            old = np.flatnonzero(key_t < key_t[b] - _LOOP_MIN_GAP_S)
            if old.size == 0:
                continue
            dist = np.linalg.norm(opt[old, :2, 3] - opt[b, :2, 3], axis=1)
            turn = np.abs(wrap_angle(yaw_of(opt[old]) - yaw_of(opt[b])))
            near = old[(dist < _LOOP_MAX_M) & (turn < 0.5)]
            if near.size:
                a = int(near[np.argmin(dist[np.isin(old, near)])])
                rel = invert(opt[b]) @ opt[a]
                db.add_link(b + 1, a + 1, LinkType.GLOBAL_CLOSURE, rel, info)
                db.add_link(a + 1, b + 1, LinkType.GLOBAL_CLOSURE, invert(rel), info)
        if self.raw.unclean_shutdown:
            db.close_unclean()
            return
        params = dict(self.rig.rtabmap_parameters)
        if self.raw.rvl:
            params["Mem/DepthCompressionFormat"] = ".rvl"
        db.close_clean(
            opt_ids=np.arange(1, n + 1),
            T_map_base=opt,
            grid=self._grid(),
            parameters=params,
            closed_s=float(self.truth.robot.t[-1]) + 1.0,
            memory=(n, n),
        )

    def manifest(self, files: list[Path]) -> dict[str, Any]:
        """recording.json: what was simulated and where it went."""
        raw, tm, tl = self.raw, self.truth.meta, self.timeline
        return {
            "format": "realim-raw-recording",
            "format_version": 1,
            "id": tm.id,
            "building": tm.building,
            "actor": tm.actor,
            "rig": self.rig.name,
            "start_s": tl.t0,
            "duration_s": float(self.truth.robot.t[-1] - tl.t0),
            "formats": [f.value for f in raw.formats],
            "files": [{"name": p.name, "bytes": _size(p)} for p in files],
            "rtabmap": {
                "version": self._version(),
                "keyframes": int(tl.keyframes.size),
                "clean_shutdown": not raw.unclean_shutdown,
            },
            "faults": {
                "drop_rate": raw.drop_rate,
                "clock_offset_ms": raw.clock_offset_ms,
                "clock_drift_ppm": raw.clock_drift_ppm,
                "compression": raw.compression.value,
                "split_mb": raw.split_mb,
                "unindexed": raw.unindexed,
                "unclean_shutdown": raw.unclean_shutdown,
            },
            "keypoints": dataclasses.asdict(raw.keypoints),
            "images": "raw" if raw.raw_images else "compressed",
            "render_block": raw.render_block,
            "seed": self.seed,
            "truth": TRUTH_DIR,
        }


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size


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
        truth: the simulated sequence (truth tracks, building map).
        building: its building (mesh for rendering).
        body: the actor.
        raw: how to record.
        seed: seed of every random choice of the recording.
        progress: show a progress bar.

    Returns:
        The folder.

    Raises:
        OutputExistsError: the folder exists.
    """
    with atomic_dir(folder) as tmp:
        recorder = _Recorder(tmp, truth, building, body, raw, seed)
        files = recorder.record(progress=progress)
        write_sequence(_with_rig_cameras(truth, raw.rig), tmp / TRUTH_DIR)
        write_json(tmp / RECORDING_FILE, recorder.manifest(files))
    return folder


def _with_rig_cameras(truth: Sequence, rig: RigProfile) -> Sequence:
    """The truth with the cameras of the rig that recorded it (its resolution and mounts, not Sim-IM's default)."""
    cameras = {"rear": mount_of(rig.rear).mounted, "front": mount_of(rig.front).mounted}
    return dataclasses.replace(truth, meta=dataclasses.replace(truth.meta, cameras=cameras))


def synth_raw(out: Path, config: SynthConfig, raw: RawConfig, *, progress: bool = True) -> Path:
    """Simulate every sequence of a configuration as a raw recording under `out` (written atomically).

    Raises:
        OutputExistsError: `out` exists already.
    """
    with atomic_dir(out) as tmp:
        for plan, building, body, truth in simulated_sequences(config):
            record_sequence(tmp / plan.id, truth, building, body, raw, (*plan.seed, 0x4A57), progress=progress)
    return out
