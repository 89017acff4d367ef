"""The HTML pages (Jinja2 templates rendered on the server, no JavaScript): boards, submissions, team, admin."""

from collections.abc import Callable
from functools import cache
from http import HTTPStatus
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import urlencode

from fastapi import APIRouter, Depends, Form, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from realim.benchmark.protocol import load_protocol
from realim.leaderboard.admin import overview
from realim.leaderboard.api import my_submissions, phase_json, submission
from realim.leaderboard.auth import AuthError, Caller, session_cookie, verify_token
from realim.leaderboard.board import (
    FOLLOWAHEAD_COLUMNS,
    Row,
    Subset,
    board_rows,
    columns,
    followahead_board,
    followahead_phase,
    primary_column,
)
from realim.leaderboard.intake import Refused
from realim.leaderboard.models import Kind, Phase, Result, Submission
from realim.leaderboard.phaseset import Half
from realim.leaderboard.plots import Series, error_plot
from realim.leaderboard.queue import queue_status
from realim.leaderboard.verdicts import Standing, errors_path, load_errors, standing
from realim.leaderboard.web import SESSION_COOKIE, Context, context, may_see_subset, optional_caller

__all__ = [
    "PAGE_ROWS",
    "Ctx",
    "admin_page",
    "board_page",
    "cell",
    "followahead_page",
    "index",
    "interval",
    "login",
    "logout",
    "num",
    "router",
    "submission_page",
    "submission_plot",
    "team_page",
    "templates",
]

router = APIRouter(include_in_schema=False)
PAGE_ROWS = 100  # board rows per page; the JSON and CSV boards hold every row
templates = Jinja2Templates(directory=Path(__file__).parent / "templates")
Ctx = Annotated[Context, Depends(context)]


def num(value: float | None) -> str:
    """A figure with one decimal, or a dash when missing."""
    return "—" if value is None else f"{value:.1f}"


def interval(bounds: list[float] | None) -> str:
    """A 95 % interval as its half-width."""
    return "—" if not bounds else f"±{(bounds[1] - bounds[0]) / 2:.1f}"


def cell(key: str, value: float | None) -> str:
    """A board cell: mm with one decimal, the collision rate as a percentage, a dash when missing."""
    if value is None:
        return "—"
    return f"{value * 100:.1f} %" if key == "collision_rate" else f"{value:.1f}"


def share(value: float | None) -> str:
    """A follow-ahead figure (a share of the image, of frames or of the image width) with three decimals."""
    return "—" if value is None else f"{value:.3f}"


def _render(request: Request, ctx: Context, name: str, status: int = 200, **values: Any) -> HTMLResponse:
    values |= {"title": ctx.site.config.title, "num": num, "interval": interval, "fmt": cell, "share": share}
    return templates.TemplateResponse(request, name, values, status_code=status)


async def _page(request: Request, ctx: Context, build: Callable[[], HTMLResponse]) -> HTMLResponse:
    """Run a page builder off the event loop; a refusal becomes an error page with its status."""
    try:
        return await run_in_threadpool(build)
    except Refused as err:
        return _render(request, ctx, "error.html", status=err.status, message=err.message)


async def _caller(request: Request) -> Caller | None:
    try:
        return await optional_caller(request)
    except Refused:
        return None  # a stale cookie: the page shows what anyone sees, and the login form asks again


@router.get("/", response_class=HTMLResponse)
async def index(request: Request, ctx: Ctx) -> HTMLResponse:
    """Every phase, and the queue."""

    def build() -> HTMLResponse:
        with ctx.db.session() as session:
            phases = [phase_json(ctx, p) for p in session.scalars(select(Phase).order_by(Phase.id))]
            queue = queue_status(session, ctx.site.config.lease_s).as_json()
        return _render(request, ctx, "index.html", phases=phases, queue=queue)

    return await _page(request, ctx, build)


@router.get("/phases/{phase}", response_class=HTMLResponse)
async def board_page(request: Request, ctx: Ctx, phase: str, subset: Subset = Subset.PUBLIC, sort: str | None = None,
                     order: str = "asc", page: int = 1) -> HTMLResponse:  # fmt: skip
    """A phase's board: two-row header, primary column highlighted, sortable through the URL."""
    caller = await _caller(request)

    def build() -> HTMLResponse:
        p = ctx.phase(phase)
        may_see_subset(p, subset, caller)
        cols = columns(p.protocol)
        with ctx.db.session() as session:
            try:
                rows = board_rows(session, p, subset, sort=sort, descending=order == "desc", cache=ctx.boards)
            except KeyError as err:
                raise Refused(HTTPStatus.UNPROCESSABLE_ENTITY, f"no column '{sort}' to sort by") from err
        groups: list[tuple[str, int]] = []
        for c in cols:
            if groups and groups[-1][0] == c.group:
                groups[-1] = (c.group, groups[-1][1] + 1)
            else:
                groups.append((c.group, 1))
        links = {c.key: "?" + urlencode({"subset": subset.value, "sort": c.key,
                                         "order": "desc" if sort == c.key and order == "asc" else "asc"})
                 for c in cols}  # fmt: skip
        pages = max(1, -(-len(rows) // PAGE_ROWS))
        at = min(max(1, page), pages)
        shown = rows[(at - 1) * PAGE_ROWS : at * PAGE_ROWS]
        # Marks only on the public board's first page in rank order: "the row above" is then the next better rank.
        marks = _marks(ctx, p, shown) if subset is Subset.PUBLIC and sort is None and at == 1 else frozenset()
        here = {"subset": subset.value, **({"sort": sort, "order": order} if sort else {})}
        nav = {n: "?" + urlencode({**here, "page": n}) for n in (at - 1, at + 1) if 1 <= n <= pages}
        return _render(request, ctx, "board.html", phase=p, subset=subset.value, columns=cols, groups=groups,
                       rows=shown, marks=marks, total=len(rows), page=at, pages=pages,
                       nav=nav, primary=primary_column(p.protocol), sort=sort, order=order, sort_links=links,
                       subsets=[s.value for s in Subset])  # fmt: skip

    return await _page(request, ctx, build)


@router.get("/phases/{phase}/followahead", response_class=HTMLResponse)
async def followahead_page(request: Request, ctx: Ctx, phase: str, subset: Subset = Subset.PUBLIC) -> HTMLResponse:
    """A phase's follow-ahead board: DP + forecast per submission between the myopic and ground-truth bounds."""
    caller = await _caller(request)

    def build() -> HTMLResponse:
        p = followahead_phase(ctx.phase(phase))
        may_see_subset(p, subset, caller)
        with ctx.db.session() as session:
            board = followahead_board(session, p, subset, cache=ctx.boards)
        return _render(request, ctx, "followahead.html", phase=p, subset=subset.value, board=board,
                       columns=FOLLOWAHEAD_COLUMNS, subsets=[s.value for s in Subset])  # fmt: skip

    return await _page(request, ctx, build)


def _followahead(ctx: Context, s: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """A submission's follow-ahead figures per subset it may be shown ([] when it has none)."""
    with ctx.db.session() as session:
        found = session.execute(
            select(Result.followahead).join(Submission, Submission.result_id == Result.id)
            .where(Submission.id == s["id"])
        ).scalar_one_or_none()  # fmt: skip
    if not found:
        return []
    out = [("public half" if s["halves"] else "scored set", found["summary"]["public"])]
    if s.get("private") and "private" in found["summary"]:
        out.append(("private half", found["summary"]["private"]))
    return out


def _shas(ctx: Context, ids: list[int]) -> dict[int, str]:
    with ctx.db.session() as session:
        found = session.execute(select(Submission.id, Submission.sha256).where(Submission.id.in_(ids)))
        return {sid: sha for sid, sha in found}


def _marks(ctx: Context, phase: Phase, rows: list[Row]) -> frozenset[int]:
    """Indices of `rows` (rank order) not distinguishable from the row above on the public half."""
    primary = primary_column(phase.protocol).key

    def paths() -> list[Path]:
        shas = _shas(ctx, [r.submission_id for r in rows])
        return [errors_path(ctx.store.root, phase.id, shas[r.submission_id], Half.PUBLIC) for r in rows]

    return ctx.marks.marks(phase.id, tuple((r.submission_id, r.values[primary]) for r in rows), paths)


def _standings(ctx: Context, s: dict[str, Any]) -> list[tuple[str, Row, Standing | None]]:
    """The submission against the phase's reference and best baseline on the public half (none not yet scored)."""
    p = ctx.phase(s["phase"])
    with ctx.db.session() as session:
        rows = board_rows(session, p, Subset.PUBLIC, cache=ctx.boards)
    others = [(name, next((r for r in rows if r.kind == kind.value), None))
              for name, kind in (("reference", Kind.REFERENCE), ("best baseline", Kind.BASELINE))]  # fmt: skip
    wanted = [(name, r) for name, r in others if r is not None and r.submission_id != s["id"]]
    mine = load_errors(errors_path(ctx.store.root, p.id, s["sha256"], Half.PUBLIC))
    shas = _shas(ctx, [r.submission_id for _, r in wanted])
    out: list[tuple[str, Row, Standing | None]] = []
    for name, r in wanted:
        theirs = load_errors(errors_path(ctx.store.root, p.id, shas[r.submission_id], Half.PUBLIC))
        out.append((name, r, None if mine is None or theirs is None else standing(mine, theirs)))
    return out


@cache
def _labels(protocol: str) -> tuple[str, ...]:
    return load_protocol(protocol).labels


def _baseline_series(ctx: Context, phase_name: str, exclude: int) -> list[Series]:
    with ctx.db.session() as session:
        rows = session.execute(
            select(Submission.method, Result.public).join(Result, Result.id == Submission.result_id)
            .join(Phase, Phase.id == Submission.phase_id)
            .where(Phase.name == phase_name, Submission.kind != Kind.PARTICIPANT.value, Submission.id != exclude,
                   Submission.hidden.is_(False))
            .order_by(Submission.id)
        ).all()  # fmt: skip
    return [Series(name=m, path_mm=rec["path_mm"], pose_mm=rec["pose_mm"]) for m, rec in rows]


@router.get("/submissions/{submission_id}", response_class=HTMLResponse)
async def submission_page(request: Request, ctx: Ctx, submission_id: int) -> HTMLResponse:
    """A submission: metadata, state and history, every horizon with intervals, breakdowns, the plot."""
    caller = await _caller(request)

    def build() -> HTMLResponse:
        s = submission(submission_id, ctx, caller)
        records = []
        if s["public"] is not None:
            records.append(("public half" if s["halves"] else "scored set", s["public"]))
        if s.get("private"):
            records.append(("private half", s["private"]))
        standings = _standings(ctx, s) if s["public"] is not None else []
        return _render(request, ctx, "submission.html", s=s, records=records, labels=_labels(s["protocol"]),
                       plot=s["public"] is not None, standings=standings,
                       followahead=_followahead(ctx, s))  # fmt: skip

    return await _page(request, ctx, build)


@router.get("/submissions/{submission_id}/plot.svg")
async def submission_plot(request: Request, ctx: Ctx, submission_id: int) -> Response:
    """Path and pose error against horizon (public half), beside the hosted baselines'."""
    caller = await _caller(request)

    def build() -> Response:
        s = submission(submission_id, ctx, caller)
        if s["public"] is None:
            raise Refused(HTTPStatus.NOT_FOUND, f"submission {submission_id} has no figures yet")
        mine = Series(name=f"{s['method']} (#{s['id']})", path_mm=s["public"]["path_mm"],
                      pose_mm=s["public"]["pose_mm"], highlight=True)  # fmt: skip
        svg = error_plot(load_protocol(s["protocol"]), [mine, *_baseline_series(ctx, s["phase"], s["id"])])
        return Response(svg, media_type="image/svg+xml")

    try:
        return await run_in_threadpool(build)
    except Refused as err:
        return Response(err.message, status_code=err.status, media_type="text/plain")


@router.get("/team", response_class=HTMLResponse)
async def team_page(request: Request, ctx: Ctx) -> HTMLResponse:
    """Your team's submissions, their states and failure messages, and your quota (log in with the token)."""
    caller = await _caller(request)
    if caller is None:
        return _render(request, ctx, "login.html", heading="Team page", next="/team", message="")

    def build() -> HTMLResponse:
        mine = my_submissions(ctx, caller)
        with ctx.db.session() as session:
            protocols = list(session.scalars(select(Phase.protocol)))
        label = primary_column(protocols[0]).label if protocols else "mean3s"
        return _render(request, ctx, "team.html", team=caller.team, submissions=mine["submissions"],
                       quota=mine["quota"], primary_label=label)  # fmt: skip

    return await _page(request, ctx, build)


@router.get("/admin", response_class=HTMLResponse)
async def admin_page(request: Request, ctx: Ctx) -> HTMLResponse:
    """The queue, the workers and recent errors (admin token)."""
    caller = await _caller(request)
    if caller is None or not caller.admin:
        message = "" if caller is None else "this page needs an admin token"
        return _render(request, ctx, "login.html", heading="Admin", next="/admin", message=message,
                       status=HTTPStatus.OK if caller is None else HTTPStatus.FORBIDDEN)  # fmt: skip

    def build() -> HTMLResponse:
        return _render(request, ctx, "admin.html", o=overview(ctx.db, ctx.site.config.lease_s))

    return await _page(request, ctx, build)


@router.post("/login", response_model=None)
async def login(request: Request, ctx: Ctx, token: Annotated[str, Form()],
                next: Annotated[str, Form()] = "/team") -> Response:  # fmt: skip
    """Check a token once and keep a signed session cookie (never the token) in the browser."""
    client = request.client.host if request.client else "unknown"

    def check() -> Caller:
        with ctx.db.session() as session:
            return verify_token(session, ctx.site.secret, token.strip())

    try:
        caller = await run_in_threadpool(check)
    except AuthError as err:
        await ctx.slowdown.penalise(client)
        return _render(request, ctx, "login.html", heading="Log in", next=next, message=str(err),
                       status=HTTPStatus.UNAUTHORIZED)  # fmt: skip
    target = next if next in ("/team", "/admin") else "/team"  # never an open redirect
    response = RedirectResponse(target, status_code=HTTPStatus.SEE_OTHER)
    response.set_cookie(SESSION_COOKIE, session_cookie(ctx.site.secret, caller.token_id), httponly=True,
                        samesite="strict", secure=request.url.scheme == "https")  # fmt: skip
    return response


@router.post("/logout")
async def logout() -> RedirectResponse:
    """Forget the session cookie."""
    response = RedirectResponse("/", status_code=HTTPStatus.SEE_OTHER)
    response.delete_cookie(SESSION_COOKIE)
    return response
