import json
import re
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from realim.cli import cli
from realim.cli.synth_command import COMPRESSIONS, FORMATS, synth
from realim.format.validate import validate_path


def test_synth_writes_a_valid_dataset_and_never_overwrites(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    args = ["synth", "canonical", str(out), "--buildings", "1", "--sequences", "1", "--minutes", "0.2", "--quiet"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert validate_path(out) == []
    before = (out / "dataset.json").read_bytes()
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 2 and "exists already, not overwriting" in again.stderr
    assert (out / "dataset.json").read_bytes() == before


def test_synth_bad_options_exit_2_without_output(tmp_path: Path) -> None:
    result = CliRunner().invoke(cli, ["synth", "canonical", str(tmp_path / "x"), "--minutes", "0", "--quiet"])
    assert result.exit_code == 2 and "outside 0.1..120" in result.stderr
    result = CliRunner().invoke(cli, ["synth", "raw", str(tmp_path / "x"), "--formats", "ros9", "--quiet"])
    assert result.exit_code == 2 and "'ros9' is not a valid BagFormat" in result.stderr
    result = CliRunner().invoke(cli, ["synth", "raw", str(tmp_path / "x"), "--rig", "nope", "--quiet"])
    assert result.exit_code == 2 and "no rig profile 'nope'" in result.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["synth", "--canonical", "x"], "No such option '--canonical'"),  # the flags of the old single command
        (["synth", "canonical", "x", "--drop-rate", "0.1"], "No such option '--drop-rate'"),  # raw's, not canonical's
        (["synth", "raw", "x", "--motion", "."], "No such option '--motion'"),
        (["synth", "canonical"], "Missing argument 'OUT'"),
    ],
)
def test_each_subcommand_takes_only_its_options(args: list[str], message: str, tmp_path: Path) -> None:
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2 and message in result.stderr


def test_subcommands_have_help_with_an_example_and_the_simulators_names() -> None:
    from realim.sim.rosout import BagFormat, Compression

    for name, command in synth.commands.items():
        assert command.help and f"realim synth {name} " in command.help.partition("Example")[2], name
    assert tuple(f.value for f in BagFormat) == FORMATS and tuple(c.value for c in Compression) == COMPRESSIONS


def test_synth_raw_writes_a_recording_with_the_rig_and_faults_asked_for(tmp_path: Path) -> None:
    from raw_recordings import SEQ, rig_of

    from realim.format.sequence import read_sequence
    from realim.raw.rig import rig_to_dict

    rig = rig_of("formats")
    rig_file = tmp_path / "rig.yaml"
    rig_file.write_text(yaml.safe_dump(rig_to_dict(rig)), encoding="utf-8")
    out = tmp_path / "raw"
    args = ["synth", "raw", str(out), "--minutes", "0.1", "--rig", str(rig_file), "--formats", "mcap"]
    result = CliRunner().invoke(cli, [*args, "--unclean-shutdown", "--quiet"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (out / SEQ).iterdir()) == [f"{SEQ}.db", f"{SEQ}.mcap", "recording.json", "truth"]
    manifest = json.loads((out / SEQ / "recording.json").read_text())
    assert manifest["rig"] == rig.name and not manifest["rtabmap"]["clean_shutdown"]
    assert validate_path(out / SEQ / "truth") == []
    assert read_sequence(out / SEQ / "truth").meta.cameras == {"rear": rig.rear.mounted, "front": rig.front.mounted}


def test_demo_runs_and_reuses_its_dataset(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from raw_recordings import small_rig

    from realim import demo
    from realim.sim.recording import RawConfig
    from realim.sim.synth import SynthConfig

    tiny = demo.DemoConfig(
        dataset=SynthConfig(buildings=2, sequences_per_building=1, minutes=0.2),
        raw=SynthConfig(buildings=1, sequences_per_building=1, minutes=0.1),
        recorder=RawConfig(rig=small_rig()),
    )
    monkeypatch.setattr(demo, "DEMO_CONFIG", tiny)
    first = CliRunner().invoke(cli, ["demo", "--out", str(tmp_path)])
    assert first.exit_code == 0, first.output
    assert "valid: schemas, checksums and arrays" in first.output and "2 sequences, 2 buildings" in first.output
    # the two baselines and the shipped reference model, each scored
    # ... and a fourth time by the benchmark server, for the file a participant submitted over HTTP
    assert first.output.count("path (mm)") == 4 and (tmp_path / "pathnet-gru-score.json").is_file()
    assert re.search(r"rank \d+ on the public board of phase test", first.output)
    assert f"realim leaderboard serve {tmp_path / 'site'} --port 8000" in first.output
    assert "PathNet+GRU" in (tmp_path / "pathnet-gru-score.json").read_text()
    assert "ha_f1_seq1: joints MPJPE" in first.output
    assert validate_path(tmp_path / "raw-check" / "converted" / "ha_f1_seq1") == []
    files = " ".join(f"-p {tmp_path / m}.npz" for m in ("cv", "kalman", "pathnet-gru"))
    assert f"realim view {tmp_path / 'sim-im'} {files}" in first.output
    second = CliRunner().invoke(cli, ["demo", "--out", str(tmp_path)])
    assert second.exit_code == 0 and "reusing the simulated dataset" in second.output
    (tmp_path / "sim-im" / "ha_f1_seq1" / "human.npz").write_bytes(b"")
    third = CliRunner().invoke(cli, ["demo", "--out", str(tmp_path)])
    assert third.exit_code == 2 and "exists but is not a valid dataset" in third.stderr


def test_a_secret_seed_makes_truth_nobody_can_regenerate(tmp_path: Path) -> None:
    from realim.benchmark.hidden import MIN_SECRET_SEED, regenerable_truth
    from realim.format.dataset import open_dataset

    small = ["--buildings", "1", "--sequences", "1", "--minutes", "0.2", "--quiet"]
    seeds = []
    for name in ("a", "b"):
        result = CliRunner().invoke(cli, ["synth", "canonical", str(tmp_path / name), *small, "--secret-seed"])
        assert result.exit_code == 0, result.output
        assert "secret seed" in result.output
        ds = open_dataset(tmp_path / name)
        assert regenerable_truth(ds) is None and validate_path(tmp_path / name) == []
        seeds.append(ds.manifest["source"]["seed"])
    assert seeds[0] != seeds[1] and min(seeds) >= MIN_SECRET_SEED
    public = CliRunner().invoke(cli, ["synth", "canonical", str(tmp_path / "public"), *small])
    assert public.exit_code == 0
    reason = regenerable_truth(open_dataset(tmp_path / "public"))
    assert reason is not None and "--secret-seed" in reason
