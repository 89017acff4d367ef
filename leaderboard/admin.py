"""What a host does to a site: teams, tokens, cancelling, hiding and re-scoring submissions, phase dates.

The `realim leaderboard admin` commands call these on the site's database directly (the host has the folder);
the admin API routes call the same functions.
"""

import datetime as dt
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from realim.leaderboard.auth import AuthError, create_token, revoke_token, team_tokens
from realim.leaderboard.config import SiteError
from realim.leaderboard.db import Database
from realim.leaderboard.models import Event, Phase, Scope, State, Submission, Team, Worker, utcnow
from realim.leaderboard.queue import cancel, damaged_filter, queue_status, requeue_for_rescore

__all__ = [
    "HOSTED_TEAM",
    "add_team",
    "add_token",
    "cancel_submission",
    "hosted_team",
    "overview",
    "phase_by_name",
    "rescore_phase",
    "revoke",
    "set_hidden",
    "set_phase_dates",
    "team_by_name",
    "tokens",
]

HOSTED_TEAM = "realim (hosted)"


def add_team(db: Database, name: str, *, hosted: bool = False) -> Team:
    """Add a team.

    Raises:
        SiteError: the name is empty, too long or taken.
    """
    name = name.strip()
    if not name or len(name) > 128:
        msg = f"team name must be 1-128 characters, got {len(name)}"
        raise SiteError(msg)
    with db.write_session() as session:
        if session.scalar(select(Team).where(Team.name == name)) is not None:
            msg = f"team '{name}' exists already"
            raise SiteError(msg)
        team = Team(name=name, hosted=hosted)
        session.add(team)
    return team


def team_by_name(db: Database, name: str) -> Team:
    """A team by name.

    Raises:
        SiteError: no such team.
    """
    with db.session() as session:
        team = session.scalar(select(Team).where(Team.name == name))
        if team is None:
            known = ", ".join(session.scalars(select(Team.name))) or "none yet"
            msg = f"no team '{name}' (teams: {known}); add it with realim leaderboard admin add-team"
            raise SiteError(msg)
        return team


def hosted_team(db: Database) -> Team:
    """The site's own team, which the hosted baselines and the reference model are submitted as."""
    with db.session() as session:
        team = session.scalar(select(Team).where(Team.name == HOSTED_TEAM))
    return team if team is not None else add_team(db, HOSTED_TEAM, hosted=True)


def add_token(db: Database, key: bytes, team_name: str, scope: Scope, label: str = "") -> str:
    """A new token for a team; the text returned is shown once and never stored."""
    team = team_by_name(db, team_name)
    with db.write_session() as session:
        return create_token(session, key, team, scope, label)


def revoke(db: Database, token_id: str) -> None:
    """Revoke a token by its id (`rlm_<id>_...`).

    Raises:
        SiteError: no such token.
    """
    try:
        with db.write_session() as session:  # read, then write: hold the write lock from the start
            revoke_token(session, token_id)
    except AuthError as err:
        raise SiteError(str(err)) from err


def tokens(db: Database) -> list[dict[str, Any]]:
    """Every token: id, team, scope, label, dates (never a secret)."""
    with db.session() as session:
        return [{"id": t.id, "team": team, "scope": t.scope, "label": t.label, "created_at": t.created_at.isoformat(),
                 "revoked_at": t.revoked_at.isoformat() if t.revoked_at else None}
                for t, team in team_tokens(session)]  # fmt: skip


def _submission(session: Session, submission_id: int) -> Submission:
    sub = session.get(Submission, submission_id)
    if sub is None:
        msg = f"no submission {submission_id}"
        raise SiteError(msg)
    return sub


def cancel_submission(db: Database, submission_id: int, by: str = "the host") -> bool:
    """Cancel a queued or running submission; False when it had already ended.

    Raises:
        SiteError: no such submission.
    """
    with db.write_session() as session:
        return cancel(session, _submission(session, submission_id), by)


def set_hidden(db: Database, submission_id: int, hidden: bool) -> None:
    """Hide a submission from every board, or show it again.

    Raises:
        SiteError: no such submission.
    """
    with db.write_session() as session:
        _submission(session, submission_id).hidden = hidden


def phase_by_name(session: Session, name: str) -> Phase:
    """A phase by name.

    Raises:
        SiteError: no such phase.
    """
    phase = session.scalar(select(Phase).where(Phase.name == name))
    if phase is None:
        known = ", ".join(session.scalars(select(Phase.name)))
        msg = f"no phase '{name}' (phases: {known})"
        raise SiteError(msg)
    return phase


def rescore_phase(db: Database, phase_name: str, reason: str) -> int:
    """Queue every scored, failed or errored submission of a phase again, hosted ones first.

    Returns:
        How many were queued.

    Raises:
        SiteError: no such phase.
    """
    with db.write_session() as session:
        return requeue_for_rescore(session, phase_by_name(session, phase_name).id, reason)


def set_phase_dates(db: Database, phase_name: str, *, opens: dt.datetime | None = None,
                    closes: dt.datetime | None = None, reopen: bool = False) -> Phase:  # fmt: skip
    """Open or close a phase: new open or close dates (`reopen` clears the close date).

    Raises:
        SiteError: no such phase, or the dates would close it before it opens.
    """
    with db.write_session() as session:
        phase = phase_by_name(session, phase_name)
        if opens is not None:
            phase.opens_at = opens
        if closes is not None:
            phase.closes_at = closes
        if reopen:
            phase.closes_at = None
        if phase.closes_at is not None and phase.closes_at <= phase.opens_at:
            msg = f"phase '{phase_name}' would close ({phase.closes_at:%Y-%m-%d %H:%M}) before it opens"
            raise SiteError(msg)
        return phase


def overview(db: Database, lease_s: float, recent: int = 20) -> dict[str, Any]:
    """The admin page's figures: the queue, the workers, the latest errors and failures, and every submission
    whose stored file is damaged (to restore from a backup)."""
    now = utcnow()
    with db.session() as session:
        status = queue_status(session, lease_s, now)
        workers = [{"id": w.id, "host": w.host, "pid": w.pid, "job": w.job_id, "scored": w.scored,
                    "seen_s_ago": round((now - w.seen_at).total_seconds(), 1),
                    "alive": (now - w.seen_at).total_seconds() < 2 * lease_s}
                   for w in session.scalars(select(Worker).order_by(Worker.started_at))]  # fmt: skip
        running_q = select(Submission).where(Submission.state == State.RUNNING.value)
        running = [{"id": s.id, "owner": s.lease_owner, "attempts": s.attempts,
                    "lease_expires_at": s.lease_expires_at.isoformat() if s.lease_expires_at else None}
                   for s in session.scalars(running_q)]  # fmt: skip
        errors = [{"submission": e.submission_id, "state": e.state, "at": e.at.isoformat(), "message": e.message}
                  for e in session.scalars(
                      select(Event).where(Event.state.in_((State.ERROR.value, State.FAILED.value)))
                      .order_by(Event.id.desc()).limit(recent))]  # fmt: skip
        damaged_q = select(Submission).where(*damaged_filter()).order_by(Submission.id)
        damaged = [{"submission": s.id, "sha256": s.sha256, "message": s.message} for s in session.scalars(damaged_q)]
    return {"queue": status.as_json(), "workers": workers, "running": running, "recent_errors": errors,
            "damaged": damaged}  # fmt: skip
