"""Commands of the benchmark server: `realim leaderboard ...` for hosts, `realim submit` and `submissions` for
participants."""

import datetime as dt
import json
import sys
from pathlib import Path
from typing import Any

import click

from realim.cli.options import existing_path, new_path

server_option = click.option("--server", required=True, help="The server's address, e.g. https://bench.example.org")
token_option = click.option(
    "--token", envvar="REALIM_TOKEN", required=True,
    help="Your team's token (or set $REALIM_TOKEN, which keeps it out of shell history).",
)  # fmt: skip
site_argument = click.argument("site_path", metavar="SITE", type=existing_path)

EXIT_REFUSED = 2
EXIT_FAILED = 3


@click.group()
def leaderboard() -> None:
    """Host a benchmark server: make a site, serve it, run scoring workers, administer it.

    \b
    Example:
        realim leaderboard init site --dataset realim-demo/sim-im
        realim leaderboard admin site add-team "Lab A"
        realim leaderboard admin site add-token "Lab A"
        realim leaderboard serve site --port 8000
    """


@leaderboard.command("init")
@click.argument("site_path", metavar="SITE", type=new_path)
@click.option("--dataset", "dataset_path", type=existing_path, help="Dataset holding the ground truth.")
@click.option("--config", "config_path", type=existing_path, help="site.yaml: phases and limits (docs/leaderboard.md).")
@click.option("--seed/--no-seed", "do_seed", default=True, show_default=True,
              help="Submit the hosted baselines and the reference model.")  # fmt: skip
@click.option("--reference/--no-reference", default=True, show_default=True, help="Seed the reference PathNet+GRU.")
def init(site_path: Path, dataset_path: Path | None, config_path: Path | None, do_seed: bool, reference: bool) -> None:
    """Make a site folder: configuration, database, upload store, served inputs, an admin token.

    Without --config, one phase `test`: the default split's test set under realim-v1, open from now on.

    \b
    Example:
        realim leaderboard init site --dataset realim-demo/sim-im
    """
    from realim.leaderboard.admin import add_team, add_token
    from realim.leaderboard.config import SiteError, load_site_config, site_config
    from realim.leaderboard.models import Scope
    from realim.leaderboard.seed import seed_site
    from realim.leaderboard.site import init_site

    if config_path is not None:
        config = load_site_config(config_path, dataset=dataset_path)
    elif dataset_path is not None:
        config = site_config(dataset_path)
    else:
        msg = "give --dataset (and optionally --config site.yaml)"
        raise SiteError(msg)
    site = init_site(site_path, config)
    db = site.database()
    try:
        add_team(db, "hosts")
        token = add_token(db, site.secret, "hosts", Scope.ADMIN, label="made by init")
    finally:
        db.dispose()
    click.echo(f"made site {site.root} with phases {', '.join(p.name for p in config.phases)}")
    click.echo(f"admin token (shown once, stored only as a hash): {token}")
    if do_seed:
        seed_site(site, reference=reference, echo=click.echo)


@leaderboard.command("serve")
@site_argument
@click.option("--host", default="127.0.0.1", show_default=True, help="Interface to listen on.")
@click.option("--port", default=8000, show_default=True, help="Port to listen on (0: any free one).")
@click.option("--workers", default=1, show_default=True, help="Scoring worker processes to run beside it (0: none).")
@click.option("--poll", "poll_s", default=1.0, show_default=True, help="The workers' wait on an empty queue, s.")
def serve(site_path: Path, host: str, port: int, workers: int, poll_s: float) -> None:
    """Serve the API and the pages, with scoring workers in processes of their own.

    \b
    Example:
        realim leaderboard serve site --port 8000
    """
    from realim.leaderboard.server import ServeOptions
    from realim.leaderboard.server import serve as run
    from realim.leaderboard.site import open_site

    run(open_site(site_path), ServeOptions(host=host, port=port, workers=workers, poll_s=poll_s), echo=click.echo)


@leaderboard.command("worker")
@site_argument
@click.option("--poll", "poll_s", default=1.0, show_default=True, help="Seconds between looks at an empty queue.")
@click.option("--drain", is_flag=True, help="Stop once the queue is empty.")
@click.option("--parent", "parent_pid", type=int, hidden=True, help="Stop when this process is gone (serve's).")
def worker(site_path: Path, poll_s: float, drain: bool, parent_pid: int | None) -> None:
    """Run one scoring worker (run several for more throughput; SIGTERM stops it cleanly).

    \b
    Example:
        realim leaderboard worker site
    """
    from realim.leaderboard.site import open_site
    from realim.leaderboard.worker import WorkerOptions, run_worker

    run_worker(open_site(site_path), WorkerOptions(poll_s=poll_s, drain=drain, parent_pid=parent_pid), echo=click.echo)


@leaderboard.command("upgrade")
@site_argument
def upgrade(site_path: Path) -> None:
    """Migrate the site's database to this realim's schema (Alembic).

    \b
    Example:
        realim leaderboard upgrade site
    """
    from realim.leaderboard.site import upgrade_site

    click.echo(f"{site_path}: database at schema revision {upgrade_site(site_path)}")


@leaderboard.command("seed")
@site_argument
@click.option("--reference/--no-reference", default=True, show_default=True, help="Seed the reference PathNet+GRU.")
def seed(site_path: Path, reference: bool) -> None:
    """Export each phase's inputs and submit the hosted baselines and the reference model (again: harmless).

    \b
    Example:
        realim leaderboard seed site
    """
    from realim.leaderboard.seed import seed_site
    from realim.leaderboard.site import open_site

    seed_site(open_site(site_path), reference=reference, echo=click.echo)


@leaderboard.command("show")
@click.argument("url")
@click.option("--phase", required=True, help="Phase name.")
@click.option("--subset", type=click.Choice(["public", "private", "all"]), default="public", show_default=True,
              help="Which half's figures (private and all: after the close, or with an admin token).")  # fmt: skip
@click.option("--sort", help="Column to order by, e.g. pose_mm.1.0s (default: rank).")
@click.option("--token", envvar="REALIM_TOKEN", help="A token, for boards that need one.")
@click.option("--json", "as_json", is_flag=True, help="Print the board as JSON.")
def show(url: str, phase: str, subset: str, sort: str | None, token: str | None, as_json: bool) -> None:
    """Print a phase's board.

    \b
    Example:
        realim leaderboard show http://127.0.0.1:8000 --phase test
    """
    from realim.leaderboard.client import Server, board, format_board

    b = board(Server(url, token), phase, subset, sort)
    click.echo(json.dumps(b, indent=2) if as_json else format_board(b))


@leaderboard.group("admin")
@site_argument
@click.pass_context
def admin(ctx: click.Context, site_path: Path) -> None:
    """Administer a site: teams, tokens, submissions, phases (on the site's folder directly).

    \b
    Example:
        realim leaderboard admin site add-team "Lab A"
        realim leaderboard admin site add-token "Lab A"
        realim leaderboard admin site rescore --phase test
    """
    from realim.leaderboard.site import open_site

    site = open_site(site_path)
    ctx.obj = site
    db = site.database()
    ctx.call_on_close(db.dispose)
    ctx.meta["db"] = db


def _db(ctx: click.Context) -> Any:
    return ctx.meta["db"]


@admin.command("add-team")
@click.argument("name")
@click.pass_context
def admin_add_team(ctx: click.Context, name: str) -> None:
    """Add a team."""
    from realim.leaderboard.admin import add_team

    add_team(_db(ctx), name)
    click.echo(f"added team '{name}'; give it a token with: realim leaderboard admin SITE add-token '{name}'")


@admin.command("add-token")
@click.argument("team")
@click.option("--admin", "is_admin", is_flag=True, help="An admin token (all boards, admin routes and page).")
@click.option("--label", default="", help="A note to tell tokens apart.")
@click.pass_context
def admin_add_token(ctx: click.Context, team: str, is_admin: bool, label: str) -> None:
    """Make a token for a team; it is printed once and stored only as a hash."""
    from realim.leaderboard.admin import add_token
    from realim.leaderboard.models import Scope

    token = add_token(_db(ctx), ctx.obj.secret, team, Scope.ADMIN if is_admin else Scope.PARTICIPANT, label)
    click.echo(token)


@admin.command("tokens")
@click.pass_context
def admin_tokens(ctx: click.Context) -> None:
    """List tokens (ids, teams, scopes; never secrets)."""
    from realim.leaderboard.admin import tokens

    for t in tokens(_db(ctx)):
        state = f"revoked {t['revoked_at'][:16]}" if t["revoked_at"] else "active"
        click.echo(f"{t['id']}  {t['scope']:<11} {state:<24} {t['team']}  {t['label']}")


@admin.command("revoke")
@click.argument("token_id")
@click.pass_context
def admin_revoke(ctx: click.Context, token_id: str) -> None:
    """Revoke a token by its id (the 12 hex digits after `rlm_`)."""
    from realim.leaderboard.admin import revoke

    revoke(_db(ctx), token_id)
    click.echo(f"revoked token {token_id}")


@admin.command("cancel")
@click.argument("submission_id", type=int)
@click.pass_context
def admin_cancel(ctx: click.Context, submission_id: int) -> None:
    """Cancel a queued or running submission (it is never scored and costs no quota)."""
    from realim.leaderboard.admin import cancel_submission

    done = cancel_submission(_db(ctx), submission_id)
    click.echo(f"submission {submission_id}: {'cancelled' if done else 'had already ended; unchanged'}")


@admin.command("hide")
@click.argument("submission_id", type=int)
@click.option("--show", is_flag=True, help="Show a hidden submission again.")
@click.pass_context
def admin_hide(ctx: click.Context, submission_id: int, show: bool) -> None:
    """Hide a submission from every board (or show it again)."""
    from realim.leaderboard.admin import set_hidden

    set_hidden(_db(ctx), submission_id, not show)
    click.echo(f"submission {submission_id}: {'shown' if show else 'hidden'}")


@admin.command("rescore")
@click.option("--phase", required=True, help="Phase whose submissions are scored again.")
@click.pass_context
def admin_rescore(ctx: click.Context, phase: str) -> None:
    """Score every submission of a phase again (after a protocol or realim change), hosted ones first."""
    from realim import __version__
    from realim.leaderboard.admin import rescore_phase

    n = rescore_phase(_db(ctx), phase, f"requested by the host (realim {__version__})")
    click.echo(f"phase {phase}: {n} submissions queued for re-scoring; the workers pick them up")


def _when(value: str | None) -> dt.datetime:
    if value is None:
        return dt.datetime.now(dt.UTC)
    try:
        stamp = dt.datetime.fromisoformat(value)
    except ValueError as err:
        msg = f"'{value}' is not an ISO 8601 date (e.g. 2027-03-01T00:00:00Z)"
        raise click.BadParameter(msg) from err
    return stamp if stamp.tzinfo else stamp.replace(tzinfo=dt.UTC)


@admin.command("open")
@click.argument("phase")
@click.option("--at", "at", help="When it opens (ISO 8601, UTC); default now.")
@click.pass_context
def admin_open(ctx: click.Context, phase: str, at: str | None) -> None:
    """Open a phase (clears its close date)."""
    from realim.leaderboard.admin import set_phase_dates

    p = set_phase_dates(_db(ctx), phase, opens=_when(at), reopen=True)
    click.echo(f"phase {phase}: opens {p.opens_at:%Y-%m-%d %H:%M} UTC, no close date")


@admin.command("close")
@click.argument("phase")
@click.option("--at", "at", help="When it closes (ISO 8601, UTC); default now. The private half shows then.")
@click.pass_context
def admin_close(ctx: click.Context, phase: str, at: str | None) -> None:
    """Close a phase: no more uploads; its private half is shown."""
    from realim.leaderboard.admin import set_phase_dates

    p = set_phase_dates(_db(ctx), phase, closes=_when(at))
    click.echo(f"phase {phase}: closes {p.closes_at:%Y-%m-%d %H:%M} UTC")


@admin.command("status")
@click.pass_context
def admin_status(ctx: click.Context) -> None:
    """The queue, the workers and recent errors, as JSON."""
    from realim.leaderboard.admin import overview

    click.echo(json.dumps(overview(_db(ctx), ctx.obj.config.lease_s), indent=2))


@click.command()
@click.argument("prediction", type=existing_path)
@server_option
@token_option
@click.option("--phase", required=True, help="Phase to submit to.")
@click.option("--wait", "wait_", is_flag=True, help="Wait for the score and print it (exit 3 if scoring fails).")
@click.option("--timeout", "timeout_s", default=3600.0, show_default=True, help="With --wait: give up after this.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def submit(prediction: Path, server: str, token: str, phase: str, wait_: bool, timeout_s: float, quiet: bool) -> None:
    """Upload a prediction file to a benchmark server.

    Exit status: 0 accepted (with --wait: scored), 2 refused (the server's one-line reason), 3 scoring failed.

    \b
    Example:
        realim submit cv.npz --server http://127.0.0.1:8000 --token rlm_... --phase test --wait
    """
    from realim.benchmark.score import format_table
    from realim.leaderboard.client import Server, board, rank_of, upload, wait

    srv = Server(server, token)
    answer = upload(srv, phase, prediction, progress=not quiet)
    sid = int(answer["submission"])
    q = answer["quota"]
    again = " (the same upload was already accepted)" if answer["replayed"] else ""
    click.echo(f"accepted as submission {sid}{again}; {q['remaining']} more allowed now "
               f"({q['per_day_left']} in 24 h, {q['total_left']} in total)")  # fmt: skip
    if not wait_:
        click.echo(f"follow it: {server.rstrip('/')}/submissions/{sid}")
        return
    sub = wait(srv, sid, timeout_s=timeout_s, on_state=lambda s: click.echo(f"  {s}", err=True))
    if sub["state"] != "scored":
        click.echo(f"submission {sid} {sub['state']}: {sub.get('message') or 'no message'}", err=True)
        sys.exit(EXIT_FAILED)
    click.echo(format_table(sub["public"]))
    rank = rank_of(board(srv, phase), sid)
    click.echo(f"rank {rank} on the public board of phase {phase}: {server.rstrip('/')}/phases/{phase}"
               if rank else f"scored; not on the public board of phase {phase}")  # fmt: skip


@click.command()
@server_option
@token_option
@click.option("--json", "as_json", is_flag=True, help="Print the answer as JSON.")
def submissions(server: str, token: str, as_json: bool) -> None:
    """List your team's submissions, their states and failure messages, and your remaining quota.

    \b
    Example:
        realim submissions --server http://127.0.0.1:8000 --token rlm_...
    """
    from realim.leaderboard.client import Server
    from realim.leaderboard.client import submissions as fetch

    mine = fetch(Server(server, token))
    if as_json:
        click.echo(json.dumps(mine, indent=2))
        return
    click.echo(f"team {mine['team']}")
    for s in mine["submissions"]:
        score = ""
        if s["public"]:
            path = s["public"]["path_mm"]
            score = f" path {list(path)[-1]} {list(path.values())[-1]:.1f} mm"
        msg = f": {s['message']}" if s["message"] else ""
        click.echo(f"  {s['id']:>5}  {s['phase']:<10} {s['state']:<9} {s['method'][:30]:<30}{score}{msg}")
    for phase, q in mine["quota"].items():
        nxt = f", next slot {q['next_slot_at']}" if q["next_slot_at"] else ""
        click.echo(f"quota {phase}: {q['remaining']} now ({q['per_day_left']} in 24 h, {q['total_left']} in total, "
                   f"{q['in_flight']} in flight){nxt}")  # fmt: skip


COMMANDS: list[click.Command] = [leaderboard, submit, submissions]
