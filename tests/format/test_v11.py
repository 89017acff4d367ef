"""Format v1.1: sequences without a robot or a cloud, environments shared per building, and making them."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from v11_data import without_parts

from realim.cli import cli
from realim.errors import FormatError
from realim.format import environment as env_module
from realim.format.dataset import dataset_writer, open_dataset
from realim.format.environment import ENVIRONMENTS, Environment
from realim.format.sequence import SequenceData, SequenceReader, read_sequence, write_sequence
from realim.format.share import share_environments
from realim.format.validate import validate_dataset, validate_path, validate_sequence
from realim.io import sha256_file


def test_a_sequence_without_robot_and_cloud_is_valid_v1_1(
    sim_dataset: Path, bare_dataset: Path, tmp_path: Path
) -> None:
    assert validate_dataset(bare_dataset) == []
    reader = SequenceReader(bare_dataset / "ha_f1_seq1")
    m = reader.manifest
    assert m["format_version"] == 1.1 and m["absent"] == ["robot", "cloud"] and m["rates_hz"]["robot"] == 0.0
    assert set(m["files"]) == {"human.npz", "map.yaml", "map.pgm"}
    assert (
        not (bare_dataset / "ha_f1_seq1" / "robot.npz").exists()
        and not (bare_dataset / "ha_f1_seq1" / "cloud.ply").exists()
    )
    assert not reader.has_robot and not reader.has_cloud
    with pytest.raises(FormatError, match="has no robot track"):
        _ = reader.robot
    with pytest.raises(FormatError, match="has no point cloud, a map only"):
        _ = reader.cloud
    back, original = read_sequence(bare_dataset / "ha_f1_seq1"), read_sequence(sim_dataset / "ha_f1_seq1")
    assert back.robot is None and back.cloud is None and back.absent
    np.testing.assert_array_equal(back.human.joints_map, original.human.joints_map)
    np.testing.assert_array_equal(back.grid.data, original.grid.data)
    # written on its own, outside a dataset, with a robot but no cloud
    alone = write_sequence(SequenceData(original.meta, original.human, original.robot, original.grid, None),
                           tmp_path / "alone")  # fmt: skip
    assert validate_sequence(alone) == [] and SequenceReader(alone).manifest["absent"] == ["cloud"]


def test_v1_sequences_stay_v1(sim_dataset: Path) -> None:
    manifest = json.loads((sim_dataset / "ha_f1_seq1" / "sequence.json").read_text())
    assert manifest["format_version"] == 1 and "absent" not in manifest and "environment" not in manifest
    assert json.loads((sim_dataset / "dataset.json").read_text())["format_version"] == 1
    assert validate_dataset(sim_dataset) == []


def edit(folder: Path, change: object) -> None:
    path = folder / "sequence.json"
    manifest = json.loads(path.read_text())
    change(manifest)  # type: ignore[operator]
    path.write_text(json.dumps(manifest))


@pytest.mark.parametrize(
    ("name", "change", "expected"),
    [
        ("absent in v1", lambda m: m.update(format_version=1), "absent: needs format_version 1.1"),
        ("file unlisted", lambda m: m.update(absent=["cloud"]), "files.robot.npz: is not listed"),
        ("absent listed", lambda m: m["files"].update({"robot.npz": {}}), "files.robot.npz: is listed"),
        ("unknown part", lambda m: m.update(absent=["human"]), "absent[0]: 'human' is not one of"),
    ],
)  # fmt: skip
def test_what_a_manifest_says_it_holds_is_checked(bare_dataset: Path, tmp_path: Path, name: str, change: object,
                                                  expected: str) -> None:  # fmt: skip
    folder = shutil.copytree(bare_dataset / "ha_f1_seq1", tmp_path / "s")
    edit(folder, change)
    lines = [str(p) for p in validate_sequence(folder)]
    assert any(expected in line for line in lines), f"{name}: {expected!r} not in {lines}"


def test_share_environments_stores_each_building_once(sim_dataset: Path, shared_dataset: Path) -> None:
    assert validate_dataset(shared_dataset) == []
    ds, original = open_dataset(shared_dataset), open_dataset(sim_dataset)
    assert ds.manifest["format_version"] == 1.1 and ds.environment_ids == ["ha", "hb"]
    for seq_id in ds.sequence_ids:
        folder = shared_dataset / seq_id
        assert not any((folder / n).exists() for n in ("map.yaml", "map.pgm", "cloud.ply"))
        reader, before = ds.sequence(seq_id), original.sequence(seq_id)
        assert reader.environment_id == before.meta.building
        np.testing.assert_array_equal(reader.cloud.points_map, before.cloud.points_map)
        np.testing.assert_array_equal(reader.grid.data, before.grid.data)
        for name in ("cloud.ply", "map.pgm"):  # the stored copy is byte for byte the sequence's former one
            assert sha256_file(shared_dataset / "environments" / reader.meta.building / name) == sha256_file(
                sim_dataset / seq_id / name
            )
    # sequences of a building share one reader, hence one read of each file
    assert ds.sequence("ha_f1_seq1").shared_environment is ds.sequence("ha_f1_seq2").shared_environment
    assert validate_path(shared_dataset / "environments" / "ha") == []


def test_share_environments_refuses_an_invalid_dataset_and_changes_nothing(sim_dataset: Path, tmp_path: Path) -> None:
    copy = shutil.copytree(sim_dataset, tmp_path / "d")
    pgm = copy / "ha_f1_seq2" / "map.pgm"
    pgm.write_bytes(pgm.read_bytes()[:-1] + b"\x00")
    before = sorted((p.relative_to(copy), p.stat().st_mtime_ns) for p in copy.rglob("*"))
    with pytest.raises(FormatError, match=r"problem\(s\), first .*map.pgm: sha256: checksum differs"):
        share_environments(copy)
    assert sorted((p.relative_to(copy), p.stat().st_mtime_ns) for p in copy.rglob("*")) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]  # no staging folder left behind


def test_share_environments_command(sim_dataset: Path, tmp_path: Path) -> None:
    result = CliRunner().invoke(cli, ["dataset", "share-environments", str(sim_dataset), "-o", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    assert "ha: shared by 2 sequence(s)" in result.output and "2 environment(s) made" in result.output
    assert validate_dataset(tmp_path / "o") == [] and validate_dataset(sim_dataset) == []
    again = CliRunner().invoke(cli, ["dataset", "share-environments", str(tmp_path / "o")])
    assert again.exit_code == 0 and "0 environment(s) made" in again.output
    exists = CliRunner().invoke(cli, ["dataset", "share-environments", str(sim_dataset), "-o", str(tmp_path / "o")])
    assert exists.exit_code == 2 and "exists already" in exists.output


def test_a_changed_environment_is_caught(shared_dataset: Path, tmp_path: Path) -> None:
    copy = shutil.copytree(shared_dataset, tmp_path / "d")
    manifest_path = copy / "environments" / "ha" / "environment.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["source"]["note"] = "edited"
    manifest_path.write_text(json.dumps(manifest))
    lines = [str(p) for p in validate_dataset(copy)]
    assert any("environment.json: sha256: checksum differs from dataset.json" in line for line in lines), lines
    ENVIRONMENTS.clear()
    with pytest.raises(FormatError, match="environment changed after the sequence was written"):
        _ = open_dataset(copy).sequence("ha_f1_seq1").grid


def test_the_writer_shares_and_checks_environments(sim_dataset: Path, bare_dataset: Path, tmp_path: Path) -> None:
    out = without_parts(sim_dataset, tmp_path / "w", robot=False, cloud=True, share=True)
    assert validate_dataset(out) == [] and open_dataset(out).environment_ids == ["ha", "hb"]
    seq = read_sequence(bare_dataset / "ha_f1_seq1")
    with dataset_writer(tmp_path / "x", "x") as builder:
        builder.add_environment(Environment("hall", "ha", seq.grid, None))
        builder.add(SequenceData(seq.meta, seq.human, None, seq.grid, None, environment="hall"))
        other = read_sequence(bare_dataset / "hb_f2_seq1")
        with pytest.raises(ValueError, match="refers to environment 'hall' of building 'ha', but its map"):
            builder.add(SequenceData(other.meta, other.human, None, other.grid, None, environment="hall"))
        with pytest.raises(ValueError, match="which dataset 'x' does not hold"):
            builder.add(SequenceData(other.meta, other.human, None, other.grid, None, environment="nope"))
    assert validate_dataset(tmp_path / "x") == []
    assert env_module.EnvironmentReader(tmp_path / "x" / "environments" / "hall").has_cloud is False


def test_a_sequence_sharing_an_environment_is_read_inside_its_dataset_only(
    shared_dataset: Path, tmp_path: Path
) -> None:
    assert validate_path(shared_dataset / "ha_f1_seq1") == []  # finds environments/ above it
    lone = shutil.copytree(shared_dataset / "ha_f1_seq1", tmp_path / "lone")
    lines = [str(p) for p in validate_path(lone)]
    assert any("environment: names 'ha', but no folder above holds a dataset.json" in line for line in lines), lines
    with pytest.raises(FormatError, match=r"no folder above it holds a dataset\.json; open it inside its dataset"):
        _ = SequenceReader(lone).grid
