"""Reading recordings: every container, header-stamp order, unindexed and truncated bags, real third-party bags."""

import hashlib
from pathlib import Path

import numpy as np
import pytest
from raw_recordings import SEQ, rig_of
from shared_data import ROS1_BAGS

from realim.errors import ConvertError
from realim.raw.bags import BagKind, Recording, classify
from realim.raw.rosmsgs import transforms_from_quaternions


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def containers(rec: Path) -> dict[str, list[Path]]:
    return {
        "ros1": sorted(rec.glob("*.bag")),
        "ros2-sqlite3": [rec / f"{SEQ}_ros2_sqlite3"],
        "ros2-mcap": [rec / f"{SEQ}_ros2_mcap"],
        "mcap": [rec / f"{SEQ}.mcap"],
    }


def test_every_container_lists_and_streams_the_same(formats_recording: Path) -> None:
    rig = rig_of("formats")
    topics = [rig.keypoints.topic, rig.rear.depth.recorded_topic, rig.odometry.topic]
    seen = {}
    for name, paths in containers(formats_recording).items():
        with Recording(paths) as rec:
            assert rec.topics[rig.keypoints.topic].msgtype == "realim_msgs/msg/PersonKeypoints"
            stamps = {t: [m.stamp_ns for m in rec.stamped(topics) if m.topic == t] for t in topics}
            seen[name] = {t: len(s) for t, s in stamps.items()}
            for s in stamps.values():
                assert np.all(np.diff(s) >= 0)
            first = next(rec.messages([rig.odometry.topic]))
            odo = rec.deserialize(first)
            assert (
                odo.child_frame_id == "base_link"
                and first.stamp_ns == odo.header.stamp.sec * 10**9 + odo.header.stamp.nanosec
            )
            assert (first.seq >= 0) == (name in ("ros1", "mcap"))  # ROS 2 headers carry no seq
    assert len({tuple(v.items()) for v in seen.values()}) == 1


def test_stamp_order_differs_from_receive_order(formats_recording: Path) -> None:
    """Keypoints arrive after the images they belong to: receive order is not stamp order across topics."""
    rig = rig_of("formats")
    topics = [rig.keypoints.topic, rig.rear.depth.recorded_topic]
    with Recording(containers(formats_recording)["ros1"]) as rec:
        received = [m.stamp_ns for m in rec.messages(topics)]
        stamped = [m.stamp_ns for m in rec.stamped(topics)]
    assert np.any(np.diff(received) < 0) and np.all(np.diff(stamped) >= 0)
    assert sorted(received) == stamped and rec.late == 0


def test_direct_and_lazy_reads_match_rosbags(formats_recording: Path, faulty_recording: Path) -> None:
    """realim reads uncompressed bags in place through the index; lazy topics come as a header prefix."""
    from rosbags.highlevel import AnyReader

    rig = rig_of("formats")
    depth = rig.rear.depth.recorded_topic
    for bags, in_place in (
        (containers(formats_recording)["ros1"], True),
        (sorted(faulty_recording.glob("*.bag")), False),
    ):
        with AnyReader(bags) as reader:
            expected = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
        with Recording(bags) as rec:
            assert [(m.topic, m.bag_ns, rec.payload(m)) for m in rec.messages(rec.topics)] == expected
            lazy = list(rec.messages(rec.topics, lazy=[depth]))
            assert [(m.topic, m.bag_ns, rec.payload(m)) for m in lazy] == expected
            images = [m for m in lazy if m.topic == depth]
            assert images and all((m.offset >= 0) == in_place for m in images)  # LZ4 chunks are read whole
            assert all(m.offset < 0 for m in lazy if m.topic != depth)
            first = rec.deserialize(images[0])
            assert images[0].stamp_ns == first.header.stamp.sec * 10**9 + first.header.stamp.nanosec
            assert images[0].seq == first.header.seq and len(first.data) > 1000


def test_unindexed_and_truncated_bags(faulty_recording: Path, tmp_path: Path) -> None:
    active = next(faulty_recording.glob("*.bag.active"))
    before = sha(active)
    with pytest.raises(ConvertError, match=r"bag is not indexed .*rosbag reindex.* --tolerant"):
        Recording([active])
    with Recording([active], tolerant=True) as rec:
        n = sum(1 for _ in rec.messages(rec.topics))
        assert n == sum(t.count for t in rec.topics.values()) > 0
        assert "tolerant scan read" in rec.warnings[0]
    assert sha(active) == before
    whole = sorted(faulty_recording.glob("*.bag"))[0]
    cut = tmp_path / "cut.bag"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * 0.6)])
    with pytest.raises(ConvertError, match=r"cut.bag: cannot be read"):
        Recording([cut])
    with Recording([cut], tolerant=True) as rec:
        got = sum(1 for _ in rec.messages(rec.topics))
        assert any("stopped at a damaged record" in w for w in rec.warnings)
    with Recording([whole]) as full:
        assert 0 < got < sum(t.count for t in full.topics.values())


def test_classify_and_mixed_inputs(formats_recording: Path, tmp_path: Path) -> None:
    paths = containers(formats_recording)
    assert classify(paths["ros1"][0]) is BagKind.ROS1 and classify(paths["mcap"][0]) is BagKind.MCAP
    assert classify(paths["ros2-sqlite3"][0]) is BagKind.ROS2
    with pytest.raises(ConvertError, match="not a mix"):
        Recording([*paths["ros1"], *paths["mcap"]])
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(ConvertError, match="not a ROS bag"):
        Recording([tmp_path / "notes.txt"])
    with pytest.raises(ConvertError, match=r"no metadata\.yaml"):
        Recording([tmp_path])


@pytest.mark.shared_data(ROS1_BAGS)
def test_real_bags_open_list_stream_and_decode() -> None:
    bags = sorted(ROS1_BAGS.rglob("*.bag"))
    assert len(bags) == 4
    before = {b: sha(b) for b in bags}
    for bag in bags:
        with Recording([bag]) as rec:
            assert rec.topics
            last = 0
            for m in rec.messages(rec.topics):
                assert m.bag_ns >= last
                last = m.bag_ns
    husky = ROS1_BAGS / "robot_localization" / "test" / "test1.bag"
    with Recording([husky]) as rec:
        assert rec.topics["/imu/data"].count == 11865 and rec.topics["/husky_velocity_controller/odom"].count == 3952
        imu = [rec.deserialize(m) for m in rec.messages(["/imu/data"])][:200]
        gyro = np.array([[i.angular_velocity.x, i.angular_velocity.y, i.angular_velocity.z] for i in imu])
        accel = np.array([[i.linear_acceleration.x, i.linear_acceleration.y, i.linear_acceleration.z] for i in imu])
        assert np.isfinite(gyro).all() and 8.0 < np.median(np.linalg.norm(accel, axis=1)) < 11.0
        odo = [rec.deserialize(m) for m in rec.messages(["/husky_velocity_controller/odom"])]
        xyz = np.array([[o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z] for o in odo])
        q = np.array(
            [
                [
                    o.pose.pose.orientation.x,
                    o.pose.pose.orientation.y,
                    o.pose.pose.orientation.z,
                    o.pose.pose.orientation.w,
                ]
                for o in odo
            ]
        )
        T = transforms_from_quaternions(xyz, q, "odom")
        assert np.allclose(T[:, :3, :3] @ T[:, :3, :3].transpose(0, 2, 1), np.eye(3), atol=1e-6)
        assert np.linalg.norm(np.diff(xyz, axis=0), axis=1).max() < 1.0  # a smooth track
    assert {b: sha(b) for b in bags} == before
