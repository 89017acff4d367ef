"""`convert_recording` on simulated raw recordings: valid output, report, every container, faults, robustness."""

import hashlib
import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
import yaml
from raw_recordings import SEQ, converted, empty_bag, recording, rig_of
from realim.converters.convert import ConvertOptions, convert_recording, find_recording
from realim.converters.rig import rig_to_dict

from realim.errors import ConvertError, OutputExistsError
from realim.sequence import PoseSource, read_sequence
from realim.validate import validate_path


def digests(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_output_is_a_valid_sequence_with_its_report(tmp_path_factory: pytest.TempPathFactory) -> None:
    out = converted(tmp_path_factory, "formats")
    assert validate_path(out) == []
    seq = read_sequence(out)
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


@pytest.mark.parametrize("container", ["ros2-sqlite3", "ros2-mcap", "mcap"])
def test_every_container_converts_to_the_same_sequence(
    tmp_path_factory: pytest.TempPathFactory, container: str
) -> None:
    ref = read_sequence(converted(tmp_path_factory, "formats"))
    other = read_sequence(converted(tmp_path_factory, "formats", container))
    assert np.array_equal(other.human.t, ref.human.t)
    assert np.allclose(other.human.joints_map, ref.human.joints_map, equal_nan=True, atol=1e-4)
    assert np.allclose(other.robot.T_map_base, ref.robot.T_map_base, atol=1e-6)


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
    assert "no optimised poses" in text and "rasterised from the cloud" in text and "tolerant scan read" in text
    seq = read_sequence(out)
    assert (seq.robot.source == PoseSource.ODOMETRY).all()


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
    from realim.converters.rig import load_rig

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
        con.execute("UPDATE Admin SET version = '0.23.8'")
    fails(r"newer.db: rtabmap database schema 0.23.8 is newer than realim reads", database=newer)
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


def test_unindexed_bag_needs_the_tolerant_scan(tmp_path_factory: pytest.TempPathFactory, tmp_path: Path) -> None:
    rec = recording(tmp_path_factory, "faulty")
    bags, db = find_recording(rec)
    with pytest.raises(ConvertError, match=r"\.bag\.active: bag is not indexed .* pass --tolerant"):
        convert_recording(bags, db, tmp_path / "x", ConvertOptions(rig=rig_of("faulty")))
