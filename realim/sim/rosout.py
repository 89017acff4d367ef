"""ROS messages of the Sim-IM rig and the files they are recorded into: ROS1 bags, rosbag2 folders, MCAP.

`MessageFactory` builds rosbags message objects for ROS 1 (Noetic: Header.seq, CameraInfo.K) or ROS 2
(Humble: no seq, CameraInfo.k) and serialises them. The sinks write serialised messages:
- `Ros1BagSink`: what `rosbag record` leaves: optional `--split --size` parts named `<prefix>_<N>.bag`,
  LZ4 or BZ2 chunks, /tf_static only in the first part (rosbag before ros/ros_comm#1850), and optionally an
  unfinished last part `.bag.active` with no index (the recorder was killed);
- `Ros2BagSink`: a rosbag2 folder, sqlite3 or MCAP storage;
- `McapSink`: one plain MCAP file with the ROS 1 profile (what `mcap convert` makes of a bag).
"""

import struct
from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path
from typing import Any, Final, Protocol

import numpy as np
from scipy.spatial.transform import Rotation

from realim.format.camera import PinholeCamera
from realim.format.maps import OccupancyGrid
from realim.raw.rosmsgs import RosVersion, typestore
from realim.typing import NDArrayF64

__all__ = [
    "COLOR_FORMAT",
    "COMPRESSED_DEPTH_HEADER",
    "DEPTH_FORMAT",
    "BagFormat",
    "Compression",
    "McapSink",
    "MessageFactory",
    "Ros1BagSink",
    "Ros2BagSink",
    "Sink",
    "Topic",
    "open_sinks",
]

COMPRESSED_DEPTH_HEADER: Final = struct.pack("<iff", 0, 0.0, 0.0)  # compressed_depth ConfigHeader (unused for 16UC1)
COLOR_FORMAT: Final = "rgb8; jpeg compressed bgr8"
DEPTH_FORMAT: Final = "16UC1; compressedDepth png"


@unique
class BagFormat(StrEnum):
    """Container formats a simulated recording is written in."""

    ROS1 = "ros1"
    ROS2_SQLITE3 = "ros2-sqlite3"
    ROS2_MCAP = "ros2-mcap"
    MCAP = "mcap"

    @property
    def ros(self) -> RosVersion:
        """Which ROS serialisation the format carries."""
        return RosVersion.ROS2 if self in (BagFormat.ROS2_SQLITE3, BagFormat.ROS2_MCAP) else RosVersion.ROS1


@unique
class Compression(StrEnum):
    """ROS1 bag chunk compression."""

    NONE = "none"
    LZ4 = "lz4"
    BZ2 = "bz2"


@dataclass(frozen=True)
class Topic:
    """A recorded topic."""

    name: str
    msgtype: str
    latching: bool = False


class MessageFactory:
    """Builds and serialises the rig's messages for one ROS version."""

    def __init__(self, ros: RosVersion) -> None:
        self.ros = ros
        self.ts = typestore(ros)
        self.t = self.ts.types

    def serialize(self, msg: Any) -> bytes:
        """ROS 1 or CDR bytes of a message."""
        if self.ros is RosVersion.ROS1:
            return bytes(self.ts.serialize_ros1(msg, msg.__msgtype__))
        return bytes(self.ts.serialize_cdr(msg, msg.__msgtype__))

    def time(self, stamp_ns: int) -> Any:
        """builtin_interfaces/Time."""
        return self.t["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)

    def header(self, stamp_ns: int, frame_id: str, seq: int = 0) -> Any:
        """std_msgs/Header (ROS 1 carries `seq`)."""
        H = self.t["std_msgs/msg/Header"]
        if self.ros is RosVersion.ROS1:
            return H(seq=seq, stamp=self.time(stamp_ns), frame_id=frame_id)
        return H(stamp=self.time(stamp_ns), frame_id=frame_id)

    def compressed_image(self, header: Any, fmt: str, data: bytes) -> Any:
        """sensor_msgs/CompressedImage."""
        return self.t["sensor_msgs/msg/CompressedImage"](
            header=header, format=fmt, data=np.frombuffer(data, dtype=np.uint8)
        )

    def image(self, header: Any, array: np.ndarray, encoding: str) -> Any:
        """sensor_msgs/Image of an (H, W) or (H, W, C) array, little-endian."""
        a = np.ascontiguousarray(array)
        return self.t["sensor_msgs/msg/Image"](
            header=header,
            height=a.shape[0],
            width=a.shape[1],
            encoding=encoding,
            is_bigendian=0,
            step=a.strides[0],
            data=a.view(np.uint8).reshape(-1),
        )

    def camera_info(self, header: Any, cam: PinholeCamera) -> Any:
        """sensor_msgs/CameraInfo, plumb_bob, as realsense-ros fills it."""
        K = cam.K
        P = np.zeros((3, 4))
        P[:, :3] = K
        fields = {
            "D": np.array(cam.distortion, dtype=np.float64),
            "K": K.ravel(),
            "R": np.eye(3).ravel(),
            "P": P.ravel(),
        }
        if self.ros is RosVersion.ROS2:
            fields = {k.lower(): v for k, v in fields.items()}
        roi = self.t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return self.t["sensor_msgs/msg/CameraInfo"](
            header=header,
            height=cam.height,
            width=cam.width,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **fields,
        )

    def _vector(self, v: Any) -> Any:
        return self.t["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def _quaternion(self, R: NDArrayF64) -> Any:
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        return self.t["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y), z=float(z), w=float(w))

    def imu(self, header: Any, gyro: NDArrayF64, accel: NDArrayF64) -> Any:
        """sensor_msgs/Imu as realsense-ros publishes it: orientation unset (zero, covariance[0] = -1)."""
        cov_o = np.zeros(9)
        cov_o[0] = -1.0
        Q = self.t["geometry_msgs/msg/Quaternion"]
        return self.t["sensor_msgs/msg/Imu"](
            header=header,
            orientation=Q(x=0.0, y=0.0, z=0.0, w=0.0),
            orientation_covariance=cov_o,
            angular_velocity=self._vector(gyro),
            angular_velocity_covariance=np.diag([0.01] * 3).ravel(),
            linear_acceleration=self._vector(accel),
            linear_acceleration_covariance=np.diag([0.01] * 3).ravel(),
        )

    def odometry(self, header: Any, child: str, T: NDArrayF64, twist: NDArrayF64, pose_sd: float) -> Any:
        """nav_msgs/Odometry of a base pose and its planar twist (forward, lateral, yaw rate)."""
        pose = self.t["geometry_msgs/msg/Pose"](
            position=self.t["geometry_msgs/msg/Point"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
            orientation=self._quaternion(T[:3, :3]),
        )
        tw = self.t["geometry_msgs/msg/Twist"](
            linear=self._vector([twist[0], twist[1], 0.0]), angular=self._vector([0.0, 0.0, twist[2]])
        )
        cov = np.diag([pose_sd**2, pose_sd**2, 1e-6, 1e-6, 1e-6, (pose_sd / 2) ** 2]).ravel()
        return self.t["nav_msgs/msg/Odometry"](
            header=header,
            child_frame_id=child,
            pose=self.t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
            twist=self.t["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=cov),
        )

    def tf(self, transforms: list[tuple[int, str, str, NDArrayF64]]) -> Any:
        """tf2_msgs/TFMessage of (stamp_ns, parent, child, T_parent_child) transforms."""
        out = []
        for stamp, parent, child, T in transforms:
            tr = self.t["geometry_msgs/msg/Transform"](
                translation=self._vector(T[:3, 3]), rotation=self._quaternion(T[:3, :3])
            )
            out.append(
                self.t["geometry_msgs/msg/TransformStamped"](
                    header=self.header(stamp, parent), child_frame_id=child, transform=tr
                )
            )
        return self.t["tf2_msgs/msg/TFMessage"](transforms=out)

    def grid(self, header: Any, grid: OccupancyGrid) -> Any:
        """nav_msgs/OccupancyGrid (row-major from the lower-left cell, as realim's grids are)."""
        h, w = grid.shape
        origin = self.t["geometry_msgs/msg/Pose"](
            position=self.t["geometry_msgs/msg/Point"](x=grid.origin_xy_m[0], y=grid.origin_xy_m[1], z=0.0),
            orientation=self.t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        info = self.t["nav_msgs/msg/MapMetaData"](
            map_load_time=header.stamp, resolution=float(grid.resolution_m), width=w, height=h, origin=origin
        )
        return self.t["nav_msgs/msg/OccupancyGrid"](header=header, info=info, data=grid.data.ravel())

    def keypoints(
        self, header: Any, width: int, height: int, scores: np.ndarray, boxes: np.ndarray, keypoints: np.ndarray
    ) -> Any:
        """realim_msgs/PersonKeypoints (see realim.raw.rosmsgs.KEYPOINTS_MSG)."""
        return self.t["realim_msgs/msg/PersonKeypoints"](
            header=header,
            width=width,
            height=height,
            scores=np.asarray(scores, dtype=np.float32).ravel(),
            boxes=np.asarray(boxes, dtype=np.float32).ravel(),
            keypoints=np.asarray(keypoints, dtype=np.float32).ravel(),
        )


class Sink(Protocol):
    """Where serialised messages of one ROS version go."""

    ros: RosVersion

    def write(self, topic: Topic, time_ns: int, data: bytes) -> None:
        """Record one message received at `time_ns`."""

    def close(self) -> list[Path]:
        """Finish; returns the files or folders written."""


def _lz4_roslz4(data: bytes) -> bytes:
    """LZ4 frame that Debian's roslz4 accepts: content checksum on, no stored size, independent blocks.

    python-lz4's defaults (stored size, linked blocks) make rosbag fail with "malformed data to decompress".
    """
    import lz4.frame

    return bytes(
        lz4.frame.compress(data, compression_level=0, content_checksum=True, store_size=False, block_linked=False)
    )


class Ros1BagSink:
    """ROS1 bag(s) as `rosbag record` writes them (see the module docstring)."""

    ros = RosVersion.ROS1

    def __init__(
        self,
        folder: Path,
        prefix: str,
        *,
        compression: Compression = Compression.NONE,
        split_bytes: int = 0,
        unindexed_last: bool = False,
    ) -> None:
        self.folder, self.prefix = folder, prefix
        self.compression, self.split_bytes, self.unindexed_last = compression, split_bytes, unindexed_last
        self.factory = MessageFactory(RosVersion.ROS1)
        self.files: list[Path] = []
        self.part = 0
        self._open()

    def _path(self, active: bool) -> Path:
        name = f"{self.prefix}_{self.part}.bag" if self.split_bytes else f"{self.prefix}.bag"
        return self.folder / (name + ".active" if active else name)

    def _open(self) -> None:
        from rosbags.rosbag1 import Writer

        # The recorder writes every part as .active and renames it on close; only the killed last one stays so.
        self.path = self._path(active=False)
        self.writer = Writer(self.path)
        if self.compression is not Compression.NONE:
            self.writer.set_compression(Writer.CompressionFormat[self.compression.name])
            if self.compression is Compression.LZ4:
                self.writer.compressor = _lz4_roslz4
        self.writer.open()
        self.connections: dict[str, Any] = {}
        self.bytes = 0

    def write(self, topic: Topic, time_ns: int, data: bytes) -> None:
        """Record a message; a part over the split size is closed first (tf_static stays in part 0)."""
        if self.split_bytes and self.bytes > self.split_bytes:
            self._close_part(last=False)
            self.part += 1
            self._open()
        conn = self.connections.get(topic.name)
        if conn is None:
            msgdef, md5 = self.factory.ts.generate_msgdef(topic.msgtype)
            conn = self.writer.add_connection(
                topic.name,
                topic.msgtype,
                msgdef=msgdef,
                md5sum=md5,
                callerid="/realim_sim",
                latching=1 if topic.latching else None,
            )
            self.connections[topic.name] = conn
        self.writer.write(conn, time_ns, data)
        self.bytes += len(data)

    def _close_part(self, *, last: bool) -> None:
        if last and self.unindexed_last:
            self.writer.abort()  # no index; the chunk being filled is lost, as when rosbag record is killed
            active = self._path(active=True)
            self.path.rename(active)
            self.files.append(active)
        else:
            self.writer.close()
            self.files.append(self.path)

    def close(self) -> list[Path]:
        """Close the last part."""
        self._close_part(last=True)
        return self.files


class Ros2BagSink:
    """A rosbag2 folder (sqlite3 or MCAP storage)."""

    ros = RosVersion.ROS2

    def __init__(self, path: Path, *, mcap: bool) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = path
        self.factory = MessageFactory(RosVersion.ROS2)
        plugin = StoragePlugin.MCAP if mcap else StoragePlugin.SQLITE3
        self.writer = Writer(path, version=9, storage_plugin=plugin)
        self.writer.open()
        self.connections: dict[str, Any] = {}

    def write(self, topic: Topic, time_ns: int, data: bytes) -> None:
        """Record a message."""
        conn = self.connections.get(topic.name)
        if conn is None:
            qos = [_transient_local()] if topic.latching else []
            conn = self.writer.add_connection(
                topic.name, topic.msgtype, typestore=self.factory.ts, offered_qos_profiles=qos
            )
            self.connections[topic.name] = conn
        self.writer.write(conn, time_ns, data)

    def close(self) -> list[Path]:
        """Write metadata.yaml."""
        self.writer.close()
        return [self.path]


def _transient_local() -> Any:
    """The QoS /tf_static is offered with (latched)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    never = QosTime(sec=9223372036, nsec=854775807)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL,
        deadline=never,
        lifespan=never,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=never,
        avoid_ros_namespace_conventions=False,
    )


class McapSink:
    """A plain MCAP file with the ROS 1 profile: ros1msg schemas, ros1-serialised messages."""

    ros = RosVersion.ROS1

    def __init__(self, path: Path) -> None:
        from mcap.writer import Writer

        self.path = path
        self.factory = MessageFactory(RosVersion.ROS1)
        self.stream = path.open("xb")
        self.writer = Writer(self.stream)
        self.writer.start(profile="ros1", library="realim-sim")
        self.channels: dict[str, int] = {}
        self.sequence: dict[str, int] = {}

    def write(self, topic: Topic, time_ns: int, data: bytes) -> None:
        """Record a message."""
        channel = self.channels.get(topic.name)
        if channel is None:
            msgdef, md5 = self.factory.ts.generate_msgdef(topic.msgtype)
            name = topic.msgtype.replace("/msg/", "/")
            schema = self.writer.register_schema(name=name, encoding="ros1msg", data=msgdef.encode())
            meta = {"md5sum": md5, **({"latching": "1"} if topic.latching else {})}
            channel = self.writer.register_channel(
                topic=topic.name, message_encoding="ros1", schema_id=schema, metadata=meta
            )
            self.channels[topic.name] = channel
        seq = self.sequence.get(topic.name, 0)
        self.sequence[topic.name] = seq + 1
        self.writer.add_message(channel_id=channel, log_time=time_ns, data=data, publish_time=time_ns, sequence=seq)

    def close(self) -> list[Path]:
        """Write the summary and close the file."""
        self.writer.finish()  # type: ignore[no-untyped-call]  # mcap's Writer.finish has no annotations
        self.stream.close()
        return [self.path]


def open_sinks(
    folder: Path,
    stem: str,
    bag_prefix: str,
    formats: tuple[BagFormat, ...],
    *,
    compression: Compression = Compression.NONE,
    split_bytes: int = 0,
    unindexed_last: bool = False,
) -> dict[RosVersion, list[Sink]]:
    """One sink per container format, grouped by the ROS serialisation they take (each message is serialised
    once per version).

    Args:
        folder: the recording folder.
        stem: name of the MCAP file (`<stem>.mcap`) and rosbag2 folders (`<stem>_ros2_sqlite3`, `<stem>_ros2_mcap`).
        bag_prefix: ROS1 bag name before `.bag` (`rosbag record` naming: `<id>_<UTC start>`).
        formats: the containers.
        compression: ROS1 chunk compression.
        split_bytes: split ROS1 bags every this many bytes of messages (0: one bag).
        unindexed_last: leave the last ROS1 bag unfinished.
    """
    out: dict[RosVersion, list[Sink]] = {}
    for fmt in formats:
        sink: Sink
        if fmt is BagFormat.ROS1:
            sink = Ros1BagSink(
                folder, bag_prefix, compression=compression, split_bytes=split_bytes, unindexed_last=unindexed_last
            )
        elif fmt is BagFormat.MCAP:
            sink = McapSink(folder / f"{stem}.mcap")
        else:
            sink = Ros2BagSink(folder / f"{stem}_{fmt.value.replace('-', '_')}", mcap=fmt is BagFormat.ROS2_MCAP)
        out.setdefault(fmt.ros, []).append(sink)
    return out
