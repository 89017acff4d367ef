"""The static frames of the rig's RealSense cameras, as realsense-ros and robot_state_publisher publish them.

Each camera has a link frame on the robot; realsense-ros hangs its colour, aligned-depth, depth and IMU frames
below it: the colour sensor sits 15 mm to the left of the link, the IMU (gyro) a few millimetres off, and each
optical frame turns x forward / y left / z up into z forward / x right / y down. The rig profile's mount is where
the colour optical frame sits on `base_link`, so the link's pose follows from it.
"""

from typing import Final

import numpy as np

from realim.geometry import invert, se3
from realim.raw.rig import CameraSpec, RigProfile
from realim.typing import NDArrayF64

__all__ = ["StaticTransform", "T_base_imu", "static_transforms"]

R_FRAME_OPTICAL: Final = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
LINK_COLOR_M: Final = (0.0, 0.015, 0.0)
LINK_GYRO_M: Final = (-0.0117, -0.0055, 0.0051)

StaticTransform = tuple[str, str, NDArrayF64]
"""(parent frame, child frame, (4, 4) T_parent_child) of one static transform, metres."""


def _frame(R: NDArrayF64 | None = None, t: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> NDArrayF64:
    return se3(np.eye(3) if R is None else R, np.asarray(t))


def _T_base_link(cam: CameraSpec) -> NDArrayF64:
    """(4, 4) the camera's link frame -> `base_link`, from the mount of its colour optical frame."""
    T_link_optical = _frame(t=LINK_COLOR_M) @ _frame(R_FRAME_OPTICAL)
    return cam.mount.T_base_optical @ invert(T_link_optical)


def static_transforms(rig: RigProfile) -> list[list[StaticTransform]]:
    """The rig's static tf tree, one list per publisher: robot_state_publisher, then each realsense node.

    The aligned depth frame is a second parent of the colour optical frame, with identical values, as
    realsense-ros publishes it with align_depth.
    """
    base: list[StaticTransform] = []
    cameras = []
    for cam in (rig.front, rig.rear):
        T_link_color = _frame(t=LINK_COLOR_M)
        T_color_optical = _frame(R_FRAME_OPTICAL)
        base.append((rig.base_frame, cam.frame("link"), _T_base_link(cam)))
        tree = [
            (cam.frame("link"), cam.frame("color"), T_link_color),
            (cam.frame("color"), cam.optical_frame, T_color_optical),
            (cam.frame("link"), cam.frame("aligned_depth_to_color"), T_link_color),
            (cam.frame("aligned_depth_to_color"), cam.optical_frame, T_color_optical),
            (cam.frame("link"), cam.frame("depth"), _frame()),
            (cam.frame("depth"), cam.frame("depth_optical"), _frame(R_FRAME_OPTICAL)),
        ]
        if cam.imu_topic:
            tree += [
                (cam.frame("link"), cam.frame("gyro"), _frame(t=LINK_GYRO_M)),
                (cam.frame("gyro"), cam.frame("imu_optical"), _frame(R_FRAME_OPTICAL)),
            ]
        cameras.append(tree)
    return [base, *cameras]


def T_base_imu(rig: RigProfile) -> NDArrayF64:
    """(4, 4) the front camera's IMU optical frame -> `base_link`, metres."""
    return _T_base_link(rig.front) @ _frame(t=LINK_GYRO_M) @ _frame(R_FRAME_OPTICAL)
