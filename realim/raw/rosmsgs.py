"""ROS message types: pinned rosbags typestores, the custom keypoint message, and field access across ROS 1/2.

`Stores.ROS1_NOETIC` lacks tf2_msgs/TFMessage and every vendor type; both are registered here from their .msg
text (the TFMessage md5 then matches ROS: 94810edda583a504dfda3829e70d7eec). Readers of recordings build types
from the definitions stored in the files instead (rosbags AnyReader, `typestore_from_definitions`).
"""

from enum import StrEnum, unique
from functools import cache
from typing import Any, Final

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from realim.errors import ConvertError
from realim.format.camera import PinholeCamera
from realim.geometry import se3

__all__ = [
    "COCO_KEYPOINTS",
    "KEYPOINTS_MSG",
    "KEYPOINTS_TYPE",
    "TFMESSAGE",
    "TFMESSAGE_MSG",
    "RosVersion",
    "camera_from_info",
    "field",
    "normalize_msgtype",
    "stamp_ns",
    "transforms_from_quaternions",
    "typestore",
    "typestore_from_definitions",
]

TFMESSAGE: Final = "tf2_msgs/msg/TFMessage"
TFMESSAGE_MSG: Final = "geometry_msgs/TransformStamped[] transforms\n"

KEYPOINTS_TYPE: Final = "realim_msgs/msg/PersonKeypoints"
# The documented keypoint message (docs/convert.md): YOLOv8-pose output for one image.
KEYPOINTS_MSG: Final = """\
# The people YOLOv8-pose found in one image, COCO-17 keypoints in source pixels.
# header.stamp: the stamp of that image (not the time of inference); header.frame_id: its optical frame.
std_msgs/Header header
uint32 width          # width of the image the detector ran on, pixels
uint32 height         # its height, pixels
float32[] scores      # (P,) person box confidence
float32[] boxes       # (P*4,) x1 y1 x2 y2 per person, pixels
float32[] keypoints   # (P*17*3,) u v confidence per keypoint; u = v = 0 where confidence < 0.5 (as ultralytics)
"""
COCO_KEYPOINTS: Final = 17


@unique
class RosVersion(StrEnum):
    """Which ROS a recording is from (serialisation and field names differ)."""

    ROS1 = "ros1"
    ROS2 = "ros2"


@cache
def typestore(version: RosVersion) -> Typestore:
    """The pinned store the simulator writes with: Noetic or Humble, plus TFMessage and the keypoint message."""
    if version is RosVersion.ROS1:
        store = get_typestore(Stores.ROS1_NOETIC)
        store.register(get_types_from_msg(TFMESSAGE_MSG, TFMESSAGE))
    else:
        store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(KEYPOINTS_MSG, KEYPOINTS_TYPE))
    return store


def typestore_from_definitions(definitions: dict[str, str]) -> Typestore:
    """A store holding exactly the types a recording defines (ROS1 connection or MCAP schema text).

    Args:
        definitions: message type -> its full definition text (dependencies after `===` / `MSG:` lines).

    Raises:
        ConvertError: a definition does not parse.
    """
    store = get_typestore(Stores.EMPTY)
    for name, text in definitions.items():
        try:
            store.register(get_types_from_msg(text, name))
        except Exception as err:  # rosbags raises several parser error types
            msg = f"message definition of {name} does not parse ({err}); the recording's type text is corrupt"
            raise ConvertError(msg) from err
    return store


def normalize_msgtype(name: str) -> str:
    """'sensor_msgs/Imu' or 'sensor_msgs/msg/Imu' -> 'sensor_msgs/msg/Imu'."""
    pkg, _, rest = name.partition("/")
    return name if rest.startswith("msg/") else f"{pkg}/msg/{rest}"


def stamp_ns(stamp: Any) -> int:
    """A builtin_interfaces/Time (ROS 1 or 2) as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def field(msg: Any, ros1_name: str) -> Any:
    """A field that ROS 1 spells upper case and ROS 2 lower case (CameraInfo K/k, D/d, R/r, P/p)."""
    value = getattr(msg, ros1_name, None)
    return getattr(msg, ros1_name.lower()) if value is None else value


def camera_from_info(info: Any, where: str) -> PinholeCamera:
    """The camera model of a sensor_msgs/CameraInfo (plumb_bob or no distortion).

    Raises:
        ConvertError: another distortion model, or an intrinsic matrix without focal lengths.
    """
    K = np.asarray(field(info, "K"), dtype=np.float64)
    D = np.asarray(field(info, "D"), dtype=np.float64)
    model = str(info.distortion_model)
    if D.size and model not in {"plumb_bob", "rational_polynomial"}:
        msg = f"{where}: distortion model '{model}' is not supported; realim reads plumb_bob camera_info"
        raise ConvertError(msg)
    if K.size != 9 or K[0] <= 0 or K[4] <= 0:
        msg = f"{where}: camera_info has no valid intrinsic matrix K ({K.tolist()})"
        raise ConvertError(msg)
    k1, k2, p1, p2, k3 = (float(v) for v in np.pad(D[:5], (0, max(0, 5 - D.size))))
    return PinholeCamera(
        int(info.width), int(info.height), float(K[0]), float(K[4]), float(K[2]), float(K[5]), (k1, k2, p1, p2, k3)
    )


def transforms_from_quaternions(xyz: np.ndarray, quat_xyzw: np.ndarray, where: str) -> np.ndarray:
    """Transforms from translations and ROS-order quaternions (x, y, z, w).

    Args:
        xyz: (N, 3) translations, metres.
        quat_xyzw: (N, 4) quaternions, any norm above zero.
        where: what the values are, for the error message.

    Returns:
        (N, 4, 4) transforms.

    Raises:
        ConvertError: a quaternion has (near) zero norm, as an unset orientation has.
    """
    from scipy.spatial.transform import Rotation

    q = np.asarray(quat_xyzw, dtype=np.float64).reshape(-1, 4)
    if q.shape[0] and np.linalg.norm(q, axis=1).min() < 1e-9:
        msg = f"{where}: a quaternion has zero norm; expected rotations"
        raise ConvertError(msg)
    return se3(Rotation.from_quat(q).as_matrix(), np.asarray(xyz, dtype=np.float64).reshape(-1, 3))
