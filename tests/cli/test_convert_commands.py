from pathlib import Path

import yaml
from click.testing import CliRunner
from raw_recordings import SEQ, recording, rig_of
from realim.converters.rig import rig_to_dict

from realim.cli import cli
from realim.validate import validate_path


def test_convert_files_and_folders(tmp_path: Path, tmp_path_factory) -> None:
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
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 2 and "exists already, not overwriting" in again.stderr
    folder_out = tmp_path / "many"
    result = CliRunner().invoke(cli, ["convert", str(rec), "-o", str(folder_out), "--rig", str(rig), "--quiet"])
    assert result.exit_code == 0, result.output
    assert validate_path(folder_out / SEQ) == []


def test_convert_usage_errors(tmp_path: Path, tmp_path_factory) -> None:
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


def test_synth_raw_needs_exactly_one_output(tmp_path: Path) -> None:
    result = CliRunner().invoke(cli, ["synth", "--quiet"])
    assert result.exit_code == 2 and "exactly one of --canonical OUT and --raw OUT" in result.stderr
    result = CliRunner().invoke(cli, ["synth", "--canonical", str(tmp_path / "a"), "--raw", str(tmp_path / "b")])
    assert result.exit_code == 2 and not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    result = CliRunner().invoke(cli, ["synth", "--raw", str(tmp_path / "b"), "--formats", "ros9", "--quiet"])
    assert (
        result.exit_code == 2 and "'ros9' is not a valid BagFormat" in result.stderr and not (tmp_path / "b").exists()
    )


def test_synth_raw_writes_a_recording(tmp_path: Path) -> None:
    rig = tmp_path / "rig.yaml"
    rig.write_text(yaml.safe_dump(rig_to_dict(rig_of("formats"))), encoding="utf-8")
    out = tmp_path / "raw"
    result = CliRunner().invoke(
        cli,
        [
            "synth",
            "--raw",
            str(out),
            "--minutes",
            "0.1",
            "--rig",
            str(rig),
            "--formats",
            "mcap",
            "--unclean-shutdown",
            "--quiet",
        ],
    )
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (out / SEQ).iterdir())
    assert names == [f"{SEQ}.db", f"{SEQ}.mcap", "recording.json", "truth"]
    assert validate_path(out / SEQ / "truth") == []
