"""The simulated rig's raw recordings: layout, topics, rates, clocks and faults, read back independently."""

import json
from dataclasses import replace
from pathlib import Path
from typing import Any, Final, TypeVar

import numpy as np
import pytest
from raw_recordings import RECORDINGS, SEQ, recording, rig_of, small_rig
from rosbags.highlevel import AnyReader
from rosbags.typesys.stores.ros1_noetic import (
    sensor_msgs__msg__CameraInfo as CameraInfo,
)
from rosbags.typesys.stores.ros1_noetic import (
    sensor_msgs__msg__CompressedImage as CompressedImage,
)
from rosbags.typesys.stores.ros1_noetic import (
    sensor_msgs__msg__Imu as Imu,
)
from test_synth import tree_digest

from realim.errors import SimError
from realim.format.sequence import read_complete_sequence
from realim.geometry import interpolate_poses
from realim.raw.rosmsgs import KEYPOINTS_TYPE, TFMESSAGE, RosVersion, typestore
from realim.sim.events import EventKind, make_events
from realim.sim.keypoints import KeypointModel
from realim.sim.recording import RawConfig, record_sequence, synth_raw
from realim.sim.rosout import BagFormat
from realim.sim.schedule import make_schedule
from realim.sim.slam import PROCESSING_DELAY_S, simulate_slam
from realim.sim.synth import SynthConfig, simulated_sequences


@pytest.fixture(scope="module")
def formats(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return recording(tmp_path_factory, "formats")


@pytest.fixture(scope="module")
def faulty(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return recording(tmp_path_factory, "faulty")


Recorded = list[tuple[int, str, bytes]]  # receive time ns, message type, serialised message
ROS1_TYPES: Final = typestore(RosVersion.ROS1)
Msg = TypeVar("Msg", CameraInfo, CompressedImage, Imu)


def decode(raw: bytes, cls: type[Msg]) -> Msg:
    """A serialised ROS1 message of one of Noetic's types, typed as its rosbags class."""
    msg = ROS1_TYPES.deserialize_ros1(raw, cls.__msgtype__)
    assert isinstance(msg, cls)
    return msg


def decode_user_type(raw: bytes, msgtype: str) -> Any:
    """A serialised ROS1 message of a type registered from its .msg text (rosbags has no class to narrow to)."""
    return ROS1_TYPES.deserialize_ros1(raw, msgtype)


def read_all(paths: list[Path]) -> dict[str, Recorded]:
    out: dict[str, Recorded] = {}
    with AnyReader(paths) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, conn.msgtype, raw))
    return out


def test_layout_and_manifest(formats: Path) -> None:
    names = sorted(p.name for p in formats.iterdir())
    assert names == [
        f"{SEQ}.db",
        f"{SEQ}.mcap",
        f"{SEQ}_2023-11-14-22-13-20.bag",
        f"{SEQ}_ros2_mcap",
        f"{SEQ}_ros2_sqlite3",
        "recording.json",
        "truth",
    ]
    manifest = json.loads((formats / "recording.json").read_text())
    assert manifest["rig"] == rig_of("formats").name and manifest["rtabmap"]["clean_shutdown"]
    assert {f["name"] for f in manifest["files"]} >= {f"{SEQ}.db", f"{SEQ}.mcap"}
    truth = read_complete_sequence(formats / "truth")
    assert truth.meta.id == SEQ and truth.human.t[0] == manifest["start_s"]


def test_topics_rates_and_messages_follow_the_rig(formats: Path) -> None:
    rig = rig_of("formats")
    msgs = read_all([formats / f"{SEQ}_2023-11-14-22-13-20.bag"])
    assert rig.front.imu_topic is not None  # the rig records its front camera's IMU
    expected = {
        rig.rear.color.recorded_topic: rig.rear.rate_hz,
        rig.rear.depth.recorded_topic: rig.rear.rate_hz,
        rig.rear.depth.info_topic: rig.rear.rate_hz,
        rig.front.color.recorded_topic: rig.front.rate_hz,
        rig.front.imu_topic: rig.front.imu_rate_hz,
        rig.keypoints.topic: rig.keypoints.rate_hz,
        rig.odometry.topic: rig.odometry.rate_hz,
        rig.visual_odometry.topic: rig.visual_odometry.rate_hz,
    }
    t = read_complete_sequence(formats / "truth").robot.t
    for topic, rate in expected.items():
        assert abs(len(msgs[topic]) - rate * (t[-1] - t[0])) <= 1.5, topic
    info = decode(msgs[rig.rear.depth.info_topic][0][2], CameraInfo)
    assert (info.width, info.height, info.distortion_model) == (rig.rear.width, rig.rear.height, "plumb_bob")
    assert np.allclose(info.D, rig.rear.intrinsics.distortion) and info.K[0] == rig.rear.intrinsics.fx
    assert info.header.frame_id == "cam_rear_color_optical_frame"
    imu = decode(msgs[rig.front.imu_topic][0][2], Imu)
    assert imu.orientation_covariance[0] == -1 and imu.orientation.w == 0  # realsense publishes no orientation
    assert (
        9.0 < np.linalg.norm([imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z]) < 10.6
    )
    depth = decode(msgs[rig.rear.depth.recorded_topic][0][2], CompressedImage)
    assert depth.format == "16UC1; compressedDepth png" and bytes(depth.data[12:16]) == b"\x89PNG"
    statics = [decode_user_type(raw, TFMESSAGE) for _, _, raw in msgs["/tf_static"]]
    parents: dict[str, list[str]] = {}
    for msg in statics:
        for tr in msg.transforms:
            parents.setdefault(tr.child_frame_id, []).append(tr.header.frame_id)
    assert parents["cam_rear_link"] == ["base_link"]
    assert sorted(parents["cam_rear_color_optical_frame"]) == [
        "cam_rear_aligned_depth_to_color_frame",
        "cam_rear_color_frame",
    ]


def test_keypoints_arrive_after_their_image_and_hide_low_confidence(formats: Path) -> None:
    rig = rig_of("formats")
    msgs = read_all([formats / f"{SEQ}_2023-11-14-22-13-20.bag"])
    late, zeroed, low = [], 0, 0
    for t, msgtype, raw in msgs[rig.keypoints.topic]:
        assert msgtype == KEYPOINTS_TYPE
        kp = decode_user_type(raw, msgtype)
        stamp = kp.header.stamp.sec * 10**9 + kp.header.stamp.nanosec
        late.append((t - stamp) * 1e-9)
        people = np.asarray(kp.keypoints).reshape(-1, 17, 3)
        low += int((people[..., 2] < 0.5).sum())
        zeroed += int((people[people[..., 2] < 0.5][:, :2] == 0).all(axis=1).sum())
    assert min(late) >= 0.04 and max(late) <= 0.09 + 0.01
    assert low > 0 and zeroed == low  # ultralytics writes (0, 0) below 0.5


def test_the_containers_hold_the_same_messages(formats: Path) -> None:
    ros1 = read_all([formats / f"{SEQ}_2023-11-14-22-13-20.bag"])
    for folder in (f"{SEQ}_ros2_sqlite3", f"{SEQ}_ros2_mcap"):
        ros2 = read_all([formats / folder])
        assert {k: len(v) for k, v in ros2.items()} == {k: len(v) for k, v in ros1.items()}
        assert [t for t, _, _ in ros2["/yolov8/keypoints"]] == [t for t, _, _ in ros1["/yolov8/keypoints"]]
    from mcap.reader import make_reader

    with (formats / f"{SEQ}.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None  # the writer finished the file
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts == {k: len(v) for k, v in ros1.items()}
    assert {s.encoding for s in summary.schemas.values()} == {"ros1msg"}


def test_faults_are_in_the_files(faulty: Path) -> None:
    rig = rig_of("faulty")
    parts = sorted(faulty.glob("*.bag"))
    active = sorted(faulty.glob("*.bag.active"))
    assert len(parts) >= 2 and len(active) == 1 and active[0].name.endswith(f"_{len(parts)}.bag.active")
    msgs = read_all(parts)
    first = read_all(parts[:1])
    assert "/tf_static" in first and all("/tf_static" not in read_all([p]) for p in parts[1:])
    seqs = [decode(raw, CompressedImage).header.seq for _, _, raw in msgs[rig.rear.depth.recorded_topic]]
    assert sum(np.diff(seqs) - 1) > 0  # dropped frames leave seq gaps

    # the rear camera's clock runs 40 ms ahead (+ drift) of the front's: compare stamps with receive times
    def lag(topic: str) -> float:
        stamps = [decode(raw, CameraInfo).header.stamp for _, _, raw in msgs[topic]]
        return min(t - (s.sec * 10**9 + s.nanosec) for (t, _, _), s in zip(msgs[topic], stamps, strict=True)) * 1e-9

    assert lag(rig.front.color.info_topic) - lag(rig.rear.depth.info_topic) == pytest.approx(0.040, abs=0.003)
    with parts[0].open("rb") as f:
        assert b"compression=lz4" in f.read(300_000)


def test_bad_raw_options_are_one_line_errors() -> None:
    with pytest.raises(SimError, match=r"--drop-rate 0\.9 is outside 0\.\.0\.5"):
        RawConfig(drop_rate=0.9)
    with pytest.raises(SimError, match="formats are ros1, ros2-sqlite3, ros2-mcap, mcap"):
        RawConfig(formats=("ros3",))  # type: ignore[arg-type]  # a string, as from the command line, unknown
    with pytest.raises(SimError, match="apply to ROS1 bags"):
        RawConfig(formats=(BagFormat.MCAP,), unindexed=True)


def test_same_seed_same_bytes_in_one_process_or_in_workers(faulty: Path, tmp_path: Path) -> None:
    """Every frame's randomness is its own: rendering in worker processes writes the same files, faults and all."""
    config, raw = RECORDINGS["faulty"].configs()
    again = synth_raw(tmp_path / "w2", config, replace(raw, workers=2), progress=False)
    assert tree_digest(again / SEQ) == tree_digest(faulty)


def test_truth_with_other_cameras_is_refused(tmp_path: Path) -> None:
    config = SynthConfig(buildings=1, sequences_per_building=1, minutes=0.1, seed=7)
    plan, building, body, truth = next(simulated_sequences(config))  # Sim-IM's full-resolution cameras
    with pytest.raises(SimError, match=r"records other cameras than rig jiang2024-x0\.25"):
        record_sequence(tmp_path / "r", truth, building, body, RawConfig(rig=small_rig()), plan.seed)
    assert not (tmp_path / "r").exists()


def test_slam_keyframes_and_the_published_correction(formats: Path) -> None:
    """Keyframes need the rig's motion thresholds between them; map <- odom on /tf is the last processed node's."""
    truth = read_complete_sequence(formats / "truth")
    rig = rig_of("formats")
    schedule = make_schedule(truth.robot.t, rig)
    slam = simulate_slam(truth.robot, schedule, rig, (3, 0, 0, 0x4A57))
    rel = np.linalg.inv(slam.T_odom_base_key[:-1]) @ slam.T_odom_base_key[1:]
    moved = (np.linalg.norm(rel[:, :2, 3], axis=1) >= 0.1) | (np.abs(np.arctan2(rel[:, 1, 0], rel[:, 0, 0])) >= 0.1)
    assert slam.keyframes.size >= 3 and moved.all()
    assert np.array_equal(slam.T_map_odom_at(slam.keyframe_t[0]), np.eye(4))  # not processed yet
    after = slam.keyframe_t[1] + PROCESSING_DELAY_S + 1e-6
    expected = slam.T_map_base_key[1] @ np.linalg.inv(slam.T_odom_base_key[1])
    assert np.allclose(slam.T_map_odom_at(after), expected)
    # the correction takes odometry onto the optimised pose, a few millimetres from the truth
    truth_key = interpolate_poses(slam.keyframe_t, truth.robot.t, truth.robot.T_map_base)
    assert np.abs(slam.T_map_base_key[:, :2, 3] - truth_key[:, :2, 3]).max() < 0.02


def test_events_are_in_receive_order_after_their_stamps(formats: Path) -> None:
    truth = read_complete_sequence(formats / "truth")
    rig = rig_of("formats")
    schedule = make_schedule(truth.robot.t, rig, clock_offset_ms=0.0)
    slam = simulate_slam(truth.robot, schedule, rig, (3, 0, 0, 0x4A57))
    events = make_events(schedule, slam, np.random.default_rng(0), keypoints=KeypointModel(), drop_rate=0.2)
    assert (np.diff(events.recv_ns) >= 0).all()
    rear = events.kind == EventKind.REAR_COLOR
    stamps = schedule.rear_t[events.index[rear]]
    assert (events.recv_ns[rear] * 1e-9 >= stamps + 0.012 - 1e-6).all()  # the transport's latency floor
    assert 0.7 < rear.sum() / schedule.rear_t.size < 0.9  # a fifth dropped
    assert (events.kind == EventKind.DB_NODE).sum() == slam.keyframes.size
