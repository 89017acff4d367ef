import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from realim.benchmark.inputs import MapVariant
from realim.benchmark.prediction import read_prediction
from realim.benchmark.protocol import load_protocol, protocol_from_json
from realim.benchmark.windows import split_index
from realim.cli import cli
from realim.errors import ModelError
from realim.format.dataset import open_dataset
from realim.io import sha256_file
from realim.models.checkpoint import load_checkpoint, parameter_count, reference_checkpoint
from realim.models.config import load_config
from realim.models.predictor import input_protocol, predict_checkpoint


def run(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def checkpoint(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A one-epoch PathNet+GRU compact checkpoint trained through the command line."""
    out = tmp_path_factory.mktemp("ckpt") / "pg.pt"
    result = run("train", "--model", "pathnet-gru", "--dataset", sim_dataset, "--epochs", "1", "--out", out, "--quiet")
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output and "1 epochs" in result.output and "val path" in result.output
    return out


def test_predict_then_score_round_trip(checkpoint: Path, sim_dataset: Path, tmp_path: Path) -> None:
    pred = tmp_path / "pg.npz"
    result = run("predict", "--checkpoint", checkpoint, "--dataset", sim_dataset, "-o", pred)
    assert result.exit_code == 0, result.output
    assert "PathNet+GRU compact forecasts" in result.output
    proto = load_protocol("realim-v1")
    ids = split_index(open_dataset(sim_dataset), "default", "test", proto).window_ids()
    p = read_prediction(pred, protocol=proto, expected_ids=ids, split="default", set_name="test")
    assert p.joints.shape == (ids.size, 15, 18, 3) and np.isfinite(p.joints).all()
    meta = p.metadata
    assert meta["method"] == "PathNet+GRU compact" and meta["inputs"]["map"] is True and meta["oracle"] is False
    assert meta["parameters"] == parameter_count(load_checkpoint(checkpoint)) > 500_000
    assert sha256_file(checkpoint) in meta["description"]
    score = run("score", pred, "--dataset", sim_dataset, "--json", tmp_path / "s.json")
    assert score.exit_code == 0, score.output
    stored = json.loads((tmp_path / "s.json").read_text())
    assert stored["method"] == "PathNet+GRU compact" and stored["windows"] == ids.size
    assert all(v is not None and v > 0 for v in stored["pose_mm"].values())
    # forecasts sit near the person: the first future root within a couple of metres of the last observed one
    hist = split_index(open_dataset(sim_dataset), "default", "test", proto).joints()[0][:, 14, 17]
    assert np.median(np.linalg.norm(p.joints[:, 0, 17, :2] - hist[:, :2], axis=-1)) < 2.0


def test_map_override_and_another_protocol_with_the_same_windows(checkpoint: Path, sim_dataset: Path) -> None:
    ds = open_dataset(sim_dataset)
    v1 = load_protocol("realim-v1")
    unknown = predict_checkpoint(checkpoint, ds, "default", "test", v1, map_variant=MapVariant.UNKNOWN)
    assert unknown.metadata["method"] == "PathNet+GRU compact map-unknown"
    assert unknown.metadata["inputs"]["map"] is False
    paper = load_protocol("paper")  # same grid and lengths: the model reads its inputs the realim-v1 way
    assert input_protocol(paper, load_checkpoint(checkpoint)).heading == v1.heading
    pred = predict_checkpoint(checkpoint, ds, "default", "test", paper)
    assert pred.metadata["protocol"] == "paper" and pred.joints.shape[1] == 15


def test_a_protocol_with_other_windows_is_refused(checkpoint: Path, sim_dataset: Path) -> None:
    doc = json.loads((Path(__file__).parents[2] / "realim/benchmark/protocols/realim-v1.json").read_text())
    doc.update(name="ped", rate_hz=2.5, history=8, future=12)
    doc["horizons"] = [{"label": "1.0s", "seconds": 1.2}]
    doc["means"] = [{"label": "mean", "up_to_seconds": 4.8}]
    with pytest.raises(ModelError, match=r"rate_hz, history, future differ from 'ped' \(rate_hz 5.0 vs 2.5, history"):
        predict_checkpoint(checkpoint, open_dataset(sim_dataset), "default", "test", protocol_from_json(doc))


def test_predict_options_are_checked_in_one_line(checkpoint: Path, sim_dataset: Path, tmp_path: Path) -> None:
    both = run("predict", "--method", "cv", "--checkpoint", checkpoint, "--dataset", sim_dataset, "-o", tmp_path / "x")
    assert both.exit_code == 2 and "exactly one of --method and --checkpoint" in both.output
    neither = run("predict", "--dataset", sim_dataset, "-o", tmp_path / "x.npz")
    assert neither.exit_code == 2 and "exactly one of" in neither.output
    stray = run("predict", "--method", "cv", "--map", "unknown", "--dataset", sim_dataset, "-o", tmp_path / "y.npz")
    assert stray.exit_code == 2 and "--map goes with --checkpoint" in stray.output
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"junk")
    bad = run("predict", "--checkpoint", junk, "--dataset", sim_dataset, "-o", tmp_path / "z.npz")
    assert bad.exit_code == 2 and "not a realim checkpoint" in bad.stderr and bad.stderr.count("\n") == 1
    assert not any(tmp_path.glob("*.npz")) and junk.read_bytes() == b"junk"
    taken = tmp_path / "taken.npz"
    taken.write_bytes(b"mine")
    clash = run("predict", "--checkpoint", checkpoint, "--dataset", sim_dataset, "-o", taken)
    assert clash.exit_code == 2 and "exists already" in clash.stderr and taken.read_bytes() == b"mine"


def test_train_command_refuses_an_existing_output(checkpoint: Path, sim_dataset: Path) -> None:
    before = sha256_file(checkpoint)
    again = run("train", "--model", "pathnet-gru", "--dataset", sim_dataset, "--epochs", "1", "--out", checkpoint)
    assert again.exit_code == 2 and "exists already" in again.stderr
    assert sha256_file(checkpoint) == before
    config = run("train", "--model", "tr", "--config", "nope", "--dataset", sim_dataset, "--out", checkpoint)
    assert config.exit_code == 2 and "no model config 'nope'" in config.stderr


def test_shipped_reference_weights_are_the_compact_wide_config_and_predict(sim_dataset: Path) -> None:
    path = reference_checkpoint()
    assert path.is_file() and path.stat().st_size < 5 * 2**20
    ckpt = load_checkpoint(path)
    assert ckpt.kind.value == "pathnet-gru" and ckpt.complete and ckpt.training is None
    assert ckpt.config == load_config("compact-wide")  # the shipped config trains the shipped weights
    assert ckpt.protocol["sha256"] == load_protocol("realim-v1").sha256
    # twelve buildings, the default split's test sequences held out (runs/results/split-wide-default.json)
    assert (ckpt.data["name"], ckpt.data["split"]) == ("sim-im", "wide-default")
    pred = predict_checkpoint(path, open_dataset(sim_dataset), "default", "test", load_protocol("realim-v1"))
    assert np.isfinite(pred.joints).all() and pred.metadata["parameters"] == 773_907
