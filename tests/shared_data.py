"""Where the real third-party test data lives (never shipped): ../shared/data beside the repository.

$REALIM_SHARED_DATA overrides; tests that need the data skip when it is absent.
"""

import os
from pathlib import Path

_CANDIDATES = [
    Path(os.environ["REALIM_SHARED_DATA"]) if os.environ.get("REALIM_SHARED_DATA") else None,
    Path(__file__).resolve().parents[2] / "shared" / "data",
    Path("/work/shared/data"),
]
SHARED_DATA = next((p for p in _CANDIDATES if p is not None and p.is_dir()), Path("/nonexistent/shared/data"))
MOCAP = SHARED_DATA / "mocap-walk-bandai"
ROS1_BAGS = SHARED_DATA / "ros1-bags-real"
