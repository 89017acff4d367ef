"""Accepting a submission: validation, the quota check and the insert, the same for participants and hosts.

The file is validated before anything is written, as `realim score` validates it: first its archive's directory
and each array's header (`realim.benchmark.prediction.check_archive`: what a hostile file would make numpy
allocate, before numpy reads it), then its content. The quota check, the idempotency and duplicate checks, the
move into the store and the insert then happen in one write-locked transaction, so concurrent uploads cannot
pass a limit together, and a refusal leaves no row, no stored file and no quota spent.
"""

import datetime as dt
from dataclasses import dataclass
from http import HTTPStatus

from sqlalchemy import select
from sqlalchemy.orm import Session

from realim.errors import SubmissionError
from realim.leaderboard.db import Database
from realim.leaderboard.limits import Quota, quota
from realim.leaderboard.models import Kind, Phase, State, Submission, Team, utcnow
from realim.leaderboard.phaseset import PhaseSet
from realim.leaderboard.queue import event
from realim.leaderboard.scoring import validate_upload
from realim.leaderboard.store import Incoming, Store

__all__ = ["Accepted", "Refused", "accept", "check_open", "check_quota"]


class Refused(Exception):  # noqa: N818 (an answer to the client, not a server fault)
    """An upload or request refused: the HTTP status and the one-line reason the client is shown."""

    def __init__(self, status: HTTPStatus, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


@dataclass(frozen=True)
class Accepted:
    """An accepted submission: its id, the team's quota after it, and whether it replayed an earlier upload."""

    submission_id: int
    quota: Quota
    replayed: bool


def check_open(phase: Phase, now: dt.datetime) -> None:
    """Refuse uploads outside the phase's dates.

    Raises:
        Refused: 403, the phase has not opened or has closed.
    """
    if now < phase.opens_at:
        raise Refused(HTTPStatus.FORBIDDEN, f"phase '{phase.name}' opens at {phase.opens_at:%Y-%m-%d %H:%M} UTC")
    if phase.closes_at is not None and now >= phase.closes_at:
        msg = f"phase '{phase.name}' closed at {phase.closes_at:%Y-%m-%d %H:%M} UTC; it takes no more submissions"
        raise Refused(HTTPStatus.FORBIDDEN, msg)


def check_quota(q: Quota) -> None:
    """Refuse when no submission is allowed now.

    Raises:
        Refused: 429 with the reason (and when the next slot opens).
    """
    if q.remaining <= 0:
        raise Refused(HTTPStatus.TOO_MANY_REQUESTS, f"over the limit: {q.reason}")


def _replay(session: Session, team_id: int, phase: Phase, incoming: Incoming, key: str) -> int | None:
    """The submission an Idempotency-Key was first used for, if any.

    Raises:
        Refused: 409, the key was used for another file or phase.
    """
    first = session.scalar(select(Submission).where(Submission.team_id == team_id, Submission.idempotency_key == key))
    if first is None:
        return None
    if first.sha256 != incoming.sha256 or first.phase_id != phase.id:
        msg = f"Idempotency-Key '{key}' was used for submission {first.id} with other content; use a new key"
        raise Refused(HTTPStatus.CONFLICT, msg)
    return first.id


def _refuse_twin(session: Session, team_id: int, phase: Phase, incoming: Incoming) -> None:
    """Refuse a file the team already submitted to the phase (unless that one was cancelled or hit an error).

    Raises:
        Refused: 409.
    """
    twin = session.scalar(select(Submission.id).where(
        Submission.team_id == team_id, Submission.phase_id == phase.id, Submission.sha256 == incoming.sha256,
        Submission.state.notin_((State.CANCELLED.value, State.ERROR.value))))  # fmt: skip
    if twin is not None:
        msg = f"this file (sha256 {incoming.sha256[:12]}) was already submitted as {twin}; nothing was charged"
        raise Refused(HTTPStatus.CONFLICT, msg)


def accept(
    db: Database,
    store: Store,
    phase: Phase,
    phase_set: PhaseSet,
    team_id: int,
    incoming: Incoming,
    *,
    kind: Kind = Kind.PARTICIPANT,
    idempotency_key: str | None = None,
) -> Accepted:
    """Validate a received file and, if it passes, store it and queue its scoring.

    Raises:
        Refused: 422 invalid file (the validator's line, its archive checks first), 409 a duplicate or a reused
            Idempotency-Key, 403 phase not open, 429 over a limit.
    """
    try:
        pred = validate_upload(incoming.path, phase_set, max_bytes=phase.max_upload_mb << 20)
    except SubmissionError as err:
        raise Refused(HTTPStatus.UNPROCESSABLE_ENTITY, str(err)) from err
    meta = pred.metadata
    hosted = kind is not Kind.PARTICIPANT
    kept_new = False
    try:
        with db.write_session() as session:
            now = utcnow()
            session.execute(select(Team.id).where(Team.id == team_id).with_for_update())  # PostgreSQL: per-team lock
            if idempotency_key is not None and (first := _replay(session, team_id, phase, incoming, idempotency_key)):
                return Accepted(first, quota(session, phase, team_id, now), replayed=True)
            if not hosted:  # the site's own baselines may be added to a phase at any time
                check_open(phase, now)
            _refuse_twin(session, team_id, phase, incoming)
            if not hosted:
                check_quota(quota(session, phase, team_id, now))
            sub = Submission(
                phase_id=phase.id, team_id=team_id, kind=kind.value, sha256=incoming.sha256,
                size_bytes=incoming.size_bytes, method=str(meta.get("method", ""))[:256],
                description=str(meta.get("description", "")), parameters=int(meta.get("parameters", 0)),
                uses_map=bool(meta["inputs"]["map"]), uses_cloud=bool(meta["inputs"]["cloud"]),
                external_data=bool(meta["inputs"]["external_data"]), file_metadata=meta,
                idempotency_key=idempotency_key, state=State.QUEUED.value, message="", hidden=False,
                priority=0 if hosted else 1, attempts=0, created_at=now, updated_at=now,
            )  # fmt: skip
            session.add(sub)
            session.flush()
            event(session, sub.id, State.QUEUED, f"received {incoming.size_bytes} bytes, sha256 {incoming.sha256}")
            _, kept_new = store.keep(incoming)  # under the write lock: no other transaction decides meanwhile
            session.flush()
            left = quota(session, phase, team_id, now)
            return Accepted(sub.id, left, replayed=False)
    except BaseException:
        if kept_new:
            store.forget(incoming.sha256)
        raise
