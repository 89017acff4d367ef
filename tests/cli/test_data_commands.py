import json
import shutil
from pathlib import Path

from click.testing import CliRunner

from realim.cli import cli


def test_validate_ok(sim_dataset: Path) -> None:
    result = CliRunner().invoke(cli, ["validate", str(sim_dataset)])
    assert result.exit_code == 0 and result.output.strip() == f"{sim_dataset}: valid"


def test_validate_broken_prints_one_line_per_problem_and_exits_2(sim_dataset: Path, tmp_path: Path) -> None:
    ds = Path(shutil.copytree(sim_dataset, tmp_path / "ds"))
    (ds / "ha_f1_seq1" / "cloud.ply").write_bytes(b"junk")
    (ds / "hb_f2_seq1" / "map.pgm").unlink()
    result = CliRunner().invoke(cli, ["validate", str(ds)])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert lines[-1] == f"{ds}: {len(lines) - 1} problem(s)"
    assert any("ha_f1_seq1/cloud.ply: bytes:" in line for line in lines)
    assert any("ha_f1_seq1/cloud.ply: file: not a PLY file" in line for line in lines)
    assert any("hb_f2_seq1/map.pgm: file: is missing" in line for line in lines)
    assert "Traceback" not in result.output


def test_validate_missing_path_is_a_usage_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(cli, ["validate", str(tmp_path / "nope")])
    assert result.exit_code == 2 and "does not exist" in result.stderr


def test_info_json_matches_the_table(sim_dataset: Path) -> None:
    as_json = json.loads(CliRunner().invoke(cli, ["info", str(sim_dataset), "--json"]).output)
    table = CliRunner().invoke(cli, ["info", str(sim_dataset)]).output
    assert [row["id"] for row in as_json] == ["ha_f1_seq1", "ha_f1_seq2", "hb_f2_seq1", "hb_f2_seq2"]
    assert "4 sequences, 2 buildings, 2 actors" in table
    assert f"{as_json[0]['distance_walked_m']:.1f}" in table


def test_info_on_a_broken_sequence_is_one_line(sim_dataset: Path, tmp_path: Path) -> None:
    seq = Path(shutil.copytree(sim_dataset / "ha_f1_seq1", tmp_path / "s"))
    (seq / "robot.npz").write_bytes(b"PK\x03\x04 truncated")
    result = CliRunner().invoke(cli, ["info", str(seq)])
    assert result.exit_code == 2
    assert result.stderr.strip().count("\n") == 0 and "robot.npz: not a readable npz" in result.stderr
