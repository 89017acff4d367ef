"""Shared fixtures: small Sim-IM datasets made by the project's own simulator."""

from pathlib import Path

import pytest

from realim.sim.synth import SynthConfig, synth_canonical

SMALL = SynthConfig(buildings=2, sequences_per_building=2, minutes=0.5, seed=3, actors=2)


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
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
