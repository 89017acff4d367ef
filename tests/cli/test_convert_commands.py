import hashlib
import json
import re
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import pytest
import yaml
from click.testing import CliRunner
from raw_recordings import SEQ, empty_bag, recording, rig_of

from realim.cli import cli
from realim.format.validate import validate_path
from realim.raw.rig import rig_to_dict


def test_convert_files_and_folders(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    rec = recording(tmp_path_factory, "formats")
    rig = tmp_path / "rig.yaml"
    rig.write_text(yaml.safe_dump(rig_to_dict(rig_of("formats"))), encoding="utf-8")
    bag = next(rec.glob("*.bag"))
    out = tmp_path / "kl_f2_seq3"
    args = [
        "convert",
        str(bag),
        "--rtabmap",
        str(rec / f"{SEQ}.db"),
        "-o",
        str(out),
        "--rig",
        str(rig),
        "--quiet",
        "--actor",
        "a07",
    ]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert validate_path(out) == []
    manifest = yaml.safe_load((out / "sequence.json").read_text())
    assert (manifest["id"], manifest["building"], manifest["actor"]) == ("kl_f2_seq3", "kl", "a07")
    assert manifest["report"]["keyframes"]["front"] > 0 and any((out / "keyframes").glob("*_rear.jpg"))
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 2 and "exists already, not overwriting" in again.stderr
    folder_out = tmp_path / "many"
    result = CliRunner().invoke(
        cli, ["convert", str(rec), "-o", str(folder_out), "--rig", str(rig), "--keyframes", "0", "--quiet"]
    )
    assert result.exit_code == 0, result.output
    assert validate_path(folder_out / SEQ) == [] and not (folder_out / SEQ / "keyframes").exists()


def test_convert_usage_errors(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    rec = recording(tmp_path_factory, "formats")
    bag = next(rec.glob("*.bag"))
    runner = CliRunner()
    result = runner.invoke(cli, ["convert", str(bag), "-o", str(tmp_path / "x")])
    assert result.exit_code == 2 and "pass the recording's rtabmap database with --rtabmap" in result.stderr
    result = runner.invoke(cli, ["convert", str(rec), str(bag), "-o", str(tmp_path / "x")])
    assert result.exit_code == 2 and "not both" in result.stderr
    result = runner.invoke(cli, ["convert", str(tmp_path / "missing.bag"), "-o", str(tmp_path / "x")])
    assert result.exit_code == 2 and "does not exist" in result.stderr
    result = runner.invoke(
        cli,
        ["convert", str(bag), "--rtabmap", str(rec / f"{SEQ}.db"), "-o", str(tmp_path / "x"), "--detector", "yolov8"],
    )
    assert result.exit_code == 2 and "--detector-weights" in result.stderr
    assert not (tmp_path / "x").exists()


def _write_rig(path: Path, doc: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


def _digests(*paths: Path) -> dict[str, str]:
    files = [f for p in paths for f in (sorted(p.rglob("*")) if p.is_dir() else [p]) if f.is_file()]
    return {str(f): hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


def _case(name: str, tmp: Path, rec: Path) -> tuple[list[str], str]:
    """(arguments after `convert`, what the one stderr line must say) of one broken input, made under tmp."""
    rig = rig_of("formats")
    doc = rig_to_dict(rig)
    bag, db = next(rec.glob("*.bag")), rec / f"{SEQ}.db"
    if name == "truncated bag":
        whole = bag.read_bytes()
        bag = tmp / "cut.bag"
        bag.write_bytes(whole[: len(whole) // 2])
        match = r"cut\.bag: cannot be read .* may be truncated .* --tolerant"
    elif name == "unindexed bag":
        bag = Path(shutil.copy(bag, tmp / f"{bag.name}.active"))
        match = r"bag is not indexed .*rosbag reindex.* --tolerant"
    elif name == "missing topic":
        doc["keypoints"]["topic"] = "/people/keypoints"
        match = r"no topic /people/keypoints \(2D keypoints.*the recording has: /cam_"
    elif name == "wrong message type":
        doc["odometry"]["topic"] = rig.front.imu_topic
        match = r"has type sensor_msgs/msg/Imu; rig .* expects nav_msgs/msg/Odometry"
    elif name == "newer database lacking a needed column":
        db = Path(shutil.copy(db, tmp / "newer.db"))
        with sqlite3.connect(db) as con:
            con.executescript("UPDATE Admin SET version = '0.24.0'; ALTER TABLE Node DROP COLUMN pose;")
        con.close()
        match = r"newer\.db: table Node lacks column\(s\) pose, which realim needs"
    elif name == "empty recording":
        bag = empty_bag(tmp / "empty.bag", rig)
        match = r"empty\.bag: topic .* has no messages; the recording is empty"
    else:
        assert name == "not a database"
        db = tmp / "junk.db"
        db.write_bytes(b"not sqlite at all" * 64)
        match = r"junk\.db: not a readable SQLite database"
    return [str(bag), "--rtabmap", str(db), "--rig", str(_write_rig(tmp / "rig.yaml", doc))], match


@pytest.mark.parametrize(
    "name",
    [
        "truncated bag",
        "unindexed bag",
        "missing topic",
        "wrong message type",
        "newer database lacking a needed column",
        "empty recording",
        "not a database",
    ],
)
def test_broken_inputs_one_line_exit_2_nothing_written_inputs_untouched(
    name: str, tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    rec = recording(tmp_path_factory, "formats")
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    args, match = _case(name, inputs, rec)
    before = _digests(rec, inputs)
    out_parent = tmp_path / "out"
    out_parent.mkdir()
    result = CliRunner().invoke(cli, ["convert", *args, "-o", str(out_parent / SEQ)])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(match, lines[0]), result.stderr
    assert list(out_parent.iterdir()) == []  # nothing partial, no aside folder
    assert _digests(rec, inputs) == before


def test_failed_force_keeps_the_old_output(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    rec = recording(tmp_path_factory, "formats")
    out = tmp_path / "out" / SEQ
    out.mkdir(parents=True)
    (out / "old.txt").write_text("the earlier conversion")
    args, _ = _case("newer database lacking a needed column", tmp_path, rec)
    result = CliRunner().invoke(cli, ["convert", *args, "-o", str(out), "--force"])
    assert result.exit_code == 2 and "which realim needs" in result.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == [SEQ] and (out / "old.txt").read_text() == (
        "the earlier conversion"
    )


def test_a_corrupt_database_blob_skips_that_node_with_a_warning(
    tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    rec = recording(tmp_path_factory, "formats")
    rig_path = _write_rig(tmp_path / "rig.yaml", rig_to_dict(rig_of("formats")))
    db = tmp_path / "corrupt.db"
    shutil.copy(rec / f"{SEQ}.db", db)
    with sqlite3.connect(db) as con:
        (node,) = con.execute("SELECT MIN(id) FROM Data WHERE depth IS NOT NULL").fetchone()
        con.execute("UPDATE Data SET depth = X'89504E470D0A1A0A00000000' WHERE id = ?", (node,))
    con.close()
    before = _digests(db)
    out = tmp_path / SEQ
    bag = next(rec.glob("*.bag"))
    result = CliRunner().invoke(
        cli, ["convert", str(bag), "--rtabmap", str(db), "--rig", str(rig_path), "-o", str(out), "--quiet"]
    )
    assert result.exit_code == 0, result.output
    assert _digests(db) == before and validate_path(out) == []
    warnings = json.loads((out / "sequence.json").read_text())["report"]["warnings"]
    assert warnings.count(f"rtabmap node {node}: depth PNG does not decode; node skipped") == 1
    assert "front" in json.loads((out / "sequence.json").read_text())["cameras"]  # from the node's calibration
