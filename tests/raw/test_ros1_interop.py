"""The simulated ROS1 bags open in the genuine ROS1 library: Debian's python3-rosbag, in its own interpreter."""

import json
import subprocess
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

SYSTEM_PYTHON = Path("/usr/bin/python3")
# Runs under Debian's Python 3.11 with python3-rosbag: counts per topic, one message of each type deserialised
# (rosbag builds the classes, the custom keypoint type included, from the definitions stored in the bag).
SCRIPT = r"""
import json, sys, collections, rosbag
out = {}
for path in sys.argv[1:]:
    bag = rosbag.Bag(path)
    counts, types = collections.Counter(), {}
    for topic, msg, t in bag.read_messages():
        counts[topic] += 1
        if msg._type not in types:
            types[msg._type] = {"topic": topic, "fields": list(msg.__slots__)}
            if msg._type == "realim_msgs/PersonKeypoints":
                types[msg._type]["keypoints"] = len(msg.keypoints)
            if msg._type == "sensor_msgs/CameraInfo":
                types[msg._type]["K0"] = msg.K[0]
    out[path] = {"counts": dict(counts), "types": types, "compression": bag.get_compression_info().compression}
    bag.close()
print(json.dumps(out))
"""


def have_rosbag() -> bool:
    if not SYSTEM_PYTHON.exists():
        return False
    return subprocess.run([SYSTEM_PYTHON, "-c", "import rosbag"], check=False, capture_output=True).returncode == 0


@pytest.mark.skipif(not have_rosbag(), reason="Debian's python3-rosbag is not installed")
def test_plain_bz2_and_lz4_bags_open_in_debian_rosbag(
    formats_recording: Path, bz2_recording: Path, faulty_recording: Path
) -> None:
    bags = {
        "none": next(formats_recording.glob("*.bag")),
        "bz2": next(bz2_recording.glob("*.bag")),
        "lz4": sorted(faulty_recording.glob("*.bag"))[0],
    }
    done = subprocess.run(
        [SYSTEM_PYTHON, "-c", SCRIPT, *map(str, bags.values())],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    for compression, path in bags.items():
        got = result[str(path)]
        assert got["compression"] == compression
        with AnyReader([path]) as reader:
            ours = {c.topic: c.msgcount for c in reader.connections}
        assert got["counts"] == ours
        types = got["types"]
        assert {
            "sensor_msgs/CompressedImage",
            "sensor_msgs/CameraInfo",
            "sensor_msgs/Imu",
            "nav_msgs/Odometry",
            "tf2_msgs/TFMessage",
            "realim_msgs/PersonKeypoints",
        } <= set(types)
        assert types["realim_msgs/PersonKeypoints"]["keypoints"] % 51 == 0
        assert types["sensor_msgs/CameraInfo"]["K0"] > 0
