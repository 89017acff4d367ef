"""Shared fixtures: small Sim-IM datasets made by the project's own simulator."""

from collections.abc import Iterator
from pathlib import Path

import pytest
from raw_recordings import recording
from shared_data import require_shared
from v11_data import shared_copy, without_parts

from realim.sim.synth import SynthConfig, synth_canonical

SMALL = SynthConfig(buildings=2, sequences_per_building=2, minutes=0.5, seed=3, actors=2)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "shared_data(*paths): needs real test data from ../shared/data")


def pytest_runtest_setup(item: pytest.Item) -> None:
    for mark in item.iter_markers("shared_data"):
        require_shared(*mark.args)


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Keep the window cache of the test run out of the user's home."""
    mp = pytest.MonkeyPatch()
    mp.setenv("REALIM_CACHE", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


@pytest.fixture(scope="session")
def sim_config() -> SynthConfig:
    """The configuration `sim_dataset` was made with."""
    return SMALL


@pytest.fixture(scope="session")
def sim_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-building, 4-sequence, 30 s-per-sequence simulated dataset (read-only: copy before breaking it)."""
    out = tmp_path_factory.mktemp("sim") / "sim-im"
    return synth_canonical(out, SMALL, progress=False)


@pytest.fixture(scope="session")
def bare_dataset(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`sim_dataset` without robot tracks and clouds (format v1.1: a path-only, floor-plan-only import)."""
    return without_parts(sim_dataset, tmp_path_factory.mktemp("bare") / "bare", robot=False, cloud=False)


@pytest.fixture(scope="session")
def shared_dataset(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`sim_dataset` after `realim dataset share-environments` (format v1.1; read-only: copy before breaking it)."""
    return shared_copy(sim_dataset, tmp_path_factory.mktemp("shared") / "sim-im")


# Raw recordings for the raw-format and converter tests (made once per session by tests/raw_recordings.py)
@pytest.fixture(scope="session")
def formats_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 s in every container (ROS1, rosbag2 sqlite3 and MCAP, plain MCAP), default detector noise."""
    return recording(tmp_path_factory, "formats")


@pytest.fixture(scope="session")
def faulty_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 s with every fault: drops, clock offset/drift, LZ4 split bags, .bag.active, RVL, unclean shutdown."""
    return recording(tmp_path_factory, "faulty")


@pytest.fixture(scope="session")
def bz2_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 s in a BZ2-compressed ROS1 bag."""
    return recording(tmp_path_factory, "bz2")
