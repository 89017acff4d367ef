"""The scoring queue: submission rows claimed with a lease, kept alive by heartbeats, reaped when it expires.

A claim is one statement, `UPDATE submissions SET state = 'running', lease ... WHERE id = (SELECT id ... WHERE
state = 'queued' ORDER BY priority, id LIMIT 1 FOR UPDATE SKIP LOCKED) RETURNING ...`: atomic on SQLite (one
writer at a time) and on PostgreSQL (SKIP LOCKED lets concurrent workers pass each other's rows; SQLite's
compiler drops the clause). Every later write of a job names its lease id and requires state `running`, so a
worker whose lease expired, or whose job was cancelled meanwhile, changes nothing (a zombie cannot write a
stale result).

A stored file whose bytes no longer hash to its name is marked `error` at once (`finish_damaged`: trying again
cannot mend it); its message begins with `DAMAGED`, which the status and the admin view count and list.
"""

import datetime as dt
import uuid
from dataclasses import dataclass
from typing import Any, Final

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from realim.leaderboard.db import Database
from realim.leaderboard.models import Event, Kind, Result, State, Submission, Worker, utcnow

__all__ = [
    "DAMAGED",
    "Job",
    "LeaseLost",
    "QueueStatus",
    "cancel",
    "claim",
    "damaged_filter",
    "event",
    "finish_damaged",
    "finish_error",
    "finish_failed",
    "finish_scored",
    "heartbeat",
    "queue_status",
    "reap",
    "requeue_for_rescore",
]


DAMAGED: Final = "stored file damaged"  # the first words of the message of a job whose stored file is damaged


class LeaseLost(Exception):  # noqa: N818 (a condition the worker expects, not a fault)
    """The job's lease is no longer this worker's (expired and reclaimed, or the job was cancelled)."""


@dataclass(frozen=True)
class Job:
    """A claimed job: the submission to score under a lease."""

    submission_id: int
    phase_id: int
    sha256: str
    attempt: int
    lease_id: str


def event(session: Session, submission_id: int, state: State, message: str = "", worker: str = "") -> None:
    """Record a state change in a submission's history."""
    session.add(Event(submission_id=submission_id, state=state.value, message=message, worker=worker))


def claim(db: Database, worker: str, lease_s: float, now: dt.datetime | None = None) -> Job | None:
    """Claim the next queued job (lowest priority value, then oldest), or None when the queue is empty."""
    now = now or utcnow()
    lease_id = uuid.uuid4().hex
    nxt = (
        select(Submission.id)
        .where(Submission.state == State.QUEUED.value)
        .order_by(Submission.priority, Submission.id)
        .limit(1)
        .with_for_update(skip_locked=True)
        .scalar_subquery()
    )
    stmt = (
        update(Submission)
        .where(Submission.id == nxt, Submission.state == State.QUEUED.value)
        .values(state=State.RUNNING.value, lease_id=lease_id, lease_owner=worker, updated_at=now,
                lease_expires_at=now + dt.timedelta(seconds=lease_s), attempts=Submission.attempts + 1)
        .returning(Submission.id, Submission.phase_id, Submission.sha256, Submission.attempts)
        .execution_options(synchronize_session=False)
    )  # fmt: skip
    with db.write_session() as session:
        row = session.execute(stmt).first()
        session.execute(update(Worker).where(Worker.id == worker).values(job_id=row and row.id, seen_at=now))
        if row is None:
            return None
        event(session, row.id, State.RUNNING, f"attempt {row.attempts}", worker)
    return Job(submission_id=row.id, phase_id=row.phase_id, sha256=row.sha256, attempt=row.attempts,
               lease_id=lease_id)  # fmt: skip


def _guarded(session: Session, job: Job, now: dt.datetime, **values: Any) -> None:
    """Update a running job's row only if this lease still holds it.

    Raises:
        LeaseLost: it does not; the caller's transaction must roll back.
    """
    result = session.execute(
        update(Submission)
        .where(Submission.id == job.submission_id, Submission.lease_id == job.lease_id,
               Submission.state == State.RUNNING.value)
        .values(updated_at=now, **values)
        .execution_options(synchronize_session=False)
    )  # fmt: skip
    if result.rowcount != 1:  # type: ignore[attr-defined]
        msg = f"submission {job.submission_id}: lease {job.lease_id} no longer held"
        raise LeaseLost(msg)


def heartbeat(db: Database, job: Job, worker: str, lease_s: float) -> bool:
    """Extend a job's lease; False when the lease is lost (expired and reclaimed, or the job cancelled)."""
    now = utcnow()
    try:
        with db.write_session() as session:
            _guarded(session, job, now, lease_expires_at=now + dt.timedelta(seconds=lease_s))
            session.execute(update(Worker).where(Worker.id == worker).values(seen_at=now))
    except LeaseLost:
        return False
    return True


def finish_scored(db: Database, job: Job, worker: str, result: Result) -> int:
    """Write a job's result and mark it scored, in one transaction that only the lease holder can commit.

    Returns:
        The result's id.

    Raises:
        LeaseLost: the lease was lost; nothing was written.
    """
    now = utcnow()
    with db.write_session() as session:
        _guarded(session, job, now, state=State.SCORED.value, message="", lease_id=None, lease_expires_at=None)
        result.submission_id = job.submission_id
        result.worker = worker
        session.add(result)
        session.flush()
        session.execute(update(Submission).where(Submission.id == job.submission_id).values(result_id=result.id))
        event(session, job.submission_id, State.SCORED, "", worker)
        session.execute(
            update(Worker).where(Worker.id == worker).values(job_id=None, seen_at=now, scored=Worker.scored + 1)
        )
        return result.id


def finish_failed(db: Database, job: Job, worker: str, message: str) -> None:
    """Mark a job failed: the file's fault, never retried; its message is shown to its team.

    Raises:
        LeaseLost: the lease was lost; nothing was written.
    """
    now = utcnow()
    with db.write_session() as session:
        _guarded(session, job, now, state=State.FAILED.value, message=message, lease_id=None, lease_expires_at=None)
        event(session, job.submission_id, State.FAILED, message, worker)
        session.execute(update(Worker).where(Worker.id == worker).values(job_id=None, seen_at=now))


def finish_error(db: Database, job: Job, worker: str, message: str, max_attempts: int) -> State:
    """A system fault while scoring: queue the job again, or mark it `error` after `max_attempts` tries.

    Returns:
        The job's new state.

    Raises:
        LeaseLost: the lease was lost; nothing was written.
    """
    now = utcnow()
    state = State.QUEUED if job.attempt < max_attempts else State.ERROR
    text = f"attempt {job.attempt} of {max_attempts}: {message}"
    with db.write_session() as session:
        _guarded(session, job, now, state=state.value, message=text, lease_id=None, lease_expires_at=None,
                 lease_owner=None)  # fmt: skip
        event(session, job.submission_id, state, text, worker)
        session.execute(update(Worker).where(Worker.id == worker).values(job_id=None, seen_at=now))
    return state


def finish_damaged(db: Database, job: Job, worker: str, message: str) -> None:
    """Mark a job `error` at once: its stored file is damaged (retrying cannot mend it; never costs quota).

    Raises:
        LeaseLost: the lease was lost; nothing was written.
    """
    now = utcnow()
    text = f"{DAMAGED}: {message}; the host has been told"
    with db.write_session() as session:
        _guarded(session, job, now, state=State.ERROR.value, message=text, lease_id=None, lease_expires_at=None,
                 lease_owner=None)  # fmt: skip
        event(session, job.submission_id, State.ERROR, text, worker)
        session.execute(update(Worker).where(Worker.id == worker).values(job_id=None, seen_at=now))


def reap(db: Database, max_attempts: int, now: dt.datetime | None = None) -> list[int]:
    """Put jobs whose lease expired back in the queue (or mark them `error` after `max_attempts` claims).

    Returns:
        The ids of the jobs reaped.
    """
    now = now or utcnow()
    with db.write_session() as session:
        expired = session.execute(
            select(Submission.id, Submission.attempts, Submission.lease_owner)
            .where(Submission.state == State.RUNNING.value, Submission.lease_expires_at < now)
            .with_for_update(skip_locked=True)
        ).all()  # fmt: skip
        for sub_id, attempts, owner in expired:
            state = State.QUEUED if attempts < max_attempts else State.ERROR
            text = f"worker {owner} stopped answering (lease expired, attempt {attempts} of {max_attempts})"
            session.execute(
                update(Submission).where(Submission.id == sub_id, Submission.state == State.RUNNING.value)
                .values(state=state.value, message=text, lease_id=None, lease_owner=None, lease_expires_at=None,
                        updated_at=now)
            )  # fmt: skip
            event(session, sub_id, state, text, "reaper")
    return [row[0] for row in expired]


def cancel(session: Session, submission: Submission, by: str) -> bool:
    """Cancel a queued or running submission (a running one's worker loses its lease); False if it had ended."""
    if submission.state not in (State.QUEUED.value, State.RUNNING.value):
        return False
    submission.state = State.CANCELLED.value
    submission.lease_id = None
    submission.lease_expires_at = None
    submission.updated_at = utcnow()
    event(session, submission.id, State.CANCELLED, f"cancelled by {by}")
    return True


def requeue_for_rescore(session: Session, phase_id: int, reason: str) -> int:
    """Queue every scored or failed submission of a phase again (hosted ones first); their old results stay.

    Returns:
        How many were queued.
    """
    subs = list(session.scalars(
        select(Submission).where(Submission.phase_id == phase_id,
                                 Submission.state.in_((State.SCORED.value, State.FAILED.value, State.ERROR.value)))
        .with_for_update()
    ))  # fmt: skip
    now = utcnow()
    for sub in subs:
        sub.state = State.QUEUED.value
        sub.priority = 0 if sub.kind != Kind.PARTICIPANT.value else 1
        sub.attempts = 0
        sub.message = ""
        sub.updated_at = now
        event(session, sub.id, State.QUEUED, f"re-score: {reason}")
    return len(subs)


@dataclass(frozen=True)
class QueueStatus:
    """How the queue stands: what `/api/v1/status` and the admin page show."""

    queued: int
    running: int
    oldest_queued_s: float | None
    workers_alive: int
    errors_24h: int
    damaged: int = 0

    def as_json(self) -> dict[str, Any]:
        """As the API returns it."""
        return {"queued": self.queued, "running": self.running, "oldest_queued_s": self.oldest_queued_s,
                "workers_alive": self.workers_alive, "errors_24h": self.errors_24h,
                "damaged": self.damaged}  # fmt: skip


def queue_status(session: Session, lease_s: float, now: dt.datetime | None = None) -> QueueStatus:
    """Depth of the queue, age of its oldest job, live workers (seen within two leases), recent errors, and the
    submissions held in `error` because their stored file is damaged."""
    now = now or utcnow()
    counts: dict[str, int] = dict(session.execute(
        select(Submission.state, func.count()).where(Submission.state.in_((State.QUEUED.value, State.RUNNING.value)))
        .group_by(Submission.state)
    ).all())  # fmt: skip
    oldest = session.scalar(select(func.min(Submission.updated_at)).where(Submission.state == State.QUEUED.value))
    alive = session.scalar(
        select(func.count()).select_from(Worker).where(Worker.seen_at > now - dt.timedelta(seconds=2 * lease_s))
    )
    errors = session.scalar(
        select(func.count()).select_from(Event)
        .where(Event.state == State.ERROR.value, Event.at > now - dt.timedelta(hours=24))
    )  # fmt: skip
    damaged = session.scalar(select(func.count()).select_from(Submission).where(*damaged_filter()))
    oldest_at = oldest.replace(tzinfo=dt.UTC) if oldest is not None and oldest.tzinfo is None else oldest
    return QueueStatus(
        queued=int(counts.get(State.QUEUED.value, 0)),
        running=int(counts.get(State.RUNNING.value, 0)),
        oldest_queued_s=None if oldest_at is None else round((now - oldest_at).total_seconds(), 1),
        workers_alive=int(alive or 0),
        errors_24h=int(errors or 0),
        damaged=int(damaged or 0),
    )


def damaged_filter() -> tuple[Any, ...]:
    """The WHERE clauses of the submissions held in `error` by a damaged stored file."""
    return Submission.state == State.ERROR.value, Submission.message.startswith(DAMAGED, autoescape=True)
