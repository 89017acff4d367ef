import json
from pathlib import Path

from click.testing import CliRunner
from raw_recordings import SEQ, rig_of
from shared_data import ROS1_BAGS, require_shared

from realim.cli import cli
from realim.raw.inspect import format_inspection, inspect_path


def test_inspect_bag_ros2_mcap_and_database(formats_recording: Path) -> None:
    rig = rig_of("formats")
    bag = inspect_path(next(formats_recording.glob("*.bag")))
    kp = bag["topics"][rig.keypoints.topic]
    assert bag["kind"] == "ros1" and kp["type"] == "realim_msgs/msg/PersonKeypoints"
    assert kp["rate_hz"] == 15.0 and kp["seq_gaps"] == 0 and kp["stamp_gaps"] == 0
    assert kp["stamps_out_of_receive_order"] == 0
    for other in (formats_recording / f"{SEQ}_ros2_mcap", formats_recording / f"{SEQ}.mcap"):
        got = inspect_path(other)
        assert {t: v["messages"] for t, v in got["topics"].items()} == {
            t: v["messages"] for t, v in bag["topics"].items()
        }
    db = inspect_path(formats_recording / f"{SEQ}.db")
    assert db["version"] == "0.20.23" and db["nodes"] > 3 and db["links"] == {"neighbor": db["nodes"] - 1}
    assert db["calibration"][0]["width"] == rig.front.width and db["optimised_poses"] == db["nodes"]
    assert db["optimised_map"]["occupied_cells"] > 0
    text = format_inspection(db)
    assert "version: 0.20.23" in text and "Grid/RangeMax=6" in text


def test_inspect_reports_gaps_and_the_unfinished_bag(faulty_recording: Path) -> None:
    rig = rig_of("faulty")
    part = inspect_path(sorted(faulty_recording.glob("*.bag"))[0])
    assert part["topics"][rig.rear.depth.recorded_topic]["seq_gaps"] > 0
    result = CliRunner().invoke(cli, ["inspect", str(next(faulty_recording.glob("*.bag.active")))])
    assert result.exit_code == 2 and "bag is not indexed" in result.stderr
    result = CliRunner().invoke(cli, ["inspect", "--tolerant", "--json", str(next(faulty_recording.glob("*.active")))])
    assert result.exit_code == 0 and json.loads(result.output)[0]["tolerant_scan"]
    db = inspect_path(faulty_recording / f"{SEQ}.db")
    assert db["optimised_poses"] == 0 and db["optimised_map"] is None and db["depth_format"] == "rvl"


def test_inspect_real_bags_on_the_command_line() -> None:
    bag = ROS1_BAGS / "robot_localization" / "test" / "test2.bag"
    require_shared(bag)
    result = CliRunner().invoke(cli, ["inspect", str(bag)])
    assert result.exit_code == 0
    assert "sensor_msgs/msg/Imu" in result.output and "nav_msgs/msg/Odometry" in result.output
