"""The benchmark server under load: T teams upload F files each, all at once, while R clients read the board;
on SQLite and on PostgreSQL, with 1 and 2 scoring workers.

Run: .venv/bin/python -m benchmarks.bench_server_load [--teams 20] [--files 10] [--readers 50] [--think-s 0.5]
     [--workers 1 2] [--databases sqlite postgresql] [--dataset D] [--no-followahead]

Loopback only, and bounded: each run ends when every accepted file is scored (or after --timeout-s, which fails
it). Simulates a small dataset (2 buildings x 2 sequences x 1 minute, seed 3) unless --dataset names one with a
`default` split; its test set is the phase `bench` (every window, public and private halves, and the follow-ahead
task unless --no-followahead). Each team may make `per_day` = 7 submissions in 24 hours (total 8, in flight
unlimited), so of its 10 files exactly 7 are accepted and 3 refused with 429, whatever the interleaving.
PostgreSQL is a throw-away cluster made by the server tests' helper
(tests/leaderboard/postgres.py: `initdb` into a temporary folder, a unix socket only).

What every run checks (the same checks as tests/leaderboard/test_load.py, on a smaller load): no 5xx answer;
each team's accepted count is exactly what its limits allow, every refusal a 429 naming the limit, and the
database holds exactly the accepted submissions; every accepted one is scored exactly once (one result, one
`scored` event). What it prints, per database and worker count: upload latency p50 / p95 (every upload, accepted
or refused), board latency p50 / p95 while the uploads and the scoring run (each reader GETs the JSON board, then
waits --think-s), and scoring throughput: scored submissions per minute between the first and the last `scored`
event. Client and server share the machine's cores.
"""

import argparse
import contextlib
import os
import random
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import httpx
from sqlalchemy import func, select

from realim.benchmark.prediction import write_prediction
from realim.benchmark.protocol import load_protocol
from realim.format.dataset import open_dataset
from realim.leaderboard.admin import add_team, add_token
from realim.leaderboard.config import Limits, PhaseConfig, site_config
from realim.leaderboard.db import Database
from realim.leaderboard.models import Event, Phase, Result, Scope, State, Submission, Team
from realim.leaderboard.server import spawn
from realim.leaderboard.site import Site, init_site
from realim.models.baselines import predict_baseline
from realim.sim.synth import SynthConfig, synth_canonical

PHASE = "bench"
LIMITS = Limits(per_day=7, total=8, in_flight=1_000)  # in flight never binds: the accepted count is exact
BENCH_DATA = SynthConfig(buildings=2, sequences_per_building=2, minutes=1.0, seed=3, actors=2)


@dataclass(frozen=True)
class Upload:
    """One upload's answer as its client saw it."""

    team: str
    status: int
    detail: str
    submission: int | None
    latency_s: float


@dataclass
class LoadRun:
    """What the clients of one run saw."""

    uploads: list[Upload] = field(default_factory=list)
    board_s: list[float] = field(default_factory=list)
    board_statuses: Counter[int] = field(default_factory=Counter)
    wall_s: float = 0.0


def make_site(root: Path, dataset: Path, teams: int, *, split: str = "default", database: str | None = None,
              limits: Limits = LIMITS, followahead: bool = True) -> tuple[Site, dict[str, str]]:  # fmt: skip
    """A site whose one phase `bench` scores the split's test set (halves; and the follow-ahead task unless
    `followahead` is False), and `teams` teams with a token each."""
    phase = PhaseConfig(name=PHASE, split=split, hidden=False, private_share=0.5, limits=limits,
                        followahead=followahead)  # fmt: skip
    site = init_site(root, site_config(dataset, title="Load", phases=(phase,), database=database))
    db = site.database()
    tokens = {}
    for k in range(teams):
        name = f"team {k:02d}"
        add_team(db, name)
        tokens[name] = add_token(db, site.secret, name, Scope.PARTICIPANT)
    db.dispose()
    return site, tokens


def variants(dataset: Path, out: Path, count: int, *, split: str = "default") -> list[Path]:
    """`count` prediction files of the split's test set: the same constant-velocity forecast, other bytes."""
    pred = predict_baseline("cv", open_dataset(dataset), split, "test", load_protocol("realim-v1"))
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for k in range(count):
        path = out / f"cv-{k}.npz"
        if not path.exists():
            write_prediction(path, replace(pred, metadata={**pred.metadata, "description": f"load variant {k}"}))
        files.append(path)
    return files


def _upload(url: str, team: str, token: str, path: Path) -> Upload:
    t0 = time.perf_counter()
    with httpx.Client(base_url=url, timeout=300) as c:
        headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/octet-stream"}
        r = c.post(f"/api/v1/phases/{PHASE}/submissions", content=path.read_bytes(), headers=headers)
    latency = time.perf_counter() - t0
    body = r.json() if r.headers.get("content-type", "").startswith("application/json") else {}
    return Upload(team=team, status=r.status_code, detail=str(body.get("detail", "")),
                  submission=body.get("submission"), latency_s=latency)  # fmt: skip


def _read_boards(url: str, think_s: float, stop: threading.Event, run: LoadRun, lock: threading.Lock) -> None:
    with httpx.Client(base_url=url, timeout=300) as c:
        while not stop.is_set():
            t0 = time.perf_counter()
            status = c.get(f"/api/v1/phases/{PHASE}/board").status_code
            latency = time.perf_counter() - t0
            with lock:
                run.board_s.append(latency)
                run.board_statuses[status] += 1
            stop.wait(think_s)


def _drained(url: str) -> bool:
    queue = httpx.get(f"{url}/api/v1/status", timeout=60).json()["queue"]
    return bool(queue["queued"] == 0 and queue["running"] == 0)


def drive(url: str, tokens: dict[str, str], files: list[Path], *, per_team: int, readers: int, think_s: float,
          timeout_s: float, seed: int = 0) -> LoadRun:  # fmt: skip
    """Every team uploads `per_team` files (its own slice of `files`), all at once and interleaved, while `readers`
    clients read the board; returns when the queue is empty (every accepted file scored).

    Raises:
        TimeoutError: the queue did not drain within `timeout_s`.
    """
    jobs = [(team, token, files[i * per_team + k]) for i, (team, token) in enumerate(tokens.items())
            for k in range(per_team)]  # fmt: skip
    random.Random(seed).shuffle(jobs)
    run, lock, stop = LoadRun(), threading.Lock(), threading.Event()
    reading = [threading.Thread(target=_read_boards, args=(url, think_s, stop, run, lock)) for _ in range(readers)]
    t0 = time.perf_counter()
    for t in reading:
        t.start()
    try:
        with ThreadPoolExecutor(max_workers=len(jobs)) as pool:  # every upload in flight at once
            run.uploads = list(pool.map(lambda job: _upload(url, *job), jobs))
        deadline = time.monotonic() + timeout_s
        while not _drained(url):
            if time.monotonic() > deadline:
                msg = f"the queue did not drain within {timeout_s:.0f} s"
                raise TimeoutError(msg)
            time.sleep(0.2)
    finally:
        stop.set()
        for t in reading:
            t.join()
    run.wall_s = time.perf_counter() - t0
    return run


def check(run: LoadRun, db: Database, limits: Limits, per_team: int) -> list[str]:
    """The load's correctness: what is wrong (empty when nothing is).

    No 5xx; each team's accepted count exactly what its limits allow (they must not depend on timing: in_flight
    at least `per_team`), every refusal a 429 naming the limit; the database holds exactly the accepted
    submissions; each is scored, with exactly one result and one `scored` event.

    Raises:
        ValueError: `limits.in_flight` below `per_team` (the expected count would not be exact).
    """
    if limits.in_flight < per_team:
        msg = f"in_flight {limits.in_flight} < {per_team} files per team: the accepted count would depend on timing"
        raise ValueError(msg)
    problems = [f"{u.team}: upload answered {u.status} {u.detail}" for u in run.uploads if u.status >= 500]
    problems += [f"board answered {s} x{n}" for s, n in run.board_statuses.items() if s >= 500]
    allowed = min(per_team, limits.per_day, limits.total)
    accepted: dict[str, set[int]] = defaultdict(set)
    for u in run.uploads:
        if u.status == 202 and u.submission is not None:
            accepted[u.team].add(u.submission)
        elif u.status != 429 or not u.detail.startswith("over the limit: "):
            problems.append(f"{u.team}: upload answered {u.status} {u.detail!r}, expected 202 or 429 over the limit")
    teams = {u.team for u in run.uploads}
    problems += [f"{t}: {len(accepted[t])} accepted, its limits allow exactly {allowed}" for t in sorted(teams)
                 if len(accepted[t]) != allowed]  # fmt: skip
    with db.session() as session:
        rows = session.execute(
            select(Team.name, Submission.id, Submission.state).join(Team, Team.id == Submission.team_id)
            .join(Phase, Phase.id == Submission.phase_id).where(Phase.name == PHASE)
        ).all()  # fmt: skip
        stored: dict[str, set[int]] = defaultdict(set)
        for team, sid, state in rows:
            stored[team].add(sid)
            if state != State.SCORED.value:
                problems.append(f"submission {sid} of {team} is {state}, not scored")
        ids = [sid for _, sid, _ in rows]
        results = Counter(session.scalars(select(Result.submission_id).where(Result.submission_id.in_(ids))))
        scored = Counter(session.scalars(select(Event.submission_id).where(
            Event.submission_id.in_(ids), Event.state == State.SCORED.value)))  # fmt: skip
    problems += [f"{t}: the database holds {sorted(stored[t])}, the clients were given {sorted(accepted[t])}"
                 for t in sorted(teams) if stored[t] != accepted[t]]  # fmt: skip
    problems += [f"submission {sid}: {results[sid]} results, {scored[sid]} scored events (want 1 and 1)"
                 for sid in ids if results[sid] != 1 or scored[sid] != 1]  # fmt: skip
    return problems


def scored_per_minute(db: Database) -> float:
    """Submissions scored per minute between the phase's first and last `scored` event (nan with fewer than 2)."""
    with db.session() as session:
        at = list(session.scalars(select(Event.at).join(Submission, Submission.id == Event.submission_id)
                                  .join(Phase, Phase.id == Submission.phase_id)
                                  .where(Phase.name == PHASE, Event.state == State.SCORED.value)
                                  .order_by(Event.at)))  # fmt: skip
        count = session.scalar(select(func.count()).select_from(Submission)) or 0
    if len(at) < 2 or count < 2:
        return float("nan")
    return float((len(at) - 1) / (at[-1] - at[0]).total_seconds() * 60.0)


def cpu_s(pid: int) -> float:
    """CPU time (user + system) a process has used so far, seconds (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _p(values: list[float], q: float) -> float:
    return sorted(values)[max(0, round(q * len(values)) - 1)] if values else float("nan")


@contextlib.contextmanager
def databases(names: list[str]) -> Iterator[dict[str, Callable[[Path], str | None]]]:
    """For each database name, a maker of a new empty database (None: the site's own SQLite file); PostgreSQL is
    one throw-away cluster for the whole benchmark, removed at the end."""
    makers: dict[str, Callable[[Path], str | None]] = {"sqlite": lambda _root: None}
    server = None
    if "postgresql" in names:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "leaderboard"))
        from postgres import start_postgres  # the server tests' cluster helper

        server = start_postgres()
        makers["postgresql"] = lambda _root: server.create_database()
    try:
        yield {name: makers[name] for name in names}
    finally:
        if server is not None:
            server.stop()


def _one(dataset: Path, root: Path, database: str | None, workers: int, args: argparse.Namespace) -> str:
    site, tokens = make_site(root / "site", dataset, args.teams, database=database, followahead=args.followahead)
    files = variants(dataset, root.parent / "files", args.teams * args.files)
    served = spawn(site.root, workers=workers, poll_s=0.05)
    cpu0 = cpu_s(served.process.pid)
    try:
        run = drive(served.url, tokens, files, per_team=args.files, readers=args.readers, think_s=args.think_s,
                    timeout_s=args.timeout_s)  # fmt: skip
        web_cpu = cpu_s(served.process.pid) - cpu0  # the web process alone (its workers are other processes)
    finally:
        served.stop()
    db = site.database()
    try:
        problems = check(run, db, LIMITS, args.files)
        rate = scored_per_minute(db)
    finally:
        db.dispose()
    if problems:
        log = (site.logs_dir / "server.log").read_text(encoding="utf-8", errors="replace").splitlines()
        errors = [line for line in log if "Error" in line or "error" in line][-10:]
        raise SystemExit("load check failed:\n" + "\n".join([*problems[:20], "server.log:", *errors]))
    up = [u.latency_s * 1e3 for u in run.uploads]
    board = [t * 1e3 for t in run.board_s]
    accepted = sum(u.status == 202 for u in run.uploads)
    return (f"{workers} worker(s): {accepted} accepted / {len(up) - accepted} refused (429), none lost or scored "
            f"twice, no 5xx; upload p50 {_p(up, 0.5):.0f} ms, p95 {_p(up, 0.95):.0f} ms; board p50 "
            f"{_p(board, 0.5):.0f} ms, p95 {_p(board, 0.95):.0f} ms ({len(board)} reads); scored {rate:.1f} per "
            f"minute; {run.wall_s:.0f} s in all, the web process's CPU {web_cpu:.1f} s "
            f"({web_cpu / (len(up) + len(board)) * 1e3:.1f} ms per request); load average "
            f"{os.getloadavg()[0]:.0f}")  # fmt: skip


def main() -> None:
    """Run the load on every database and worker count asked for; print one line each."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, help="a dataset with a `default` split (default: simulate one)")
    parser.add_argument("--teams", type=int, default=20)
    parser.add_argument("--files", type=int, default=10, help="uploads per team")
    parser.add_argument("--readers", type=int, default=50)
    parser.add_argument("--think-s", type=float, default=0.5, help="each reader's pause between two board reads")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--databases", nargs="+", choices=["sqlite", "postgresql"], default=["sqlite", "postgresql"])
    parser.add_argument("--timeout-s", type=float, default=1200.0)
    parser.add_argument("--no-followahead", dest="followahead", action="store_false",
                        help="score the forecasts only, not the follow-ahead task too")  # fmt: skip
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, databases(args.databases) as makers:
        root = Path(tmp)
        dataset = args.dataset or synth_canonical(root / "sim-im", BENCH_DATA, progress=False)
        sequences = len(open_dataset(dataset).sequence_ids)
        print(
            f"{args.teams} teams x {args.files} uploads, {args.readers} board readers (think {args.think_s} s), "
            f"per_day {LIMITS.per_day}, total {LIMITS.total}; dataset {dataset.name} ({sequences} sequences)"
        )
        for name, make in makers.items():
            for workers in args.workers:
                run_root = root / f"{name}-{workers}"
                run_root.mkdir()
                print(f"{name}, {_one(dataset, run_root, make(run_root), workers, args)}", flush=True)


if __name__ == "__main__":
    main()
