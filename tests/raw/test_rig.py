import copy
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from realim.errors import ConvertError
from realim.raw.rig import (
    CameraRole,
    Mount,
    Transport,
    builtin_rigs,
    load_rig,
    rig_from_dict,
    rig_to_dict,
    scaled_rig,
)


def test_default_rig_is_the_papers_robot() -> None:
    rig = load_rig()
    assert rig.name == "jiang2024" and "jiang2024" in builtin_rigs()
    front, rear = rig.front, rig.rear
    assert (front.role, front.width, front.height, front.rate_hz) == (CameraRole.SLAM, 640, 480, 15)
    assert (rear.role, rear.width, rear.height, rear.rate_hz) == (CameraRole.PERSON, 1280, 720, 30)
    assert front.imu_topic == "/cam_front/imu" and front.imu_rate_hz == 200 and rear.imu_topic is None
    assert rear.depth_max_m == 6.0 and rear.mount.roll_deg == 90 and rear.mount.tilt_up_deg == 5
    assert rear.color.recorded_topic == "/cam_rear/color/image_raw/compressed"
    assert rear.depth.recorded_topic == "/cam_rear/aligned_depth_to_color/image_raw/compressedDepth"
    assert rear.depth.transport is Transport.COMPRESSED_DEPTH
    assert rear.optical_frame == "cam_rear_color_optical_frame"
    assert rig.keypoints.rate_hz == 15 and rig.odometry.topic == "/odometry/filtered"
    assert rig.visual_odometry.topic == "/rtabmap/odom" and rig.grid_map.topic == "/rtabmap/grid_map"
    assert rig.rtabmap_parameters["Grid/RangeMax"] == "6" and rig.rtabmap_parameters["Reg/Force3DoF"] == "true"


def test_round_trip_and_yaml_path(tmp_path: Path) -> None:
    rig = scaled_rig(load_rig(), 0.5)
    path = tmp_path / "half.yaml"
    path.write_text(yaml.safe_dump(rig_to_dict(rig)), encoding="utf-8")
    assert load_rig(path) == rig == rig_from_dict(rig_to_dict(rig))


def test_scaling_keeps_the_field_of_view() -> None:
    rig, half = load_rig(), scaled_rig(load_rig(), 0.25)
    for full, small in ((rig.front, half.front), (rig.rear, half.rear)):
        assert small.width == full.width // 4
        assert small.intrinsics.fx / small.width == pytest.approx(full.intrinsics.fx / full.width)
        # the principal point keeps its place relative to the image corner
        assert (small.intrinsics.cx + 0.5) / small.width == pytest.approx((full.intrinsics.cx + 0.5) / full.width)
    with pytest.raises(ConvertError, match=r"factor 1.5 must be in \(0, 1\]"):
        scaled_rig(rig, 1.5)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["cameras"]["rear"].pop("depth"), r"field 'cameras.rear': 'depth' is a required property"),
        (lambda d: d["cameras"]["front"].update(width=-3), r"field 'cameras.front.width': -3 is less than"),
        (lambda d: d["keypoints"].update(topic="no slash"), r"field 'keypoints.topic'"),
        (lambda d: d["cameras"]["front"].update(role="person"), r"cameras.front must have role 'slam'"),
    ],
)
def test_bad_profiles_are_refused_naming_the_field(edit: Callable[[dict[str, Any]], None], match: str) -> None:
    doc = copy.deepcopy(rig_to_dict(load_rig()))
    edit(doc)
    with pytest.raises(ConvertError, match=match):
        rig_from_dict(doc, "rig.yaml")


def test_unknown_names_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(ConvertError, match=r"no rig profile 'nope'; built in: jiang2024"):
        load_rig("nope")
    with pytest.raises(ConvertError, match=r"rig profile file is missing"):
        load_rig(tmp_path / "gone.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1,", encoding="utf-8")
    with pytest.raises(ConvertError, match=r"bad.yaml: not valid YAML"):
        load_rig(bad)


def test_mount_geometry_and_the_recorded_camera() -> None:
    """The mount turns a level camera (optical z along base +x) by yaw, tilts it up, rolls it about its axis."""
    rear = load_rig().rear
    T = rear.mount.T_base_optical
    tilt = math.radians(rear.mount.tilt_up_deg)
    assert np.allclose(T[:3, 2], [-math.cos(tilt), 0.0, math.sin(tilt)])  # looks back, tilted up
    assert np.allclose(T[:3, 0], [0.0, 0.0, -1.0], atol=np.sin(tilt))  # rolled 90 deg: image u runs down the world
    assert np.allclose(T[:3, 3], rear.mount.xyz_m) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
    level = Mount((0.0, 0.0, 1.0), 0.0, 0.0, 0.0).T_base_optical[:3, :3]
    assert np.array_equal(level, [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    mounted = rear.mounted
    assert mounted.camera == rear.camera and mounted.camera.distortion == rear.intrinsics.distortion
    assert np.array_equal(mounted.T_base_optical, T)


def test_a_mount_off_to_infinity_is_refused() -> None:
    doc = copy.deepcopy(rig_to_dict(load_rig()))
    doc["cameras"]["rear"]["mount"]["yaw_deg"] = math.inf
    with pytest.raises(ConvertError, match="every value must be finite"):
        rig_from_dict(doc, "rig.yaml")
