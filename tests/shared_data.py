"""Where the real third-party test data lives (never shipped): ../shared/data beside the repository.

$REALIM_SHARED_DATA, when set, is the only place looked at. A test that needs the data is marked
`@pytest.mark.shared_data(PATH, ...)` (or calls `require_shared(PATH)`): where the data is absent it is skipped on
a developer's machine, and FAILS under CI (`CI=true`), so a CI run without the data can never look green.
"""

import os
from pathlib import Path

import pytest

_CANDIDATES = (
    [Path(os.environ["REALIM_SHARED_DATA"])]
    if os.environ.get("REALIM_SHARED_DATA")
    else [Path(__file__).resolve().parents[2] / "shared" / "data", Path("/work/shared/data")]
)
SHARED_DATA = next((p for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0])
MOCAP = SHARED_DATA / "mocap-walk-bandai"
ROS1_BAGS = SHARED_DATA / "ros1-bags-real"


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in {"true", "1", "yes"}


def require_shared(*paths: Path) -> None:
    """Skip (developer machine) or fail (CI) the calling test unless every path exists."""
    missing = [str(p) for p in paths if not p.exists()]
    if not missing:
        return
    msg = f"shared test data missing: {', '.join(missing)} (../shared/data or $REALIM_SHARED_DATA)"
    if in_ci():
        pytest.fail(msg + "; CI must run with it", pytrace=False)
    pytest.skip(msg)
