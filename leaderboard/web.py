"""What the API and the pages share: the web process's context, who is calling, and who may see what.

Visibility rules, in one place: a public phase's board (public half) is open to anyone; the private half and
the whole set's figures (from which the private half could be worked out) are shown after the phase closes,
and to admins always; a team sees its own submissions' states and failure messages, nobody else's.
"""

import asyncio
import datetime as dt
from dataclasses import dataclass, field
from http import HTTPStatus
from typing import Any

from fastapi import Request
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from realim.leaderboard.auth import AuthError, Caller, SlowDown, verify_cookie, verify_token
from realim.leaderboard.board import BoardCache, Subset
from realim.leaderboard.db import Database
from realim.leaderboard.intake import Refused
from realim.leaderboard.models import Phase, State, Submission, Team, utcnow
from realim.leaderboard.phaseset import PhaseSet
from realim.leaderboard.scoring import Scorer
from realim.leaderboard.site import Site
from realim.leaderboard.store import Store
from realim.leaderboard.verdicts import MarkCache

__all__ = [
    "INTAKE_SLOTS",
    "MAX_PHASE_NAME",
    "SESSION_COOKIE",
    "Access",
    "Context",
    "context",
    "may_see_subset",
    "optional_caller",
    "require_admin",
    "required_caller",
    "submission_access",
    "submission_json",
]

SESSION_COOKIE = "realim_session"
MAX_PHASE_NAME = 64
INTAKE_SLOTS = 2  # uploads validated at once: validation is CPU work, and each one holds a thread of the pool


@dataclass
class Context:
    """Everything a request handler needs, made once per web process."""

    site: Site
    db: Database
    store: Store
    scorer: Scorer
    slowdown: SlowDown = field(default_factory=SlowDown)
    # Uploads wait here (in the event loop, holding no thread) for their turn to be validated: a burst of
    # uploads would otherwise take every thread of the pool that the board and page reads also run in.
    intake: asyncio.Semaphore = field(default_factory=lambda: asyncio.Semaphore(INTAKE_SLOTS))
    boards: BoardCache = field(default_factory=BoardCache)
    marks: MarkCache = field(default_factory=MarkCache)

    def phase(self, name: str) -> Phase:
        """A phase by name.

        Raises:
            Refused: 404, no such phase.
        """
        with self.db.session() as session:
            # a phase name is letters, digits, '-' and '_' (config.py): anything else (a NUL, which PostgreSQL
            # refuses in text, a path trick) is no phase, without a query
            valid = 0 < len(name) <= MAX_PHASE_NAME and name.replace("-", "").replace("_", "").isalnum()
            phase = session.scalar(select(Phase).where(Phase.name == name)) if valid else None
            if phase is None:
                known = ", ".join(session.scalars(select(Phase.name)))
                raise Refused(HTTPStatus.NOT_FOUND, f"no phase '{name}' (this site has: {known})")
            return phase

    def phase_set(self, phase: Phase) -> PhaseSet:
        """The phase's scored set (its window ids and protocol), loaded once.

        Raises:
            Refused: 503, the site's dataset cannot be read (the host must fix it).
        """
        try:
            return self.scorer.phase_set(phase)
        except Exception as err:
            msg = f"phase '{phase.name}' cannot be scored right now ({err}); tell the host"
            raise Refused(HTTPStatus.SERVICE_UNAVAILABLE, msg) from err


def context(request: Request) -> Context:
    """The web process's context."""
    ctx: Context = request.app.state.ctx
    return ctx


def _bearer(request: Request) -> str | None:
    header = request.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


async def optional_caller(request: Request) -> Caller | None:
    """The caller of a bearer token or a session cookie; None without either.

    Raises:
        Refused: 401, a token or cookie was given but is bad (after the slow-down for repeated bad tokens).
    """
    ctx = context(request)
    token = _bearer(request)
    cookie = request.cookies.get(SESSION_COOKIE)
    if token is None and cookie is None:
        return None
    client = request.client.host if request.client else "unknown"

    def check() -> Caller:
        with ctx.db.session() as session:
            if token is not None:
                return verify_token(session, ctx.site.secret, token)
            return verify_cookie(session, ctx.site.secret, str(cookie))

    try:
        return await run_in_threadpool(check)
    except AuthError as err:
        await ctx.slowdown.penalise(client)
        raise Refused(HTTPStatus.UNAUTHORIZED, str(err)) from err


async def required_caller(request: Request) -> Caller:
    """The caller; a token is required.

    Raises:
        Refused: 401, no token or a bad one.
    """
    caller = await optional_caller(request)
    if caller is None:
        msg = "no token: send the header 'Authorization: Bearer <token>' with the token the host gave your team"
        raise Refused(HTTPStatus.UNAUTHORIZED, msg)
    return caller


def require_admin(caller: Caller) -> None:
    """Refuse a participant token where an admin one is needed.

    Raises:
        Refused: 403.
    """
    if not caller.admin:
        raise Refused(HTTPStatus.FORBIDDEN, "this needs an admin token")


def may_see_subset(phase: Phase, subset: Subset, caller: Caller | None, now: dt.datetime | None = None) -> None:
    """Refuse a board the caller may not read.

    Raises:
        Refused: 403, a non-public phase or a hidden half before the close.
    """
    if caller is not None and caller.admin:
        return
    if not phase.public:
        raise Refused(HTTPStatus.FORBIDDEN, f"phase '{phase.name}' has no public board; an admin token is needed")
    if subset is not Subset.PUBLIC and not phase.is_closed(now or utcnow()):
        when = f" at {phase.closes_at:%Y-%m-%d %H:%M} UTC" if phase.closes_at else ""
        msg = f"the {subset.value} figures of phase '{phase.name}' are shown after it closes{when}"
        raise Refused(HTTPStatus.FORBIDDEN, msg)


@dataclass(frozen=True)
class Access:
    """What a caller may see of one submission."""

    owner: bool
    private: bool  # the private half and whole-set record


def submission_access(sub: Submission, phase: Phase, caller: Caller | None) -> Access:
    """What a caller may see of a submission.

    Raises:
        Refused: 404 when the caller may not see it at all (the same answer as for an id that does not exist,
            so ids cannot be probed).
    """
    admin = caller is not None and caller.admin
    owner = caller is not None and caller.team_id == sub.team_id
    on_board = sub.result_id is not None and not sub.hidden and phase.public
    if not (admin or owner or on_board):
        raise Refused(HTTPStatus.NOT_FOUND, f"no submission {sub.id}")
    return Access(owner=owner or admin, private=admin or phase.is_closed(utcnow()))


def submission_json(sub: Submission, team: Team, phase: Phase, access: Access, results: list[Any],
                    events: list[Any]) -> dict[str, Any]:  # fmt: skip
    """A submission as the API returns it to a caller with `access`."""
    current = next((r for r in results if r.id == sub.result_id), None)
    out: dict[str, Any] = {
        "id": sub.id, "phase": phase.name, "team": team.name, "kind": sub.kind, "method": sub.method,
        "description": sub.description, "parameters": sub.parameters, "uses_map": sub.uses_map,
        "uses_cloud": sub.uses_cloud, "external_data": sub.external_data, "sha256": sub.sha256,
        "size_bytes": sub.size_bytes, "protocol": phase.protocol, "created_at": sub.created_at.isoformat(),
        "state": sub.state, "scored": current is not None,
        "public": current.public if current is not None else None,
        "halves": current is not None and current.private is not None,
    }  # fmt: skip
    if access.private and current is not None:
        out["private"] = current.private
        out["record"] = current.record
    if access.owner:
        out["message"] = sub.message
        out["metadata"] = sub.file_metadata
        out["attempts"] = sub.attempts
        out["hidden"] = sub.hidden
        out["history"] = [{"state": e.state, "at": e.at.isoformat(), "message": e.message} for e in events]
    else:
        out["history"] = [{"state": e.state, "at": e.at.isoformat()} for e in events
                          if e.state in (State.QUEUED.value, State.SCORED.value)]  # fmt: skip
    out["results"] = [{"id": r.id, "created_at": r.created_at.isoformat(), "scorer_version": r.scorer_version,
                       "protocol_sha256": r.protocol_sha256, "current": r.id == sub.result_id,
                       "public": r.public["path_mm"]} for r in results]  # fmt: skip
    return out
