"""Fixtures of the viewer tests: baseline prediction files for `sim_dataset`, its test sequence, a second, different
dataset, and free ports."""

import socket
from collections.abc import Callable
from pathlib import Path

import pytest

from realim.benchmark.prediction import write_prediction
from realim.benchmark.protocol import load_protocol
from realim.format.dataset import open_dataset
from realim.models.baselines import predict_baseline
from realim.sim.synth import SynthConfig, synth_canonical


@pytest.fixture(scope="session")
def baseline_files(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Constant-velocity and zero-velocity forecasts of `sim_dataset`'s default test set."""
    folder = tmp_path_factory.mktemp("predictions")
    ds, protocol = open_dataset(sim_dataset), load_protocol("realim-v1")
    out = {}
    for method in ("cv", "zero"):
        out[method] = folder / f"{method}.npz"
        write_prediction(out[method], predict_baseline(method, ds, "default", "test", protocol))
    return out


@pytest.fixture(scope="session")
def other_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A smaller simulated dataset (one building, shorter sequences): its windows differ from `sim_dataset`'s."""
    config = SynthConfig(buildings=1, sequences_per_building=2, minutes=0.3, seed=7, actors=1)
    return synth_canonical(tmp_path_factory.mktemp("other") / "sim-other", config, progress=False)


@pytest.fixture(scope="module")
def test_sequence(sim_dataset: Path) -> str:
    """The sequence of the default split's test set (the one the prediction files forecast)."""
    return open_dataset(sim_dataset).split("default").sets["test"][0]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def free_port() -> Callable[[], int]:
    """A function that returns a port nothing listens on now (the OS picks it)."""
    return _free_port
