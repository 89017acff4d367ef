"""The job queue on real databases (SQLite in WAL mode, PostgreSQL): atomic claims, leases, the reaper, zombies,
cancels."""

import datetime as dt
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import func, select, text

from realim.leaderboard.db import Database, upgrade
from realim.leaderboard.models import Event, Kind, Phase, Result, State, Submission, Team, utcnow
from realim.leaderboard.queue import (
    LeaseLost,
    cancel,
    claim,
    finish_error,
    finish_failed,
    finish_scored,
    heartbeat,
    queue_status,
    reap,
    requeue_for_rescore,
)


@pytest.fixture
def db(database_url: str) -> Iterator[Database]:
    database = Database(database_url)
    upgrade(database)
    with database.session() as session:
        session.add(Phase(name="p", split="default", set_name="test", protocol="realim-v1", opens_at=utcnow(),
                          closes_at=None, public=True, hidden=True, private_share=0.5, per_day=5, total=10,
                          in_flight=2, count_failed=False, max_upload_mb=10))  # fmt: skip
        session.add(Team(name="t", hosted=False))
    yield database
    database.dispose()  # PostgreSQL: no connection outlives its test


def _queue(db: Database, n: int, kind: Kind = Kind.PARTICIPANT) -> list[int]:
    with db.session() as session:
        subs = [Submission(phase_id=1, team_id=1, kind=kind.value, sha256=f"{i:064x}", size_bytes=1, method=f"m{i}",
                           file_metadata={}, state=State.QUEUED.value, priority=0 if kind != Kind.PARTICIPANT else 1)
                for i in range(n)]  # fmt: skip
        session.add_all(subs)
        session.flush()
        return [s.id for s in subs]


def _result() -> Result:
    return Result(record={"r": 1}, public={"r": 1}, private=None, summary={}, protocol_sha256="x",
                  scorer_version="0", worker="")  # fmt: skip


def _state(db: Database, sid: int) -> Submission:
    with db.session() as session:
        return session.get_one(Submission, sid)


def test_an_sqlite_database_runs_in_wal_mode(tmp_path: Path) -> None:
    db = Database(f"sqlite:///{tmp_path / 'wal.db'}")
    with db.engine.connect() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
    db.dispose()


def test_concurrent_workers_claim_every_job_exactly_once(db: Database, tmp_path: Path) -> None:
    ids = _queue(db, 60)
    claimed: list[list[int]] = [[], [], []]

    def work(k: int) -> None:
        own = Database(db.url)  # a worker of its own: its own connections
        while (job := claim(own, f"w{k}", lease_s=30)) is not None:
            claimed[k].append(job.submission_id)
        own.dispose()

    threads = [threading.Thread(target=work, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    every = sorted(i for c in claimed for i in c)
    assert every == ids  # each once, none lost
    with db.session() as session:
        assert session.scalar(select(func.count()).where(Submission.state == "running")) == 60


def test_hosted_jobs_are_claimed_first(db: Database) -> None:
    late = _queue(db, 2)
    hosted = _queue(db, 1, Kind.BASELINE)
    order = [claim(db, "w", 30) for _ in range(3)]
    assert [j.submission_id for j in order if j] == [*hosted, *late]


def test_a_claim_skips_a_row_another_transaction_has_locked(db: Database, backend: str) -> None:
    if backend != "postgresql":
        pytest.skip("SQLite has one writer at a time: there are no row locks to skip")
    first, second = _queue(db, 2)
    claimed: list[int] = []
    with db.engine.connect() as other, other.begin():  # another worker mid-claim: it holds the first row
        other.execute(select(Submission.id).where(Submission.id == first).with_for_update())
        thread = threading.Thread(target=lambda: claimed.append(getattr(claim(db, "w", 30), "submission_id", 0)))
        thread.start()
        thread.join(timeout=10)  # without SKIP LOCKED the claim would wait here for the lock
        assert claimed == [second]
    job = claim(db, "w", 30)  # the lock released, the first row is claimable again
    assert job is not None and job.submission_id == first


def test_only_the_lease_holder_can_write_the_result(db: Database) -> None:
    (sid,) = _queue(db, 1)
    job = claim(db, "zombie", lease_s=0.05)
    assert job is not None
    time.sleep(0.1)
    assert reap(db, max_attempts=3) == [sid]  # the lease expired: back in the queue
    assert _state(db, sid).state == "queued"
    fresh = claim(db, "alive", lease_s=30)
    assert fresh is not None and fresh.attempt == 2
    with pytest.raises(LeaseLost):
        finish_scored(db, job, "zombie", _result())  # the zombie wakes up: refused, nothing written
    assert not heartbeat(db, job, "zombie", 30)
    finish_scored(db, fresh, "alive", _result())
    with db.session() as session:
        assert session.scalar(select(func.count()).select_from(Result)) == 1
        assert session.get_one(Submission, sid).state == "scored"


def test_a_cancelled_job_is_never_scored(db: Database) -> None:
    queued, running = _queue(db, 2)
    job = claim(db, "w", 30)
    assert job is not None and job.submission_id == queued
    with db.write_session() as session:
        assert cancel(session, session.get_one(Submission, queued), "team")
        assert cancel(session, session.get_one(Submission, running), "team")
    with pytest.raises(LeaseLost):
        finish_scored(db, job, "w", _result())
    assert claim(db, "w", 30) is None  # the other cancelled job is not handed out
    with db.session() as session:
        assert session.scalar(select(func.count()).select_from(Result)) == 0
        assert {s.state for s in session.scalars(select(Submission))} == {"cancelled"}
    with db.write_session() as session:
        assert not cancel(session, session.get_one(Submission, queued), "team")  # ended: unchanged


def test_system_errors_are_retried_then_marked_error(db: Database) -> None:
    (sid,) = _queue(db, 1)
    states = []
    for _ in range(3):
        job = claim(db, "w", 30)
        assert job is not None
        states.append(finish_error(db, job, "w", "disk full", max_attempts=3))
    assert states == [State.QUEUED, State.QUEUED, State.ERROR]
    sub = _state(db, sid)
    assert sub.state == "error" and sub.message == "attempt 3 of 3: disk full"
    assert claim(db, "w", 30) is None


def test_a_lease_that_keeps_expiring_ends_in_error(db: Database) -> None:
    (sid,) = _queue(db, 1)
    for _ in range(2):
        assert claim(db, "w", lease_s=0.01) is not None
        time.sleep(0.03)
        reap(db, max_attempts=2)
    sub = _state(db, sid)
    assert sub.state == "error" and "stopped answering" in sub.message


def test_a_failed_file_is_never_retried_and_a_heartbeat_extends_the_lease(db: Database) -> None:
    (sid,) = _queue(db, 1)
    job = claim(db, "w", lease_s=0.5)
    assert job is not None
    before = _state(db, sid).lease_expires_at
    assert heartbeat(db, job, "w", lease_s=60)
    after = _state(db, sid).lease_expires_at
    assert before is not None and after is not None and after - before > dt.timedelta(seconds=50)
    finish_failed(db, job, "w", "upload: bad")
    assert _state(db, sid).state == "failed"
    assert claim(db, "w", 30) is None
    assert reap(db, 3, now=utcnow() + dt.timedelta(hours=1)) == []


def test_rescoring_queues_scored_submissions_again_and_keeps_their_history(db: Database) -> None:
    a, b = _queue(db, 2)
    for _ in range(2):
        job = claim(db, "w", 30)
        assert job is not None
        finish_scored(db, job, "w", _result())
    with db.write_session() as session:
        assert requeue_for_rescore(session, 1, "protocol changed") == 2
    assert {_state(db, a).state, _state(db, b).state} == {"queued"}
    assert _state(db, a).result_id is not None  # the board keeps showing the last result meanwhile
    with db.session() as session:
        history = [e.state for e in session.scalars(select(Event).where(Event.submission_id == a).order_by(Event.id))]
        status = queue_status(session, lease_s=30)
    assert history == ["running", "scored", "queued"]
    assert status.queued == 2 and status.running == 0 and status.oldest_queued_s is not None
