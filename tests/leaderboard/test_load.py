"""The load's correctness, small: teams uploading all their files at once while clients read the board, against
a real web process with 1 and 2 workers, on SQLite and PostgreSQL (benchmarks/bench_server_load.py runs the same
checks on the full load and prints its figures)."""

from pathlib import Path

import pytest

from benchmarks.bench_server_load import check, drive, make_site, variants
from realim.leaderboard.config import Limits
from realim.leaderboard.server import spawn

TEAMS, FILES, READERS = 5, 4, 10
LIMITS = Limits(per_day=2, total=5, in_flight=100)  # of 4 files, exactly 2 accepted per team


@pytest.mark.parametrize("workers", [2])  # two workers race for the jobs; benchmarks/bench_server_load.py runs 1 and 2
def test_under_load_quotas_are_exact_each_accepted_file_is_scored_once_and_nothing_fails(
    sim_dataset: Path, database_url: str, tmp_path: Path, workers: int
) -> None:
    database = None if database_url.startswith("sqlite") else database_url
    # the forecasts only: the follow-ahead task would make each score (not the load) slow
    site, tokens = make_site(tmp_path / "site", sim_dataset, TEAMS, database=database, limits=LIMITS, followahead=False)
    files = variants(sim_dataset, tmp_path / "files", TEAMS * FILES)
    served = spawn(site.root, workers=workers, poll_s=0.05)
    try:
        run = drive(served.url, tokens, files, per_team=FILES, readers=READERS, think_s=0.05, timeout_s=300)
    finally:
        served.stop()
    db = site.database()
    try:
        assert check(run, db, LIMITS, FILES) == []
    finally:
        db.dispose()
    assert sum(u.status == 202 for u in run.uploads) == TEAMS * LIMITS.per_day
    assert sum(u.status == 429 for u in run.uploads) == TEAMS * (FILES - LIMITS.per_day)
    assert sum(run.board_statuses.values()) >= READERS and set(run.board_statuses) == {200}
