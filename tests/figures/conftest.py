"""Fixtures of the figure tests: a hand-made dataset whose window geometry is known exactly, its prediction files,
baseline forecasts and score records of `sim_dataset`."""

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from figures.figure_cases import SIDEWAYS, sideways_prediction, straight_sequence

from realim.benchmark.prediction import write_prediction
from realim.cli import cli
from realim.format.dataset import Split, dataset_writer


@pytest.fixture(scope="session")
def line_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A dataset of the one straight walk, its only sequence in the default split's test set."""
    out = tmp_path_factory.mktemp("line") / "line"
    with dataset_writer(out, "line-walk") as builder:
        builder.add(straight_sequence())
        builder.add_split(Split("default", {"train": (), "val": (), "test": ("line_f1_seq1",)}))
    return out


@pytest.fixture(scope="session")
def line_predictions(line_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The 'left' and 'right' forecasts of the straight walk's windows."""
    folder = tmp_path_factory.mktemp("line-predictions")
    out = {}
    for method, mps in SIDEWAYS.items():
        out[method] = folder / f"{method}.npz"
        write_prediction(out[method], sideways_prediction(line_dataset, mps, method))
    return out


@pytest.fixture(scope="session")
def sim_predictions(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Constant-velocity and zero-velocity forecasts of `sim_dataset`'s default test set, by `realim predict`."""
    folder = tmp_path_factory.mktemp("sim-predictions")
    out = {}
    for method in ("cv", "zero"):
        out[method] = folder / f"{method}.npz"
        done = CliRunner().invoke(cli, ["predict", "--method", method, "--dataset", str(sim_dataset), "-o",
                                        str(out[method])])  # fmt: skip
        assert done.exit_code == 0, done.output
    return out


@pytest.fixture(scope="session")
def score_records(sim_dataset: Path, sim_predictions: dict[str, Path]) -> dict[str, Path]:
    """`realim score --json` records of the baselines' forecasts."""
    out = {}
    for method, path in sim_predictions.items():
        out[method] = path.with_suffix(".json")
        done = CliRunner().invoke(cli, ["score", str(path), "--dataset", str(sim_dataset), "--json", str(out[method])])
        assert done.exit_code == 0, done.output
        assert json.loads(out[method].read_text())["method"] == method
    return out
