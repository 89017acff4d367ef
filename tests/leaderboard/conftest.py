"""Fixtures of the server tests: the live site (live_site.py), made once per test session."""

from collections.abc import Iterator
from pathlib import Path

import pytest
from live_site import Live, start_live


@pytest.fixture(scope="session")
def live(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    """The live site (made once per test session; tests use their own teams where they spend quota)."""
    yield from start_live(sim_dataset, tmp_path_factory.mktemp("lb"))
