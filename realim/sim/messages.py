"""The ROS message of each event of a recording, on the rig profile's topics with its frames and types.

Camera messages carry their camera's clock in the header (the rear camera's may be offset and drift), the
colour optical frame and the frame index as `seq`; keypoint messages count their own `seq`. Odometry and
/tf carry the simulated localisation (`realim.sim.slam`); the grid map is the map rtabmap has at that moment.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np

from realim.format.maps import OccupancyGrid
from realim.raw.rig import RigProfile, Transport, transport_topic
from realim.raw.rosmsgs import KEYPOINTS_TYPE, TFMESSAGE
from realim.sim.events import CAMERA_KINDS, INFO_KINDS, REAR_KINDS, EventKind, stamp_ns
from realim.sim.frames import FrameProduct
from realim.sim.imu import ImuSamples
from realim.sim.odometry import UKF_DRIFT, VISUAL_DRIFT
from realim.sim.realsense import static_transforms
from realim.sim.rosout import COLOR_FORMAT, DEPTH_FORMAT, MessageFactory, Topic
from realim.sim.schedule import CameraId, Schedule, keypoint_stride
from realim.sim.slam import SlamRun
from realim.typing import NDArrayF64

__all__ = ["MessageMaker", "recorded_topics"]

K = EventKind


def recorded_topics(rig: RigProfile, *, raw_images: bool) -> dict[EventKind, Topic]:
    """The topic each kind of message is recorded on (the database node event has none).

    Args:
        rig: topic names.
        raw_images: images on the base topics as sensor_msgs/Image, rather than on the compressed transports.
    """
    out: dict[EventKind, Topic] = {K.TF_STATIC: Topic(rig.tf_static_topic, TFMESSAGE, latching=True)}
    image_type = "sensor_msgs/msg/Image" if raw_images else "sensor_msgs/msg/CompressedImage"
    for cam, (color, depth, color_info, depth_info) in (
        (rig.rear, (K.REAR_COLOR, K.REAR_DEPTH, K.REAR_COLOR_INFO, K.REAR_DEPTH_INFO)),
        (rig.front, (K.FRONT_COLOR, K.FRONT_DEPTH, K.FRONT_COLOR_INFO, K.FRONT_DEPTH_INFO)),
    ):
        out[color] = Topic(cam.color.topic if raw_images else cam.color.recorded_topic, image_type)
        # compressedDepth whatever the profile's depth transport says: the simulator writes 16-bit PNG depth
        depth_topic = transport_topic(cam.depth.topic, Transport.RAW if raw_images else Transport.COMPRESSED_DEPTH)
        out[depth] = Topic(depth_topic, image_type)
        out[color_info] = Topic(cam.color.info_topic, "sensor_msgs/msg/CameraInfo")
        out[depth_info] = Topic(cam.depth.info_topic, "sensor_msgs/msg/CameraInfo")
    out[K.KEYPOINTS] = Topic(rig.keypoints.topic, KEYPOINTS_TYPE)
    if rig.front.imu_topic:
        out[K.IMU] = Topic(rig.front.imu_topic, "sensor_msgs/msg/Imu")
    out[K.ODOM] = Topic(rig.odometry.topic, "nav_msgs/msg/Odometry")
    out[K.TF_ODOM] = out[K.TF_MAP] = Topic(rig.tf_topic, TFMESSAGE)
    out[K.VISUAL_ODOM] = Topic(rig.visual_odometry.topic, "nav_msgs/msg/Odometry")
    out[K.GRID_MAP] = Topic(rig.grid_map.topic, "nav_msgs/msg/OccupancyGrid")
    return out


@dataclass(frozen=True, eq=False)
class MessageMaker:
    """Builds the message of each event from the recording's simulated data.

    Attributes:
        rig: frames, topics, image sizes.
        schedule: sample times and the rear camera's clock.
        slam: odometry and rtabmap's corrections.
        imu: the IMU samples at `schedule.imu_t`.
    """

    rig: RigProfile
    schedule: Schedule
    slam: SlamRun
    imu: ImuSamples

    def message(
        self,
        f: MessageFactory,
        kind: EventKind,
        i: int,
        product: FrameProduct | None = None,
        grid: OccupancyGrid | None = None,
    ) -> Any:
        """The message of one event.

        Args:
            f: message types of the ROS version.
            kind: the event's kind (not `DB_NODE`).
            i: index into the kind's schedule.
            product: the camera frame, for colour, depth and keypoint events.
            grid: the map rtabmap has now, for `GRID_MAP`.
        """
        rig, sc = self.rig, self.schedule
        if kind in (K.TF_STATIC, K.TF_ODOM, K.TF_MAP):
            return f.tf(self._transforms(kind, i))
        if kind in CAMERA_KINDS:
            return self._camera_message(f, kind, i, product)
        if kind is K.IMU:
            header = f.header(int(stamp_ns(sc.imu_t[i])), rig.front.frame("imu_optical"), i)
            return f.imu(header, self.imu.gyro_rad_s[i], self.imu.accel_mps2[i])
        if kind in (K.ODOM, K.VISUAL_ODOM):
            odo, topic, drift = (
                (self.slam.odom, rig.odometry, UKF_DRIFT)
                if kind is K.ODOM
                else (self.slam.visual_odom, rig.visual_odometry, VISUAL_DRIFT)
            )
            header = f.header(int(stamp_ns(odo.t[i])), rig.odom_frame, i)
            return f.odometry(header, topic.child_frame, odo.T_odom_base[i], odo.twist[i], max(drift.jitter_m, 1e-3))
        if kind is not K.GRID_MAP or grid is None:
            msg = f"{kind!r} is not a message, or a GRID_MAP without the map rtabmap has"
            raise ValueError(msg)
        return f.grid(f.header(int(stamp_ns(sc.grid_t[i])), rig.map_frame, i), grid)

    def _transforms(self, kind: EventKind, i: int) -> list[tuple[int, str, str, NDArrayF64]]:
        """(stamp ns, parent, child, T_parent_child) of a /tf_static or /tf message."""
        rig, sc, odom = self.rig, self.schedule, self.slam.odom
        if kind is K.TF_STATIC:
            stamp = int(stamp_ns(sc.t0))
            return [(stamp, parent, child, T) for parent, child, T in static_transforms(rig)[i]]
        if kind is K.TF_ODOM:
            return [(int(stamp_ns(odom.t[i])), rig.odom_frame, rig.base_frame, odom.T_odom_base[i])]
        t = float(sc.tf_map_t[i])
        return [(int(stamp_ns(t)), rig.map_frame, rig.odom_frame, self.slam.T_map_odom_at(t))]

    def _camera_message(self, f: MessageFactory, kind: EventKind, i: int, product: FrameProduct | None) -> Any:
        """Colour, depth, camera_info or keypoints of camera frame `i`."""
        rear = kind in REAR_KINDS
        cam = self.rig.rear if rear else self.rig.front
        stamp = self.schedule.rear_stamp[i] if rear else self.schedule.camera_t[CameraId.FRONT][i]
        if kind in INFO_KINDS:
            return f.camera_info(f.header(int(stamp_ns(stamp)), cam.optical_frame, i), cam.camera)
        if product is None:
            msg = f"{kind!r} needs its camera frame"
            raise ValueError(msg)
        if kind is K.KEYPOINTS:
            header = f.header(int(stamp_ns(stamp)), cam.optical_frame, i // keypoint_stride(self.rig))
            det = product.detection
            if det is None:
                empty = np.zeros(0, np.float32)
                return f.keypoints(header, cam.width, cam.height, empty, empty, empty)
            return f.keypoints(header, cam.width, cam.height, np.array([det.score]), det.box, det.keypoints)
        header = f.header(int(stamp_ns(stamp)), cam.optical_frame, i)
        color = kind in (K.REAR_COLOR, K.FRONT_COLOR)
        data = product.color if color else product.depth
        if isinstance(data, np.ndarray):
            return f.image(header, data, "rgb8" if color else "16UC1")
        return f.compressed_image(header, COLOR_FORMAT if color else DEPTH_FORMAT, data)
