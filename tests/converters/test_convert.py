"""`convert_recording` on simulated raw recordings: valid output, report, every container, faults, robustness."""

import hashlib
import json
import shutil
import sqlite3
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from raw_recordings import SEQ, converted, empty_bag, recording, rig_of

from realim.converters.convert import (
    KEYFRAME_GAP_S,
    ConvertOptions,
    convert_recording,
    find_recording,
    pick_keyframes,
)
from realim.converters.images import jpeg_of
from realim.errors import ConvertError, OutputExistsError
from realim.format.keyframes import Camera, find_keyframes, read_jpeg
from realim.format.sequence import PoseSource, Sequence, read_complete_sequence
from realim.format.validate import validate_path
from realim.geometry import interpolate_poses, invert
from realim.raw.bags import Message
from realim.raw.rig import rig_to_dict
from realim.raw.rosmsgs import RosVersion
from realim.roundtrip import compare
from realim.sim.recording import TRUTH_DIR
from realim.sim.rosout import MessageFactory


def digests(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_output_is_a_valid_sequence_with_its_report(tmp_path_factory: pytest.TempPathFactory) -> None:
    out = converted(tmp_path_factory, "formats")
    assert validate_path(out) == []
    seq = read_complete_sequence(out)
    meta = json.loads((out / "sequence.json").read_text())
    assert seq.meta.rig == rig_of("formats").name and seq.meta.building == "ha"
    assert {f["name"] for f in meta["source"]["files"]} == {f"{SEQ}_2023-11-14-22-13-20.bag", f"{SEQ}.db"}
    report = meta["report"]
    assert report["warnings"] == [] and report["rtabmap"]["optimised_poses"] and report["rtabmap"]["optimised_map"]
    assert report["sync_residual_ms"]["keypoints_to_depth"]["max"] == 0.0  # same camera, same stamps
    assert abs(report["clock"]["rear_offset_ms"]) < 1.0
    assert 0.5 < report["track_coverage"] <= 1.0
    assert sum(report["dropped_frames"].values()) == 0
    topics = report["topics"]
    assert topics["/yolov8/keypoints"]["rate_hz"] == pytest.approx(15.0, abs=0.01)
    assert topics["/yolov8/keypoints"]["stamps_out_of_receive_order"] == 0
    kinds = set(seq.robot.source.tolist())
    assert kinds <= {PoseSource.OPTIMISED_KEYFRAME, PoseSource.INTERPOLATED, PoseSource.ODOMETRY}
    assert (seq.robot.source == PoseSource.OPTIMISED_KEYFRAME).sum() == report["rtabmap"]["nodes"]


def test_both_cameras_are_recorded_as_the_rig_mounts_them(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Rear from its camera_info and /tf_static, front from rtabmap's camera model: both as the truth has them."""
    cameras = read_complete_sequence(converted(tmp_path_factory, "formats")).meta.cameras
    truth = read_complete_sequence(recording(tmp_path_factory, "formats") / TRUTH_DIR).meta.cameras
    rig = rig_of("formats")
    assert set(cameras) == {"front", "rear"}
    for role, spec in (("front", rig.front), ("rear", rig.rear)):
        np.testing.assert_allclose(cameras[role].T_base_optical, truth[role].T_base_optical, atol=1e-6)
        cam, want = cameras[role].camera, spec.intrinsics
        assert (cam.width, cam.height) == (spec.width, spec.height)
        np.testing.assert_allclose([cam.fx, cam.fy, cam.cx, cam.cy], [want.fx, want.fy, want.cx, want.cy], atol=1e-6)
        assert truth[role].camera == spec.camera  # the truth describes the rig that recorded it


@pytest.mark.parametrize("container", ["ros2-sqlite3", "ros2-mcap", "mcap"])
def test_every_container_converts_to_the_same_sequence(
    tmp_path_factory: pytest.TempPathFactory, container: str
) -> None:
    ref = read_complete_sequence(converted(tmp_path_factory, "formats"))
    other = read_complete_sequence(converted(tmp_path_factory, "formats", container))
    assert np.array_equal(other.human.t, ref.human.t)
    assert np.allclose(other.human.joints_map, ref.human.joints_map, equal_nan=True, atol=1e-4)
    assert np.allclose(other.robot.T_map_base, ref.robot.T_map_base, atol=1e-6)
    assert [(k.name, k.jpeg) for k in other.keyframes] == [(k.name, k.jpeg) for k in ref.keyframes]


def test_faults_are_found_and_reported(tmp_path_factory: pytest.TempPathFactory) -> None:
    rec = recording(tmp_path_factory, "faulty")
    before = digests(rec)
    out = converted(tmp_path_factory, "faulty")
    assert digests(rec) == before  # inputs are only read
    assert validate_path(out) == []
    report = json.loads((out / "sequence.json").read_text())["report"]
    rig = rig_of("faulty")
    assert report["dropped_frames"][rig.rear.depth.recorded_topic] > 0
    assert report["clock"]["rear_offset_ms"] == pytest.approx(-40.0, abs=3.0)  # rear runs 40 ms ahead
    assert report["rtabmap"]["depth_format"] == "rvl" and not report["rtabmap"]["optimised_poses"]
    text = " ".join(report["warnings"])
    assert "no optimised poses" in text and "from the keyframes' local grids" in text and "tolerant scan read" in text
    seq = read_complete_sequence(out)
    assert (seq.robot.source == PoseSource.ODOMETRY).all()


def _in_base(seq: Sequence, t: np.ndarray, joints_map: np.ndarray) -> np.ndarray:
    """(F, 18, 3) joints in the robot's base frame at times t, by the sequence's own robot poses."""
    T_base_map = invert(interpolate_poses(t, seq.robot.t, seq.robot.T_map_base))
    return np.einsum("nij,nkj->nki", T_base_map[:, :3, :3], joints_map) + T_base_map[:, None, :3, 3]


def test_the_faulty_recording_against_its_truth(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Drops, a drifting rear clock, LZ4 split bags, an unfinished bag and rtabmap killed: still within budget.

    Without rtabmap's optimised poses the robot track is the odometry, which drifts from the truth; what the
    converter itself does (clock, lift) is judged relative to the robot, where that drift cancels, against the
    budgets of default detector noise (docs/convert.md): 60 mm MPJPE, 30 mm root path. In `map`, the joints may be
    off by at most that plus the robot's own drift; the odometry's drift stays within 2 % of the distance travelled.
    """
    out = converted(tmp_path_factory, "faulty")
    seq, truth = read_complete_sequence(out), read_complete_sequence(recording(tmp_path_factory, "faulty") / TRUTH_DIR)
    a = compare(seq, truth)
    assert a.frames > 50 and a.coverage > 0.5  # 6 s at 15 Hz, 5 % of the images dropped
    h = seq.human
    keep = ~h.interpolated & (h.t >= truth.human.t[0]) & (h.t <= truth.human.t[-1])
    t = h.t[keep]
    flat = truth.human.joints_map.reshape(truth.human.t.size, -1).astype(np.float64)
    truth_at = np.stack([np.interp(t, truth.human.t, flat[:, k]) for k in range(flat.shape[1])], -1).reshape(-1, 18, 3)
    err_mm = np.linalg.norm(_in_base(seq, t, h.joints_map[keep]) - _in_base(truth, t, truth_at), axis=-1) * 1e3
    assert np.nanmean(err_mm[:, :17]) <= 60.0 and a.root_relative_mpjpe_mm <= 60.0
    assert np.nanmean(err_mm[:, 17]) <= 30.0  # the root relative to the robot (3D; the path budget is 2D)
    path_m = np.linalg.norm(np.diff(truth.robot.T_map_base[:, :2, 3], axis=0), axis=1).sum()
    assert a.robot_position_max_mm <= 20.0 + 0.02 * path_m * 1e3 and a.robot_heading_max_deg <= 2.0
    assert a.mpjpe_mm <= 60.0 + a.robot_position_max_mm
    assert a.map_occupied_agreement >= 0.8  # local grids placed at the drifting odometry's poses


def test_the_clock_offset_and_drift_are_those_simulated(tmp_path_factory: pytest.TempPathFactory) -> None:
    """The report's rear clock against recording.json's faults: the rear stamps run ahead by offset + drift * t.

    Mapping rear stamps into the front clock subtracts that; over the whole recording the fitted map stays within
    0.5 ms of the simulated one (the offset alone is 40 ms, the drift adds 0.1 ms per second).
    """
    rec = recording(tmp_path_factory, "faulty")
    manifest = json.loads((rec / "recording.json").read_text())
    faults, duration_s = manifest["faults"], manifest["duration_s"]
    assert faults["clock_offset_ms"] != 0 and faults["clock_drift_ppm"] != 0  # the test needs both
    clock = json.loads((converted(tmp_path_factory, "faulty") / "sequence.json").read_text())["report"]["clock"]
    assert clock["rear_offset_ms"] == pytest.approx(-faults["clock_offset_ms"], abs=2.0)
    assert clock["rear_drift_ppm"] == pytest.approx(-faults["clock_drift_ppm"], abs=50.0)
    since_start_s = np.linspace(0.0, duration_s, 50)  # the fit's t0 is the first front stamp, the recording's start
    fitted_ms = clock["rear_offset_ms"] + clock["rear_drift_ppm"] * 1e-3 * since_start_s
    simulated_ms = -(faults["clock_offset_ms"] + faults["clock_drift_ppm"] * 1e-3 * since_start_s)
    assert np.abs(fitted_ms - simulated_ms).max() <= 0.5


@pytest.mark.parametrize("name", ["formats", "faulty"])
def test_keyframes_of_both_cameras(tmp_path_factory: pytest.TempPathFactory, name: str) -> None:
    """Front: rtabmap's keyframe images, >= 2 s apart; rear: the rear image nearest each, in the front clock."""
    out = converted(tmp_path_factory, name)
    rig = rig_of(name)
    seq = read_complete_sequence(out)
    front = sorted((k for k in seq.keyframes if k.camera is Camera.FRONT), key=lambda k: k.stamp_s)
    rear = sorted((k for k in seq.keyframes if k.camera is Camera.REAR), key=lambda k: k.stamp_s)
    with sqlite3.connect(recording(tmp_path_factory, name) / f"{SEQ}.db") as con:
        node_s = np.array([r[0] for r in con.execute("SELECT stamp FROM Node WHERE stamp > 0 ORDER BY stamp")])
        assert len(front) < len(node_s)  # thinned: rtabmap keeps about one node a second
    front_s = np.array([k.stamp_s for k in front])
    assert len(front) >= 2 and np.all(np.diff(front_s) >= KEYFRAME_GAP_S - 1e-6)
    assert np.abs(front_s[:, None] - node_s[None, :]).min(axis=1).max() < 1e-6  # at node stamps
    assert front_s[0] == pytest.approx(node_s[0], abs=1e-6)
    # The simulator exposes both cameras at the same instants (the rear's 30 Hz includes the front's 15 Hz). The
    # faulty rear clock runs 40 ms ahead: stamps left in the rear clock would miss by 40 - 33.3 ms at best.
    rear_s = np.array([k.stamp_s for k in rear])
    assert len(rear) == len(front)
    assert np.abs(rear_s - front_s).max() < 3e-3
    files = find_keyframes(out)
    for camera, spec in ((Camera.FRONT, rig.front), (Camera.REAR, rig.rear)):
        assert len(files[camera].paths) == len(front)
        for path in files[camera].paths:
            assert read_jpeg(path).shape == (spec.height, spec.width, 3)
    report = json.loads((out / "sequence.json").read_text())["report"]
    assert report["keyframes"] == {"rear": len(rear), "front": len(front)}
    manifest = json.loads((out / "sequence.json").read_text())["files"]
    assert {f"keyframes/{p.name}" for s in files.values() for p in s.paths} <= set(manifest)


def test_keyframe_jpeg_of_raw_and_compressed_colour() -> None:
    """A compressed image's JPEG is kept byte for byte; raw rgb8/bgr8 pixels are encoded (quality 90)."""
    f = MessageFactory(RosVersion.ROS1)
    rgb = np.zeros((24, 32, 3), np.uint8)
    rgb[:, :16] = (255, 0, 0)  # left half red
    for encoding, pixels in (("rgb8", rgb), ("bgr8", rgb[..., ::-1])):
        msg = f.image(f.header(0, "cam"), np.ascontiguousarray(pixels), encoding)
        jpeg = jpeg_of(msg, Message("/c", "sensor_msgs/msg/Image", 0, 0, 0, b"", 0))
        bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert bgr is not None and bgr.shape == (24, 32, 3)
        left, right = bgr[:, :12].reshape(-1, 3).mean(axis=0), bgr[:, 20:].reshape(-1, 3).mean(axis=0)
        assert np.allclose(left, (0, 0, 255), atol=10) and np.allclose(right, 0, atol=10)  # red stays on the left
    original = cv2.imencode(".jpg", rgb)[1].tobytes()
    msg = f.compressed_image(f.header(0, "cam"), "rgb8; jpeg compressed bgr8", original)
    assert jpeg_of(msg, Message("/c", "sensor_msgs/msg/CompressedImage", 0, 0, 0, b"", 0)) == original


def test_keyframe_selection_is_spaced_and_capped() -> None:
    stamps = np.cumsum(np.full(600, 0.9))  # keyframes every 0.9 s for 9 minutes
    picked = pick_keyframes(stamps, 2.0, 1000)
    assert picked[0] == 0 and np.all(np.diff(stamps[picked]) >= 2.0) and np.all(np.diff(stamps[picked]) < 2.0 + 0.9)
    capped = pick_keyframes(stamps, 2.0, 50)
    assert capped.size == 50 and set(capped.tolist()) <= set(picked.tolist())
    assert pick_keyframes(stamps, 2.0, 0).size == 0


def test_robustness_one_line_errors_and_nothing_left(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    rec = recording(tmp_path_factory, "formats")
    bags, db = find_recording(rec)
    rig = rig_of("formats")
    opts = ConvertOptions(rig=rig)

    def fails(match: str, inputs: list[Path] = bags, database: Path = db, options: ConvertOptions = opts) -> None:
        out = tmp_path / "out"
        with pytest.raises(ConvertError, match=match) as err:
            convert_recording(inputs, database, out, options)
        assert "\n" not in str(err.value)
        assert not out.exists() and not list(tmp_path.glob(".out*"))

    renamed = rig_to_dict(rig)
    renamed["keypoints"]["topic"] = "/people/keypoints"
    path = tmp_path / "other.yaml"
    path.write_text(yaml.safe_dump(renamed), encoding="utf-8")
    from realim.raw.rig import load_rig

    fails(
        r"no topic /people/keypoints \(2D keypoints, rig .*\); the recording has: /cam_front/",
        options=ConvertOptions(rig=load_rig(path)),
    )
    renamed["odometry"]["topic"] = "/cam_front/imu"
    path.write_text(yaml.safe_dump(renamed | {"keypoints": rig_to_dict(rig)["keypoints"]}), encoding="utf-8")
    fails(
        r"topic /cam_front/imu \(odometry\) has type sensor_msgs/msg/Imu; rig .* expects nav_msgs/msg/Odometry",
        options=ConvertOptions(rig=load_rig(path)),
    )
    newer = tmp_path / "newer.db"
    shutil.copy(db, newer)
    with sqlite3.connect(newer) as con:
        con.executescript("UPDATE Admin SET version = '0.24.0'; ALTER TABLE Node DROP COLUMN pose;")
    # a newer schema is read if it has what the converter needs (tests/raw/test_rtabmap_schemas.py), else refused
    fails(r"newer.db: table Node lacks column\(s\) pose, which realim needs", database=newer)
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bags[0].read_bytes()[: bags[0].stat().st_size // 2])
    fails(r"cut.bag: cannot be read .* truncated or damaged; pass --tolerant", inputs=[cut])
    fails(
        r"empty.bag: topic .* has no messages; the recording is empty", inputs=[empty_bag(tmp_path / "empty.bag", rig)]
    )


def test_existing_output_needs_force_and_force_replaces_whole(
    tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    rec = recording(tmp_path_factory, "formats")
    bags, db = find_recording(rec)
    out = tmp_path / SEQ
    out.mkdir()
    (out / "old.txt").write_text("keep me unless forced")
    with pytest.raises(OutputExistsError, match="exists already, not overwriting"):
        convert_recording(bags, db, out, ConvertOptions(rig=rig_of("formats")))
    assert (out / "old.txt").exists()
    convert_recording(bags, db, out, ConvertOptions(rig=rig_of("formats"), force=True))
    assert not (out / "old.txt").exists() and validate_path(out) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == [SEQ]


def test_depth_threads_do_not_change_a_byte(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    """Depth decoded serially (one worker) and by four workers finishing out of order: the same files."""
    rec = recording(tmp_path_factory, "formats")
    bags, db = find_recording(rec)
    outs = {n: tmp_path / f"threads{n}" / SEQ for n in (1, 4)}
    for n, out in outs.items():
        convert_recording(bags, db, out, ConvertOptions(rig=rig_of("formats"), threads=n))
    serial, threaded = digests(outs[1]), digests(outs[4])
    assert serial == threaded and "sequence.json" in serial
    report = json.loads((outs[4] / "sequence.json").read_text())["report"]
    assert report["track_coverage"] > 0.5  # depth windows were sampled, not skipped


def test_unindexed_bag_needs_the_tolerant_scan(tmp_path_factory: pytest.TempPathFactory, tmp_path: Path) -> None:
    rec = recording(tmp_path_factory, "faulty")
    bags, db = find_recording(rec)
    with pytest.raises(ConvertError, match=r"\.bag\.active: bag is not indexed .* pass --tolerant"):
        convert_recording(bags, db, tmp_path / "x", ConvertOptions(rig=rig_of("faulty")))
