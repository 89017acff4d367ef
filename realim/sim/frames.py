"""One camera frame of a recording, rendered and encoded: its message payloads, its detection, its rtabmap node.

Each frame is rendered at its true time from the truth (robot pose, skeleton) through the rig camera's model,
distortion included (`realim.sim.sensors`). Colour becomes JPEG and depth compressedDepth (or raw arrays with
`raw_images`); the rear camera's frames on the detector's schedule get their keypoints; the front camera's
keyframes become rtabmap nodes (image, depth, calibration, local grid, odometry, velocity). Every frame's
randomness is its own, so frames can be made in any order, in any process, with the same bytes.
"""

import zlib
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from realim.format.sequence import Sequence
from realim.geometry import interpolate_poses, invert, transform_points
from realim.raw.rig import CameraSpec, RigProfile
from realim.raw.rtabmap.codecs import (
    Calibration,
    compress_data,
    encode_calibration,
    encode_image,
    encode_png16,
    rvl_encode,
)
from realim.raw.rtabmap.grid import GridParams, backproject, local_grid
from realim.raw.rtabmap.writer import NodeRecord
from realim.sim.actor import ActorBody
from realim.sim.building import Building
from realim.sim.database import rtabmap_version, version_tuple
from realim.sim.depthpng import encode_depth_png
from realim.sim.keypoints import Detection, KeypointModel, detect_person
from realim.sim.rosout import COMPRESSED_DEPTH_HEADER
from realim.sim.schedule import CameraId, Schedule, keypoint_stride
from realim.sim.sensors import CameraRays, SceneRenderer, body_capsules, camera_rays
from realim.sim.slam import SlamRun
from realim.typing import NDArrayF32, NDArrayF64, NDArrayU8

__all__ = ["FrameMaker", "FrameOptions", "FrameProduct"]

JPEG_QUALITY: Final = 80  # compressed_image_transport's default


@dataclass(frozen=True)
class FrameOptions:
    """How frames are encoded.

    Attributes:
        raw_images: payloads are arrays (sensor_msgs/Image) instead of JPEG / compressedDepth bytes.
        png_level: deflate level of compressedDepth PNGs (ISA-L: 0-3, higher levels take 3).
        rvl: keyframe depth in the database as RVL instead of 16-bit PNG.
        render_block: cast the building on blocks of this many pixels (the person and keyframes per pixel).
        keypoints: the detector's noise and misses.
    """

    raw_images: bool = False
    png_level: int = 1
    rvl: bool = False
    render_block: int = 2
    keypoints: KeypointModel = field(default_factory=KeypointModel)


@dataclass(frozen=True, eq=False)
class FrameProduct:
    """What one camera frame contributes to the recording.

    Attributes:
        color: JPEG bytes, or (H, W, 3) uint8 RGB with `raw_images`.
        depth: compressedDepth bytes (header + PNG), or (H, W) uint16 mm with `raw_images`.
        detection: the person's keypoints (rear frames the detector runs on; None: not detected or not run).
        node: the rtabmap node (front keyframes only).
        cells_base: the node's (G, 3) floor and (O, 3) obstacle cell centres in `base_link`, metres.
    """

    color: bytes | np.ndarray
    depth: bytes | np.ndarray
    detection: Detection | None = None
    node: NodeRecord | None = None
    cells_base: tuple[NDArrayF32, NDArrayF32] | None = None


def _interp_rows(t_query: NDArrayF64, t: NDArrayF64, values: np.ndarray) -> NDArrayF64:
    """Linear interpolation of (N, ...) samples at (Q,) times (clamped at the ends)."""
    i = np.clip(np.searchsorted(t, t_query) - 1, 0, t.size - 2)
    w = np.clip((t_query - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0).reshape(-1, *([1] * (values.ndim - 1)))
    return np.asarray((1 - w) * values[i] + w * values[i + 1])


class FrameMaker:
    """Makes the camera frames of one recording (picklable: worker processes get a copy and build their own
    renderer).

    Args:
        truth: the simulated sequence (robot and human truth).
        building: its building (mesh for rendering).
        body: the actor (capsule radii).
        rig: the cameras.
        schedule: frame times and the detector's frames.
        slam: keyframes, odometry at the front frames.
        options: encoding options.
        seed: the recording's seed; frame k of camera c draws from (seed, 0xF00 + c, k).
    """

    def __init__(
        self,
        truth: Sequence,
        building: Building,
        body: ActorBody,
        rig: RigProfile,
        schedule: Schedule,
        slam: SlamRun,
        options: FrameOptions,
        seed: tuple[int, ...],
    ) -> None:
        self.truth, self.building, self.body, self.rig = truth, building, body, rig
        self.schedule, self.slam, self.options, self.seed = schedule, slam, options, seed
        self.cameras: tuple[CameraSpec, CameraSpec] = (rig.rear, rig.front)
        self.T_base_optical = (rig.rear.mount.T_base_optical, rig.front.mount.T_base_optical)
        self.rays: tuple[CameraRays, CameraRays] = (
            camera_rays(rig.rear.camera, options.render_block),
            camera_rays(rig.front.camera, options.render_block),
        )
        self.grid_params = GridParams.from_parameters(rig.rtabmap_parameters)
        self._renderer: SceneRenderer | None = None

    def __getstate__(self) -> dict[str, Any]:
        """What a worker process receives: everything but the ray-casting scene (it builds its own)."""
        return {**self.__dict__, "_renderer": None}

    def renderer(self) -> SceneRenderer:
        """The building's ray-casting scene, built on first use in each process."""
        if self._renderer is None:
            self._renderer = SceneRenderer(self.building, clothes_seed=zlib.crc32(self.truth.meta.actor.encode()))
        return self._renderer

    def _truth_at(self, t_s: float) -> tuple[NDArrayF64, NDArrayF64]:
        """(4, 4) T_map_base and (18, 3) joints in `map` at a time, interpolated from the truth."""
        robot, human = self.truth.robot, self.truth.human
        T = interpolate_poses(np.array([t_s]), robot.t, robot.T_map_base)[0]
        joints = _interp_rows(np.array([t_s]), human.t, human.joints_map.astype(np.float64))[0]
        return T, joints

    def make(self, cam: CameraId, k: int) -> FrameProduct:
        """Render and encode frame `k` of camera `cam`."""
        spec, opt = self.cameras[cam], self.options
        t = float(self.schedule.camera_t[cam][k])
        T_map_base, joints = self._truth_at(t)
        T_map_optical = T_map_base @ self.T_base_optical[cam]
        key_index = self.slam.keyframe_index(k) if cam is CameraId.FRONT else None
        frame = self.renderer().render(
            self.rays[cam],
            T_map_optical,
            body_capsules(joints, self.body),
            np.random.default_rng([*self.seed, 0xF00 + cam, k]),
            depth_max_m=spec.depth_max_m,
            coarse=key_index is None,
        )
        color: bytes | np.ndarray = frame.rgb if opt.raw_images else encode_image(frame.rgb, quality=JPEG_QUALITY)
        depth: bytes | np.ndarray = (
            frame.depth_mm
            if opt.raw_images
            else COMPRESSED_DEPTH_HEADER + encode_depth_png(frame.depth_mm, level=opt.png_level)
        )
        detection = None
        if cam is CameraId.REAR and k % keypoint_stride(self.rig) == 0:
            detection = detect_person(
                transform_points(invert(T_map_optical), joints[:17]),
                spec.camera,
                frame.depth_true_m,
                np.random.default_rng([*self.seed, 0xD37, k]),
                opt.keypoints,
            )
        if key_index is None:
            return FrameProduct(color, depth, detection)
        node, cells = self._node(key_index, t, frame.rgb, frame.depth_mm)
        return FrameProduct(color, depth, None, node, cells)

    def _node(
        self, i: int, t_s: float, rgb: NDArrayU8, depth_mm: np.ndarray
    ) -> tuple[NodeRecord, tuple[NDArrayF32, NDArrayF32]]:
        """The rtabmap node of front keyframe `i` (image, depth, calibration, local grid) and its grid cells."""
        cam = self.rig.front.camera
        T_base_optical = self.T_base_optical[CameraId.FRONT]
        # rtabmap back-projects through the pinhole K alone: it expects rectified images (the D455's colour
        # stream of the default rig has no distortion).
        pts, _ = backproject(depth_mm.astype(np.float32) * np.float32(0.001), cam.K, decimation=2)
        ground, obstacles = local_grid(transform_points(T_base_optical, pts), self.grid_params)
        k = int(self.slam.keyframes[i])
        odom = self.slam.odom
        twist = _interp_rows(np.array([t_s]), odom.t, odom.twist)[0]
        version = rtabmap_version(self.options.rvl)
        node = NodeRecord(
            id=i + 1,
            map_id=0,
            stamp_s=t_s,
            T_odom_base=self.slam.T_odom_base_front[k],
            image=encode_image(rgb),
            depth=rvl_encode(depth_mm) if self.options.rvl else encode_png16(depth_mm, level=3),
            calibration=encode_calibration(
                Calibration(
                    cam.width, cam.height, cam.K, np.array(cam.distortion), T_base_optical, version_tuple(version)
                )
            ),
            ground_cells=compress_data(ground[None]) if ground.size else None,
            obstacle_cells=compress_data(obstacles[None]) if obstacles.size else None,
            cell_size_m=self.grid_params.cell_m,
            view_point_m=(float(T_base_optical[0, 3]), float(T_base_optical[1, 3]), float(T_base_optical[2, 3])),
            velocity=(float(twist[0]), float(twist[1]), 0.0, 0.0, 0.0, float(twist[2])),
        )
        return node, (ground, obstacles)
