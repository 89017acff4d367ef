"""Rig profiles: a robot's cameras, topics, message types, frames and rates (realim/raw/rigs/*.yaml).

A profile is validated by schemas/rig.schema.json. It is the one definition of a rig: Sim-IM's cameras are a
profile's cameras (the default, jiang2024, unless told otherwise), so the simulator renders with exactly a
profile's intrinsics (distortion included) and mounts and records exactly its topics; the converter takes topic
names and roles from it and reads intrinsics and extrinsics from the recording itself (camera_info, /tf_static).
"""

import dataclasses
import math
from dataclasses import dataclass
from enum import StrEnum, unique
from importlib import resources
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml

from realim.errors import ConvertError
from realim.format.camera import MountedCamera, PinholeCamera
from realim.geometry import rot_z, se3
from realim.schema import schema_errors
from realim.typing import NDArrayF64

__all__ = [
    "DEFAULT_RIG",
    "BaseSpec",
    "CameraRole",
    "CameraSpec",
    "Intrinsics",
    "KeypointSource",
    "KeypointSpec",
    "Mount",
    "RigProfile",
    "Stream",
    "TopicSpec",
    "Transport",
    "builtin_rigs",
    "load_rig",
    "rig_from_dict",
    "rig_to_dict",
    "scaled_rig",
    "transport_topic",
]

DEFAULT_RIG: Final = "jiang2024"
# Optical frame of a level camera looking along base +x: optical z = base x, x = -base y, y = -base z.
_R_BASE_LEVEL_OPTICAL: Final = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@unique
class CameraRole(StrEnum):
    """What a camera is for."""

    SLAM = "slam"  # maps and localises (rtabmap's input)
    PERSON = "person"  # watches the person (keypoints + aligned depth)


@unique
class Transport(StrEnum):
    """image_transport flavours of an image topic."""

    RAW = "raw"  # sensor_msgs/Image on the base topic
    COMPRESSED = "compressed"  # sensor_msgs/CompressedImage (JPEG/PNG) on <base>/compressed
    COMPRESSED_DEPTH = "compressedDepth"  # sensor_msgs/CompressedImage (12-byte header + PNG) on <base>/compressedDepth


@unique
class KeypointSource(StrEnum):
    """Where the person's 2D keypoints come from."""

    TOPIC = "topic"
    DETECTOR = "detector"


def transport_topic(base: str, transport: Transport) -> str:
    """The topic an image_transport flavour publishes on, e.g. '/cam/color/image_raw/compressed'."""
    return base if transport is Transport.RAW else f"{base}/{transport.value}"


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics with plumb-bob distortion (k1, k2, p1, p2, k3), pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float]


def _rot_x(angle_rad: float) -> NDArrayF64:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@dataclass(frozen=True)
class Mount:
    """Where a camera's colour optical centre sits on `base_link` (what the simulator builds; a recording's
    /tf_static says it for real).

    The mount is built as: a level camera looking along base +x, turned by `yaw_deg` about base +z, tilted up by
    `tilt_up_deg` about its own x (right) axis, then rolled by `roll_deg` about its optical axis (+90 mounts the
    sensor in portrait, image columns running down the world).

    Attributes:
        xyz_m: optical centre in `base_link`, metres.
        yaw_deg: 0 looks forward, 180 backward.
        tilt_up_deg: optical axis raised above the horizontal.
        roll_deg: rotation about the optical axis.

    Raises:
        ConvertError: a value is not finite (YAML allows .inf and .nan, the schema does not see them).
    """

    xyz_m: tuple[float, float, float]
    yaw_deg: float
    tilt_up_deg: float
    roll_deg: float

    def __post_init__(self) -> None:
        values = (*self.xyz_m, self.yaw_deg, self.tilt_up_deg, self.roll_deg)
        if not all(math.isfinite(v) for v in values):
            msg = f"rig mount {values}: every value must be finite"
            raise ConvertError(msg)

    @property
    def T_base_optical(self) -> NDArrayF64:
        """(4, 4) the colour optical frame (z forward, x right, y down) -> `base_link`, metres."""
        R = (
            rot_z(math.radians(self.yaw_deg))
            @ _R_BASE_LEVEL_OPTICAL
            @ _rot_x(math.radians(self.tilt_up_deg))
            @ rot_z(math.radians(self.roll_deg))
        )
        return se3(R, np.asarray(self.xyz_m, dtype=np.float64))


@dataclass(frozen=True)
class Stream:
    """One image stream of a camera: base topic, its camera_info topic and the transport the simulator records."""

    topic: str
    info_topic: str
    transport: Transport

    @property
    def recorded_topic(self) -> str:
        """The topic the simulator writes (base topic plus the transport's suffix)."""
        return transport_topic(self.topic, self.transport)


@dataclass(frozen=True)
class CameraSpec:
    """A RealSense camera of the rig.

    Attributes:
        name: "front" or "rear".
        role: what it is for.
        model: product name.
        namespace: realsense-ros `camera` argument: topic namespace and tf prefix.
        width: colour (and aligned depth) width, pixels.
        height: colour height, pixels.
        rate_hz: frame rate of colour and aligned depth.
        intrinsics: colour intrinsics at width x height.
        color: the colour stream.
        depth: the aligned depth stream (colour intrinsics and frame).
        depth_max_m: depth range, metres (farther pixels read 0).
        mount: where the simulator mounts it.
        imu_topic: united IMU topic, or None (no IMU).
        imu_rate_hz: IMU rate.
    """

    name: str
    role: CameraRole
    model: str
    namespace: str
    width: int
    height: int
    rate_hz: float
    intrinsics: Intrinsics
    color: Stream
    depth: Stream
    depth_max_m: float
    mount: Mount
    imu_topic: str | None = None
    imu_rate_hz: float = 0.0

    @property
    def camera(self) -> PinholeCamera:
        """The colour camera model (also the aligned depth's), distortion included."""
        k = self.intrinsics
        return PinholeCamera(self.width, self.height, k.fx, k.fy, k.cx, k.cy, k.distortion)

    @property
    def mounted(self) -> MountedCamera:
        """The camera as a sequence records it (`cameras` in sequence.json): its model and its mount."""
        return MountedCamera(camera=self.camera, T_base_optical=self.mount.T_base_optical)

    def frame(self, stream: str) -> str:
        """realsense-ros frame id, e.g. frame("link") -> "cam_rear_link", frame("color_optical") -> "..._frame"."""
        return f"{self.namespace}_link" if stream == "link" else f"{self.namespace}_{stream}_frame"

    @property
    def optical_frame(self) -> str:
        """The colour optical frame: frame of colour, aligned depth and keypoints."""
        return self.frame("color_optical")


@dataclass(frozen=True)
class TopicSpec:
    """A topic with its expected rate and, for odometry, the child frame."""

    topic: str
    rate_hz: float
    child_frame: str = ""


@dataclass(frozen=True)
class KeypointSpec:
    """Where the person's 2D keypoints come from and how they are published."""

    source: KeypointSource
    topic: str
    msgtype: str
    rate_hz: float
    camera: str
    detector: str = "yolov8"


@dataclass(frozen=True)
class BaseSpec:
    """The mobile base: what a planner needs to drive it (profile field `base`; the follow-ahead task uses it).

    Attributes:
        footprint_radius_m: radius of the disc that covers the base on the floor, metres.
        v_max_mps: top forward speed, m/s (the base drives forward only).
        w_max_rad_s: top turn rate, rad/s.
    """

    footprint_radius_m: float
    v_max_mps: float
    w_max_rad_s: float


@dataclass(frozen=True)
class RigProfile:
    """A robot's sensors as its recordings show them (schemas/rig.schema.json).

    Attributes:
        name: profile name, recorded in converted sequences' `rig`.
        description: free text.
        map_frame: rtabmap's map frame id.
        odom_frame: odometry frame id.
        base_frame: robot base frame id.
        front: the SLAM camera.
        rear: the person camera.
        keypoints: the 2D keypoint source.
        odometry: the odometry composed with rtabmap's keyframe poses.
        visual_odometry: rtabmap's visual odometry topic (recorded, not used by convert).
        grid_map: rtabmap's occupancy grid topic.
        tf_topic: /tf.
        tf_static_topic: /tf_static.
        tf_rate_hz: rate of map -> odom on /tf.
        keyframe_rate_hz: rtabmap keyframe (node) rate the simulator writes.
        rtabmap_parameters: rtabmap settings (Info.parameters of the simulated database).
        base: the mobile base's footprint and limits, or None where the profile does not give them.
    """

    name: str
    description: str
    map_frame: str
    odom_frame: str
    base_frame: str
    front: CameraSpec
    rear: CameraSpec
    keypoints: KeypointSpec
    odometry: TopicSpec
    visual_odometry: TopicSpec
    grid_map: TopicSpec
    tf_topic: str
    tf_static_topic: str
    tf_rate_hz: float
    keyframe_rate_hz: float
    rtabmap_parameters: dict[str, str]
    base: BaseSpec | None = None

    def __post_init__(self) -> None:
        if self.front.role is not CameraRole.SLAM or self.rear.role is not CameraRole.PERSON:
            msg = f"rig {self.name}: cameras.front must have role 'slam' and cameras.rear role 'person'"
            raise ConvertError(msg)
        if self.keypoints.camera != "rear":
            msg = f"rig {self.name}: keypoints.camera must be 'rear', the person camera"
            raise ConvertError(msg)

    @property
    def person_camera(self) -> CameraSpec:
        """The camera that watches the person."""
        return self.rear

    @property
    def slam_camera(self) -> CameraSpec:
        """The camera rtabmap maps with."""
        return self.front


def _camera(name: str, d: dict[str, Any]) -> CameraSpec:
    """A camera from its schema-checked profile entry (so the arrays have their lengths)."""
    k = d["intrinsics"]
    m = d["mount"]
    imu = d.get("imu")
    k1, k2, p1, p2, k3 = (float(v) for v in k["distortion"])
    x, y, z = (float(v) for v in m["xyz_m"])
    return CameraSpec(
        name=name,
        role=CameraRole(d["role"]),
        model=d["model"],
        namespace=d["namespace"],
        width=int(d["width"]),
        height=int(d["height"]),
        rate_hz=float(d["rate_hz"]),
        intrinsics=Intrinsics(float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]), (k1, k2, p1, p2, k3)),
        color=Stream(d["color"]["topic"], d["color"]["info_topic"], Transport(d["color"]["transport"])),
        depth=Stream(d["depth"]["topic"], d["depth"]["info_topic"], Transport(d["depth"]["transport"])),
        depth_max_m=float(d["depth"]["max_m"]),
        mount=Mount((x, y, z), float(m["yaw_deg"]), float(m["tilt_up_deg"]), float(m["roll_deg"])),
        imu_topic=imu["topic"] if imu else None,
        imu_rate_hz=float(imu["rate_hz"]) if imu else 0.0,
    )


def _base(d: dict[str, Any] | None) -> BaseSpec | None:
    if d is None:
        return None
    return BaseSpec(float(d["footprint_radius_m"]), float(d["v_max_mps"]), float(d["w_max_rad_s"]))


def _topic(d: dict[str, Any]) -> TopicSpec:
    return TopicSpec(d["topic"], float(d["rate_hz"]), d.get("child_frame", ""))


def rig_from_dict(doc: Any, where: str = "rig") -> RigProfile:
    """Build a profile from a parsed document, checking it against schemas/rig.schema.json.

    Raises:
        ConvertError: the document does not conform (the first problem, with its field).
    """
    problems = schema_errors(doc, "rig")
    if problems:
        field, message = problems[0]
        msg = f"{where}: field '{field}': {message}"
        raise ConvertError(msg)
    kp = doc["keypoints"]
    return RigProfile(
        name=doc["name"],
        description=doc.get("description", ""),
        map_frame=doc["frames"]["map"],
        odom_frame=doc["frames"]["odom"],
        base_frame=doc["frames"]["base"],
        front=_camera("front", doc["cameras"]["front"]),
        rear=_camera("rear", doc["cameras"]["rear"]),
        keypoints=KeypointSpec(
            KeypointSource(kp["source"]),
            kp["topic"],
            kp["type"],
            float(kp["rate_hz"]),
            kp["camera"],
            kp.get("detector", "yolov8"),
        ),
        odometry=_topic(doc["odometry"]),
        visual_odometry=_topic(doc.get("visual_odometry", doc["odometry"])),
        grid_map=_topic(doc.get("grid_map", {"topic": "/rtabmap/grid_map", "rate_hz": 0.2})),
        tf_topic=doc["tf"]["topic"],
        tf_static_topic=doc["tf"]["static_topic"],
        tf_rate_hz=float(doc["tf"]["rate_hz"]),
        keyframe_rate_hz=float(doc["rtabmap"]["keyframe_rate_hz"]),
        rtabmap_parameters=dict(doc["rtabmap"]["parameters"]),
        base=_base(doc.get("base")),
    )


def builtin_rigs() -> list[str]:
    """Names of the profiles shipped in realim/raw/rigs/."""
    folder = resources.files("realim.raw").joinpath("rigs")
    return sorted(p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_rig(name_or_path: str | Path = DEFAULT_RIG) -> RigProfile:
    """A rig profile by built-in name ("jiang2024") or path to a YAML file.

    Raises:
        ConvertError: no such profile, not YAML, or not a valid profile.
    """
    path = Path(name_or_path)
    if path.suffix in {".yaml", ".yml"} or path.exists():
        if not path.is_file():
            msg = f"{path}: rig profile file is missing"
            raise ConvertError(msg)
        text, where = path.read_text(encoding="utf-8"), str(path)
    else:
        name = str(name_or_path)
        if name not in builtin_rigs():
            msg = f"no rig profile '{name}'; built in: {', '.join(builtin_rigs())}, or pass a .yaml path"
            raise ConvertError(msg)
        text = resources.files("realim.raw").joinpath("rigs", f"{name}.yaml").read_text(encoding="utf-8")
        where = f"rig {name}"
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        msg = f"{where}: not valid YAML ({str(err).splitlines()[0]})"
        raise ConvertError(msg) from err
    return rig_from_dict(doc, where)


def scaled_rig(rig: RigProfile, factor: float, *, name: str | None = None) -> RigProfile:
    """The same rig with both cameras' resolution scaled (same field of view), e.g. for small test recordings.

    Pixel centres scale about the image corner: c' = (c + 0.5) * factor - 0.5.

    Raises:
        ConvertError: the factor is not in (0, 1] or leaves an image under 8 pixels.
    """
    if not (0 < factor <= 1 and math.isfinite(factor)):
        msg = f"scaled_rig: factor {factor!r} must be in (0, 1]"
        raise ConvertError(msg)

    def scale(cam: CameraSpec) -> CameraSpec:
        w, h = round(cam.width * factor), round(cam.height * factor)
        if min(w, h) < 8:
            msg = f"scaled_rig: factor {factor} leaves the {cam.name} camera at {w}x{h} pixels (minimum 8)"
            raise ConvertError(msg)
        k = cam.intrinsics
        sx, sy = w / cam.width, h / cam.height
        scaled = Intrinsics(k.fx * sx, k.fy * sy, (k.cx + 0.5) * sx - 0.5, (k.cy + 0.5) * sy - 0.5, k.distortion)
        return dataclasses.replace(cam, width=w, height=h, intrinsics=scaled)

    return dataclasses.replace(
        rig, name=name or f"{rig.name}-x{factor:g}", front=scale(rig.front), rear=scale(rig.rear)
    )


def rig_to_dict(rig: RigProfile) -> dict[str, Any]:
    """The profile as a document that `rig_from_dict` reads back (e.g. to write a scaled rig to YAML)."""

    def camera(c: CameraSpec) -> dict[str, Any]:
        k, m = c.intrinsics, c.mount
        doc: dict[str, Any] = {
            "role": c.role.value,
            "model": c.model,
            "namespace": c.namespace,
            "width": c.width,
            "height": c.height,
            "rate_hz": c.rate_hz,
            "intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "distortion": list(k.distortion)},
            "color": {"topic": c.color.topic, "info_topic": c.color.info_topic, "transport": c.color.transport.value},
            "depth": {
                "topic": c.depth.topic,
                "info_topic": c.depth.info_topic,
                "transport": c.depth.transport.value,
                "max_m": c.depth_max_m,
            },
            "mount": {
                "xyz_m": list(m.xyz_m),
                "yaw_deg": m.yaw_deg,
                "tilt_up_deg": m.tilt_up_deg,
                "roll_deg": m.roll_deg,
            },
        }
        if c.imu_topic:
            doc["imu"] = {"topic": c.imu_topic, "rate_hz": c.imu_rate_hz}
        return doc

    kp = rig.keypoints
    return {
        "format": "realim-rig",
        "format_version": 1,
        "name": rig.name,
        "description": rig.description,
        "frames": {"map": rig.map_frame, "odom": rig.odom_frame, "base": rig.base_frame},
        "cameras": {"front": camera(rig.front), "rear": camera(rig.rear)},
        "keypoints": {
            "source": kp.source.value,
            "topic": kp.topic,
            "type": kp.msgtype,
            "rate_hz": kp.rate_hz,
            "camera": kp.camera,
            "detector": kp.detector,
        },
        "odometry": {
            "topic": rig.odometry.topic,
            "rate_hz": rig.odometry.rate_hz,
            "child_frame": rig.odometry.child_frame,
        },
        "visual_odometry": {
            "topic": rig.visual_odometry.topic,
            "rate_hz": rig.visual_odometry.rate_hz,
            "child_frame": rig.visual_odometry.child_frame,
        },
        "grid_map": {"topic": rig.grid_map.topic, "rate_hz": rig.grid_map.rate_hz},
        "tf": {"topic": rig.tf_topic, "static_topic": rig.tf_static_topic, "rate_hz": rig.tf_rate_hz},
        "rtabmap": {"keyframe_rate_hz": rig.keyframe_rate_hz, "parameters": dict(rig.rtabmap_parameters)},
        **({"base": dataclasses.asdict(rig.base)} if rig.base is not None else {}),
    }
