"""Raw recordings for the converter tests (made once per session by tests/raw_recordings.py)."""

from pathlib import Path

import pytest
from raw_recordings import recording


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
