"""The JSON API under /api/v1 (FastAPI; its OpenAPI document is at /api/v1/openapi.json).

Every refusal is a 4xx (or a 503 when the host must act) whose body is `{"detail": "<one line: what, and the
fix>"}`; each route declares the statuses it can refuse with (`refusals`), so the OpenAPI document tells a
client every answer it can get (tests/leaderboard/test_fuzz.py holds the server to it).
"""

from http import HTTPStatus
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from pydantic import BaseModel
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from realim import __version__
from realim.leaderboard.admin import overview, rescore_phase, set_hidden
from realim.leaderboard.auth import Caller
from realim.leaderboard.board import (
    FOLLOWAHEAD_COLUMNS,
    FOLLOWAHEAD_PRIMARY,
    Subset,
    board_csv,
    board_rows,
    columns,
    followahead_board,
    followahead_phase,
    primary_column,
)
from realim.leaderboard.config import SiteError
from realim.leaderboard.intake import Refused, accept, check_open, check_quota
from realim.leaderboard.limits import quota
from realim.leaderboard.models import Event, Phase, Result, Submission, Team, utcnow
from realim.leaderboard.queue import cancel, queue_status
from realim.leaderboard.store import TooLarge
from realim.leaderboard.web import (
    Context,
    context,
    may_see_subset,
    optional_caller,
    require_admin,
    required_caller,
    submission_access,
    submission_json,
)

__all__ = [
    "MAX_ID",
    "AnyCaller",
    "Ctx",
    "MaybeCaller",
    "OrderQ",
    "Problem",
    "SortQ",
    "SubmissionId",
    "SubsetQ",
    "admin_queue",
    "board_csv_route",
    "board_json",
    "cancel_submission",
    "followahead_json",
    "hide",
    "limits",
    "me",
    "my_submissions",
    "phase_detail",
    "phase_inputs",
    "phase_json",
    "phases",
    "refusals",
    "rescore",
    "router",
    "status",
    "submission",
    "submit",
]

router = APIRouter(prefix="/api/v1")
Ctx = Annotated[Context, Depends(context)]
MaybeCaller = Annotated[Caller | None, Depends(optional_caller)]
AnyCaller = Annotated[Caller, Depends(required_caller)]
MAX_ID = 2**31 - 1  # ids are 32-bit integer columns; a larger one would overflow the database's parameter
SubmissionId = Annotated[int, PathParam(ge=1, le=MAX_ID, description="a submission's id")]


class Problem(BaseModel):
    """The body of every refusal."""

    detail: str


_MEANING = {
    HTTPStatus.UNAUTHORIZED: "no token, or a bad, malformed or revoked one",
    HTTPStatus.FORBIDDEN: "not allowed to this token (or to anyone yet)",
    HTTPStatus.NOT_FOUND: "no such phase or submission (or not visible to this caller)",
    HTTPStatus.CONFLICT: "conflicts with the current state",
    HTTPStatus.REQUEST_ENTITY_TOO_LARGE: "the body is over the phase's cap",
    HTTPStatus.UNPROCESSABLE_ENTITY: "a parameter or the uploaded file is invalid",
    HTTPStatus.TOO_MANY_REQUESTS: "over the team's limit in the phase",
    HTTPStatus.SERVICE_UNAVAILABLE: "the host must act (the phase's data cannot be read or is not exported)",
}


def refusals(*statuses: HTTPStatus) -> dict[int | str, dict[str, Any]]:
    """The OpenAPI `responses` of a route's refusals, each a `Problem`.

    Declaring 422 also replaces FastAPI's default validation body: this API answers a bad parameter with one
    line too (server.create_app's handler).
    """
    return {int(s): {"model": Problem, "description": _MEANING[s]} for s in statuses}


_AUTH = (HTTPStatus.UNAUTHORIZED,)  # a route that reads a token refuses a bad one
_PARAMS = (HTTPStatus.UNPROCESSABLE_ENTITY,)  # a route whose parameters are typed refuses bad ones
_BOARD = refusals(*_AUTH, HTTPStatus.FORBIDDEN, HTTPStatus.NOT_FOUND, *_PARAMS)
_ONE_SUBMISSION = refusals(*_AUTH, HTTPStatus.NOT_FOUND, *_PARAMS)
_ADMIN = (*_AUTH, HTTPStatus.FORBIDDEN)
_BINARY = {"type": "string", "format": "binary"}
_UPLOAD_BODY = {"required": True, "content": {"application/octet-stream": {"schema": _BINARY}}}  # read as a stream


def phase_json(ctx: Context, phase: Phase) -> dict[str, Any]:
    """A phase as the API describes it."""
    now = utcnow()
    return {
        "name": phase.name, "split": phase.split, "set": phase.set_name, "protocol": phase.protocol,
        "opens_at": phase.opens_at.isoformat(), "closes_at": phase.closes_at.isoformat() if phase.closes_at else None,
        "open": phase.is_open(now), "closed": phase.is_closed(now), "public": phase.public,
        "private_half": phase.private_share > 0, "private_revealed": phase.is_closed(now),
        "limits": {"per_day": phase.per_day, "total": phase.total, "in_flight": phase.in_flight,
                   "count_failed": phase.count_failed, "max_upload_mb": phase.max_upload_mb},
        "primary_column": primary_column(phase.protocol).key,
        "inputs": f"/api/v1/phases/{phase.name}/inputs",
    }  # fmt: skip


@router.get("/status", summary="Server version, queue depth and the age of its oldest job")
def status(ctx: Ctx) -> dict[str, Any]:
    """How the server stands: a stuck queue shows here before anyone has to ask."""
    with ctx.db.session() as session:
        q = queue_status(session, ctx.site.config.lease_s)
        phases = list(session.scalars(select(Phase.name)))
    return {"version": __version__, "title": ctx.site.config.title, "queue": q.as_json(), "phases": phases}


@router.get("/phases", summary="Every phase")
def phases(ctx: Ctx) -> list[dict[str, Any]]:
    """The site's phases with their dates, protocol and limits."""
    with ctx.db.session() as session:
        return [phase_json(ctx, p) for p in session.scalars(select(Phase).order_by(Phase.id))]


@router.get("/phases/{phase}", summary="One phase", responses=refusals(HTTPStatus.NOT_FOUND, *_PARAMS))
def phase_detail(phase: str, ctx: Ctx) -> dict[str, Any]:
    """A phase with its dates, protocol and limits."""
    return phase_json(ctx, ctx.phase(phase))


@router.get("/phases/{phase}/inputs", summary="The phase's served inputs (histories and local maps, never futures)",
            response_class=Response,
            responses={200: {"content": {"application/octet-stream": {"schema": _BINARY}}, "description": "the .npz"},
                       **refusals(HTTPStatus.NOT_FOUND, HTTPStatus.SERVICE_UNAVAILABLE, *_PARAMS)})  # fmt: skip
def phase_inputs(phase: str, ctx: Ctx) -> FileResponse:
    """The `realim windows` export of the phase's scored windows: what a model needs, without any future."""
    p = ctx.phase(phase)
    path = ctx.site.inputs_dir / f"{p.name}.npz"
    if not path.is_file():
        msg = f"the inputs of phase '{p.name}' are not exported yet; the host runs realim leaderboard seed"
        raise Refused(HTTPStatus.SERVICE_UNAVAILABLE, msg)
    return FileResponse(path, media_type="application/octet-stream", filename=f"{p.name}-inputs.npz")


def _board(ctx: Context, phase: str, subset: Subset, sort: str | None, order: str, caller: Caller | None) -> Any:
    p = ctx.phase(phase)
    may_see_subset(p, subset, caller)
    with ctx.db.session() as session:
        try:
            rows = board_rows(session, p, subset, sort=sort, descending=order == "desc", cache=ctx.boards)
        except KeyError as err:
            keys = ", ".join(c.key for c in columns(p.protocol))
            raise Refused(HTTPStatus.UNPROCESSABLE_ENTITY, f"no column '{sort}' to sort by (columns: {keys})") from err
    return p, rows


SubsetQ = Annotated[Subset, Query(description="public (anyone), private or all (after the close, or admins)")]
SortQ = Annotated[str | None, Query(description="column key to order by, e.g. pose_mm.1.0s (default: rank)")]
OrderQ = Annotated[str, Query(pattern="^(asc|desc)$")]


@router.get("/phases/{phase}/board", summary="A board as JSON", response_class=JSONResponse, responses=_BOARD)
def board_json(phase: str, ctx: Ctx, caller: MaybeCaller, subset: SubsetQ = Subset.PUBLIC, sort: SortQ = None,
               order: OrderQ = "asc") -> JSONResponse:  # fmt: skip
    """Ranked rows of a phase's board; every figure is an error in mm (collision: a rate), lower is better."""
    p, rows = _board(ctx, phase, subset, sort, order, caller)
    cols = columns(p.protocol)
    body = {
        "phase": p.name, "subset": subset.value, "protocol": p.protocol, "lower_is_better": True,
        "primary_column": primary_column(p.protocol).key,
        "columns": [{"key": c.key, "group": c.group, "label": c.label} for c in cols],
        "rows": [r.as_json() for r in rows],
    }  # fmt: skip
    return JSONResponse(body)  # already plain JSON: skip the response model's per-row validation


@router.get("/phases/{phase}/board.csv", summary="A board as CSV", response_class=Response,
            responses={200: {"content": {"text/csv": {"schema": {"type": "string"}}}, "description": "the rows"},
                       **_BOARD})  # fmt: skip
def board_csv_route(phase: str, ctx: Ctx, caller: MaybeCaller, subset: SubsetQ = Subset.PUBLIC, sort: SortQ = None,
                    order: OrderQ = "asc") -> PlainTextResponse:  # fmt: skip
    """The same rows as the JSON board, one line each."""
    p, rows = _board(ctx, phase, subset, sort, order, caller)
    headers = {"Content-Disposition": f'attachment; filename="{p.name}-{subset.value}.csv"'}
    return PlainTextResponse(board_csv(rows, columns(p.protocol)), media_type="text/csv", headers=headers)


@router.get("/phases/{phase}/followahead", summary="The follow-ahead task board as JSON", response_class=JSONResponse,
            responses=_BOARD)  # fmt: skip
def followahead_json(phase: str, ctx: Ctx, caller: MaybeCaller, subset: SubsetQ = Subset.PUBLIC) -> JSONResponse:
    """The DP + forecast planner's view figures per submission, ranked on its Tracking time (higher is better),
    with the myopic (lower bound) and DP + ground truth (upper bound) rows, which no file changes."""
    p = followahead_phase(ctx.phase(phase))
    may_see_subset(p, subset, caller)
    with ctx.db.session() as session:
        board = followahead_board(session, p, subset, cache=ctx.boards)
    body = {
        "phase": p.name, "subset": subset.value, "protocol": p.protocol, "controller": "dp_forecast",
        "primary_column": FOLLOWAHEAD_PRIMARY,
        "columns": [{"key": c.key, "label": c.label, "higher_is_better": c.key != "distance"}
                    for c in FOLLOWAHEAD_COLUMNS],
        **board.as_json(),
    }  # fmt: skip
    return JSONResponse(body)


@router.get("/phases/{phase}/limits", summary="Your team's remaining quota in a phase",
            responses=refusals(*_AUTH, HTTPStatus.NOT_FOUND, *_PARAMS))  # fmt: skip
def limits(phase: str, ctx: Ctx, caller: AnyCaller) -> dict[str, Any]:
    """Remaining submissions (rolling 24 hours, total, in flight) and when the next slot opens."""
    p = ctx.phase(phase)
    with ctx.db.session() as session:
        return {"phase": p.name, "team": caller.team, **quota(session, p, caller.team_id, utcnow()).as_json()}


@router.post("/phases/{phase}/submissions", status_code=HTTPStatus.ACCEPTED,
             summary="Upload a prediction file (the request body: the .npz bytes)",
             openapi_extra={"requestBody": _UPLOAD_BODY},
             responses={200: {"description": "a replay: the submission this Idempotency-Key was first used for",
                              "content": {"application/json": {"schema": {"type": "object"}}}},
                        **refusals(*_AUTH, HTTPStatus.FORBIDDEN, HTTPStatus.NOT_FOUND, HTTPStatus.CONFLICT,
                                   HTTPStatus.REQUEST_ENTITY_TOO_LARGE, *_PARAMS, HTTPStatus.TOO_MANY_REQUESTS,
                                   HTTPStatus.SERVICE_UNAVAILABLE)})  # fmt: skip
async def submit(
    phase: str,
    request: Request,
    ctx: Ctx,
    caller: AnyCaller,
    idempotency_key: Annotated[str | None, Header(max_length=128)] = None,
) -> JSONResponse:
    """Validate the file as `realim score` does and queue it; refusals cost no quota and store nothing."""

    def early() -> Phase:  # before the body is read (in a thread: the event loop never waits for the database)
        p = ctx.phase(phase)
        now = utcnow()
        check_open(p, now)
        with ctx.db.session() as session:
            left = quota(session, p, caller.team_id, now)
        if idempotency_key is None:
            check_quota(left)  # checked again with the insert
        return p

    p = await run_in_threadpool(early)
    phase_set = await run_in_threadpool(ctx.phase_set, p)
    cap = p.max_upload_mb << 20
    length = request.headers.get("content-length", "")
    if length.isdigit() and int(length) > cap:
        msg = f"upload of {int(length)} bytes is over the {p.max_upload_mb} MiB cap of phase '{p.name}'"
        raise Refused(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, msg)
    try:
        async with ctx.store.receive(request.stream(), cap) as incoming:
            if incoming.size_bytes == 0:
                raise Refused(HTTPStatus.UNPROCESSABLE_ENTITY, "empty upload: send the .npz file as the request body")
            async with ctx.intake:  # web.INTAKE_SLOTS at once: reads keep threads of the pool
                done = await run_in_threadpool(accept, ctx.db, ctx.store, p, phase_set, caller.team_id, incoming,
                                               idempotency_key=idempotency_key)  # fmt: skip
    except TooLarge as err:
        msg = f"upload is over the {p.max_upload_mb} MiB cap of phase '{p.name}'"
        raise Refused(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, msg) from err
    body = {"submission": done.submission_id, "replayed": done.replayed, "quota": done.quota.as_json(),
            "url": f"/submissions/{done.submission_id}"}  # fmt: skip
    return JSONResponse(body, status_code=HTTPStatus.OK if done.replayed else HTTPStatus.ACCEPTED)


@router.get("/me", summary="Who a token belongs to", responses=refusals(*_AUTH))
def me(caller: AnyCaller) -> dict[str, Any]:
    """The token's team and scope."""
    return {"team": caller.team, "scope": caller.scope.value, "token": caller.token_id}


@router.get("/submissions", summary="Your team's submissions and remaining quota", responses=refusals(*_AUTH))
def my_submissions(ctx: Ctx, caller: AnyCaller) -> dict[str, Any]:
    """Every submission of the caller's team, newest first, with each phase's quota."""
    now = utcnow()
    with ctx.db.session() as session:
        subs = session.execute(
            select(Submission, Phase.name).join(Phase, Phase.id == Submission.phase_id)
            .where(Submission.team_id == caller.team_id).order_by(Submission.id.desc())
        ).all()  # fmt: skip
        results = {r.id: r for r in session.scalars(select(Result).where(
            Result.id.in_([s.result_id for s, _ in subs if s.result_id is not None])))}  # fmt: skip
        quotas = {p.name: quota(session, p, caller.team_id, now).as_json() for p in session.scalars(select(Phase))}
    rows = []
    for s, phase_name in subs:
        res = results.get(s.result_id) if s.result_id is not None else None
        rows.append({"id": s.id, "phase": phase_name, "method": s.method, "state": s.state, "message": s.message,
                     "created_at": s.created_at.isoformat(), "sha256": s.sha256,
                     "public": None if res is None else res.summary["public"]})  # fmt: skip
    return {"team": caller.team, "submissions": rows, "quota": quotas}


def _load(ctx: Context, submission_id: int, caller: Caller | None) -> dict[str, Any]:
    if not 1 <= submission_id <= MAX_ID:  # the pages pass their own, unbounded, id here
        raise Refused(HTTPStatus.NOT_FOUND, f"no submission {submission_id}")
    with ctx.db.session() as session:
        sub = session.get(Submission, submission_id)
        if sub is None:
            raise Refused(HTTPStatus.NOT_FOUND, f"no submission {submission_id}")
        phase = session.get_one(Phase, sub.phase_id)
        access = submission_access(sub, phase, caller)
        team = session.get_one(Team, sub.team_id)
        results = list(session.scalars(select(Result).where(Result.submission_id == sub.id).order_by(Result.id)))
        events = list(session.scalars(select(Event).where(Event.submission_id == sub.id).order_by(Event.id)))
        return submission_json(sub, team, phase, access, results, events)


@router.get("/submissions/{submission_id}", summary="One submission: state, metadata, every figure",
            responses=_ONE_SUBMISSION)  # fmt: skip
def submission(submission_id: SubmissionId, ctx: Ctx, caller: MaybeCaller) -> dict[str, Any]:
    """A submission's state and history (its team and admins), and its public figures (anyone, once on the board)."""
    return _load(ctx, submission_id, caller)


@router.delete("/submissions/{submission_id}", summary="Cancel a queued or running submission (costs no quota)",
               responses=refusals(*_AUTH, HTTPStatus.NOT_FOUND, HTTPStatus.CONFLICT, *_PARAMS))  # fmt: skip
def cancel_submission(submission_id: SubmissionId, ctx: Ctx, caller: AnyCaller) -> dict[str, Any]:
    """Cancel one of your team's submissions before it is scored; a cancelled job is never scored."""
    with ctx.db.write_session() as session:
        sub = session.get(Submission, submission_id)
        if sub is None or not (caller.admin or sub.team_id == caller.team_id):
            raise Refused(HTTPStatus.NOT_FOUND, f"no submission {submission_id}")
        if not cancel(session, sub, caller.team):
            msg = f"submission {submission_id} is {sub.state}; only queued or running ones can be cancelled"
            raise Refused(HTTPStatus.CONFLICT, msg)
    return {"submission": submission_id, "state": "cancelled"}


@router.post("/admin/submissions/{submission_id}/hide", summary="Hide a submission from the boards (admin)",
             responses=refusals(*_ADMIN, HTTPStatus.NOT_FOUND, *_PARAMS))  # fmt: skip
def hide(submission_id: SubmissionId, ctx: Ctx, caller: AnyCaller, hidden: bool = True) -> dict[str, Any]:
    """Hide (or, with hidden=false, show again) a submission on every board."""
    require_admin(caller)
    try:
        set_hidden(ctx.db, submission_id, hidden)
    except SiteError as err:
        raise Refused(HTTPStatus.NOT_FOUND, str(err)) from err
    return {"submission": submission_id, "hidden": hidden}


@router.post("/admin/phases/{phase}/rescore", summary="Score every submission of a phase again (admin)",
             responses=refusals(*_ADMIN, HTTPStatus.NOT_FOUND, *_PARAMS))  # fmt: skip
def rescore(phase: str, ctx: Ctx, caller: AnyCaller) -> dict[str, Any]:
    """Queue every scored submission again, hosted ones first; boards show the new results as they land."""
    require_admin(caller)
    try:
        queued = rescore_phase(ctx.db, phase, f"requested by {caller.team}")
    except SiteError as err:
        raise Refused(HTTPStatus.NOT_FOUND, str(err)) from err
    return {"phase": phase, "queued": queued}


@router.get("/admin/queue", summary="Queue, workers and recent errors (admin)", responses=refusals(*_ADMIN))
def admin_queue(ctx: Ctx, caller: AnyCaller) -> dict[str, Any]:
    """Everything the admin page shows."""
    require_admin(caller)
    return overview(ctx.db, ctx.site.config.lease_s)
