"""Faults the server survives, with the real parts: worker and web processes killed with SIGKILL, a whole server
restarted, scores that hang or crash, SQLite writers holding the lock, stored files whose bytes changed.

Nothing is mocked. A stored file is made to hang its reader by putting a FIFO in its place (a read of it blocks
as one of a shared file system that stopped answering does); the test opens the FIFO's other end, which returns
only once the scorer has opened the file, so "in the middle of a score" is a fact, not a sleep. Each test makes
its own site (lease 1 s) on SQLite or PostgreSQL and its own processes, and kills only those.
"""

import asyncio
import contextlib
import http.client
import os
import re
import signal
import sqlite3
import stat
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import func, select

from realim.benchmark.prediction import write_prediction
from realim.benchmark.protocol import load_protocol
from realim.format.dataset import open_dataset
from realim.io import save_json
from realim.leaderboard.admin import add_team, add_token, overview, phase_by_name
from realim.leaderboard.config import (
    DEFAULT_SCORE_TIMEOUT_S,
    Limits,
    PhaseConfig,
    SiteError,
    load_site_config,
    site_config,
)
from realim.leaderboard.db import Database, DatabaseBusyError, upgrade
from realim.leaderboard.intake import accept
from realim.leaderboard.limits import quota
from realim.leaderboard.models import Event, Phase, Result, Scope, State, Submission, Team, utcnow
from realim.leaderboard.queue import DAMAGED, queue_status
from realim.leaderboard.scoring import Scorer
from realim.leaderboard.server import create_app
from realim.leaderboard.site import Site, init_site
from realim.leaderboard.store import Store
from realim.models.baselines import predict_baseline

PHASE = "open"
UPLOAD = f"/api/v1/phases/{PHASE}/submissions"
WAIT_S = 40.0  # the longest any test waits for a state (a loaded shared machine); a pass takes a few seconds


@dataclass(frozen=True)
class Files:
    """Prediction files of the fault sites' phase: the same forecast, other bytes (each its own submission)."""

    split: Path
    paths: tuple[Path, ...]


@pytest.fixture(scope="module")
def files(sim_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Files:
    folder = tmp_path_factory.mktemp("fault-files")
    ids = open_dataset(sim_dataset).sequence_ids
    split = folder / "split.json"
    save_json(split, {"format": "realim-split", "format_version": 1, "name": "faults", "description": "faults",
                      "sets": {"train": [ids[2]], "val": [ids[1]], "test": [ids[0], ids[3]]}})  # fmt: skip
    pred = predict_baseline("cv", open_dataset(sim_dataset), str(split), "val", load_protocol("realim-v1"))
    paths = []
    for i in range(5):
        path = folder / f"cv-{i}.npz"
        write_prediction(path, replace(pred, metadata={**pred.metadata, "description": f"copy {i}"}))
        paths.append(path)
    return Files(split=split, paths=tuple(paths))


@dataclass
class FaultSite:
    """A site of one test, its database, and its team's token."""

    site: Site
    db: Database
    token: str
    team_id: int
    procs: list[subprocess.Popen[bytes]]

    @property
    def store(self) -> Store:
        """The site's upload store (opening it sweeps leftovers, as a starting process does)."""
        return Store(self.site.store_dir)

    def phase(self) -> Phase:
        """The site's one phase."""
        with self.db.session() as session:
            return phase_by_name(session, PHASE)

    def submit(self, path: Path) -> int:
        """Submit a file through the intake (what the upload route calls); returns the submission id."""
        phase = self.phase()
        phase_set = Scorer(self.site.config.dataset, self.site.secret).phase_set(phase)
        with self.store.receive_file(path) as incoming:
            return accept(self.db, self.store, phase, phase_set, self.team_id, incoming).submission_id

    def sub(self, sid: int) -> Submission:
        """A submission row, as it stands."""
        with self.db.session() as session:
            return session.get_one(Submission, sid)

    def events(self, sid: int) -> list[tuple[str, str, str]]:
        """A submission's history: (state, message, worker) in order."""
        with self.db.session() as session:
            rows = session.scalars(select(Event).where(Event.submission_id == sid).order_by(Event.id))
            return [(e.state, e.message, e.worker) for e in rows]

    def results(self, sid: int) -> list[Result]:
        """Every result row of a submission."""
        with self.db.session() as session:
            return list(session.scalars(select(Result).where(Result.submission_id == sid)))

    def wait_state(self, sid: int, *states: State, timeout_s: float = WAIT_S) -> Submission:
        """Wait until a submission is in one of `states`."""
        deadline = time.monotonic() + timeout_s
        while (sub := self.sub(sid)).state not in states:
            assert time.monotonic() < deadline, f"submission {sid} is {sub.state}, not {states}: {self.events(sid)}"
            time.sleep(0.05)
        return sub

    def start(self, *args: str, log: str) -> subprocess.Popen[bytes]:
        """Start `realim leaderboard ARGS SITE` in a session of its own, logging to SITE/logs/LOG."""
        with (self.site.logs_dir / log).open("ab") as out:
            proc = subprocess.Popen([sys.executable, "-m", "realim", "leaderboard", args[0], str(self.site.root),
                                     *args[1:]], stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True)  # fmt: skip
        self.procs.append(proc)
        return proc

    def worker(self) -> subprocess.Popen[bytes]:
        """A worker process polling every 0.05 s."""
        return self.start("worker", "--poll", "0.05", log=f"worker-{len(self.procs)}.log")

    def serve(self, workers: int) -> tuple[subprocess.Popen[bytes], str]:
        """`realim leaderboard serve` on a free port with its workers; returns it and its URL once it answers."""
        log = f"serve-{len(self.procs)}.log"
        proc = self.start("serve", "--port", "0", "--workers", str(workers), "--poll", "0.05", log=log)
        deadline = time.monotonic() + WAIT_S
        while not (m := re.search(r"at (http://127\.0\.0\.1:\d+)/", (self.site.logs_dir / log).read_text())):
            assert proc.poll() is None and time.monotonic() < deadline, (self.site.logs_dir / log).read_text()
            time.sleep(0.05)
        url = m.group(1)
        while True:
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(f"{url}/api/v1/status", timeout=5).status_code == 200:
                    return proc, url
            assert time.monotonic() < deadline, "the server did not answer"
            time.sleep(0.05)


def _kill_group(proc: subprocess.Popen[bytes]) -> None:
    """SIGKILL a process and everything in its session (a server and its workers and their scorers)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _new_site(sim_dataset: Path, files: Files, root: Path, database: str | None, **config: Any) -> FaultSite:
    """A site with one phase (every window of the val set, no follow-ahead board), lease 1 s, two attempts."""
    phase = PhaseConfig(name=PHASE, split=str(files.split), set_name="val", hidden=False, private_share=0.0,
                        followahead=False, limits=Limits(per_day=20, total=50, in_flight=20))  # fmt: skip
    options: dict[str, Any] = {"lease_s": 1.0, "max_attempts": 2, **config}
    site = init_site(root, site_config(sim_dataset, phases=(phase,), database=database, **options))
    db = site.database()
    team = add_team(db, "team")
    token = add_token(db, site.secret, "team", Scope.PARTICIPANT)
    return FaultSite(site=site, db=db, token=token, team_id=team.id, procs=[])


def _close(fs: FaultSite) -> None:
    for proc in fs.procs:
        _kill_group(proc)
    fs.db.dispose()


@pytest.fixture
def make_site(sim_dataset: Path, files: Files, database_url: str, tmp_path: Path) -> Iterator[Callable[..., FaultSite]]:
    made: list[FaultSite] = []

    def make(**config: Any) -> FaultSite:
        made.append(_new_site(sim_dataset, files, tmp_path / "site", database_url, **config))
        return made[-1]

    yield make
    for fs in made:
        _close(fs)


def _alive(pid: int) -> bool:
    """Whether a process runs (a zombie, dead but not yet reaped, does not)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return False
    return fields[0] != "Z"


def _children(pid: int) -> list[int]:
    """The pids of a process's children (from /proc)."""
    kids = []
    for entry in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, IndexError):
            if int(entry.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(entry.parent.name))
    return kids


class Fifo:
    """A stored file replaced by a FIFO: whoever opens it to read waits (as on a hung shared file system)."""

    def __init__(self, store: Store, sha256: str) -> None:
        self.path = store.path_of(sha256)
        self.real = self.path.with_suffix(".real")
        self.path.replace(self.real)
        os.mkfifo(self.path)
        self.fd: int | None = None

    def wait_reader(self, timeout_s: float = WAIT_S) -> None:
        """Return once a scorer has opened the file (opening the write end succeeds only then)."""
        deadline = time.monotonic() + timeout_s
        while self.fd is None:
            try:
                self.fd = os.open(self.path, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:  # ENXIO: no reader yet
                assert time.monotonic() < deadline, "no scorer opened the stored file"
                time.sleep(0.02)

    def restore(self) -> None:
        """Put the real file back in place (a reader that has the FIFO open keeps waiting on it)."""
        self.real.replace(self.path)

    def release(self) -> None:
        """Close the write end (call once the reader is dead: a live one would read a short, empty file)."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def _scorer_of(worker_pid: int) -> int:
    """The pid of a worker's scoring process: the one child of the worker's fork server."""
    servers = [k for k in _children(worker_pid) if b"forkserver" in Path(f"/proc/{k}/cmdline").read_bytes()]
    assert len(servers) == 1, f"worker {worker_pid} has fork servers {servers}"
    kids = [k for k in _children(servers[0]) if _alive(k)]
    assert len(kids) == 1, f"the fork server of worker {worker_pid} has children {kids}"
    return kids[0]


def _worker_of(fs: FaultSite, sid: int) -> int:
    """The pid of the worker that holds a running submission's lease (from its id: host:pid:tag)."""
    owner = fs.wait_state(sid, State.RUNNING).lease_owner
    assert owner is not None
    return int(owner.split(":")[1])


def _expected_record(fs: FaultSite, path: Path) -> dict[str, Any]:
    """The file's record scored here, independently of the server (what its one result must hold)."""
    return dict(Scorer(fs.site.config.dataset, fs.site.secret).score(path, fs.phase()).result.record)


def _scored_once(fs: FaultSite, sid: int, path: Path) -> Result:
    """Assert a submission is scored with exactly one result, the current one, holding the file's figures."""
    sub = fs.wait_state(sid, State.SCORED)
    (res,) = fs.results(sid)
    assert sub.result_id == res.id
    assert res.record == _expected_record(fs, path)
    return res


def test_a_worker_killed_mid_score_loses_its_lease_and_another_scores_the_job(
    make_site: Callable[..., FaultSite], files: Files
) -> None:
    fs = make_site()
    sid = fs.submit(files.paths[0])
    fifo = Fifo(fs.store, fs.sub(sid).sha256)
    first = fs.worker()
    fifo.wait_reader()  # the first worker's scorer is reading the stored file: mid-score
    assert _worker_of(fs, sid) == first.pid
    scorer = _scorer_of(first.pid)
    second = fs.worker()
    fifo.restore()
    first.send_signal(signal.SIGKILL)
    first.wait()
    fifo.release()
    deadline = time.monotonic() + 5
    while _alive(scorer):  # the kernel kills the scorer with its worker (PR_SET_PDEATHSIG)
        assert time.monotonic() < deadline, "the dead worker's scorer still runs"
        time.sleep(0.02)
    res = _scored_once(fs, sid, files.paths[0])
    assert res.worker.split(":")[1] == str(second.pid)
    history = fs.events(sid)
    assert [state for state, _, _ in history] == ["queued", "running", "queued", "running", "scored"]
    assert history[1][2].split(":")[1] == str(first.pid) and history[3][2].split(":")[1] == str(second.pid)
    assert history[2][2] == "reaper" and "stopped answering (lease expired, attempt 1 of 2)" in history[2][1]


def _stream_part(url: str, token: str, body: bytes, sent: int, key: str) -> http.client.HTTPConnection:
    """Start an upload of `body` (its full length announced) and send only its first `sent` bytes."""
    host, port = url.removeprefix("http://").split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=30)
    conn.putrequest("POST", UPLOAD)
    for name, value in (("Authorization", f"Bearer {token}"), ("Content-Type", "application/octet-stream"),
                        ("Content-Length", str(len(body))), ("Idempotency-Key", key)):  # fmt: skip
        conn.putheader(name, value)
    conn.endheaders()
    conn.send(body[:sent])
    return conn


def _post(url: str, token: str, body: bytes, key: str) -> httpx.Response:
    headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/octet-stream", "Idempotency-Key": key}
    return httpx.post(url + UPLOAD, content=body, headers=headers, timeout=60)


def _used(fs: FaultSite) -> tuple[int, int]:
    """Rows of the site, and the team's submissions counted against its quota."""
    with fs.db.session() as session:
        rows = session.scalar(select(func.count()).select_from(Submission)) or 0
        q = quota(session, phase_by_name(session, PHASE), fs.team_id, utcnow())
    return rows, q.remaining


def test_a_web_process_killed_mid_upload_stores_nothing_and_the_retry_counts_once(
    make_site: Callable[..., FaultSite], files: Files
) -> None:
    fs = make_site()
    before = _used(fs)
    body = files.paths[0].read_bytes()
    server, url = fs.serve(workers=0)
    conn = _stream_part(url, fs.token, body, len(body) // 2, key="retry-1")
    incoming = fs.site.store_dir / "incoming"
    deadline = time.monotonic() + WAIT_S
    while not [p for p in incoming.glob("*.part") if p.stat().st_size > 0]:  # the server is writing the upload
        assert time.monotonic() < deadline, "the upload never reached the store"
        time.sleep(0.02)
    _kill_group(server)
    conn.close()
    assert [p.name for p in incoming.glob("*.part")]  # the killed process left its partial file behind
    assert fs.store.stored() == []
    assert _used(fs) == before  # no row, no quota spent
    server, url = fs.serve(workers=0)  # a new web process: its store sweeps the dead one's leftovers
    assert list(incoming.iterdir()) == []
    first = _post(url, fs.token, body, key="retry-1")
    assert first.status_code == 202, first.text
    again = _post(url, fs.token, body, key="retry-1")
    assert again.status_code == 200 and again.json()["replayed"], again.text
    assert again.json()["submission"] == first.json()["submission"]
    assert _used(fs) == (before[0] + 1, before[1] - 1)
    assert len(fs.store.stored()) == 1


def test_a_whole_server_killed_with_jobs_queued_and_running_finishes_them_after_restart(
    make_site: Callable[..., FaultSite], files: Files
) -> None:
    fs = make_site()
    sids = [fs.submit(path) for path in files.paths[:4]]  # queued while no worker runs
    fifo = Fifo(fs.store, fs.sub(sids[0]).sha256)
    whole, _ = fs.serve(workers=1)
    fifo.wait_reader()  # its worker is scoring the first job; the other three are queued
    assert [fs.sub(s).state for s in sids] == ["running", "queued", "queued", "queued"]
    fifo.restore()
    _kill_group(whole)  # web, worker and scorer at once
    fifo.release()
    fs.serve(workers=1)
    for sid, path in zip(sids, files.paths, strict=False):
        _scored_once(fs, sid, path)
    assert [s for s, _, _ in fs.events(sids[0])] == ["queued", "running", "queued", "running", "scored"]
    assert all([s for s, _, _ in fs.events(sid)] == ["queued", "running", "scored"] for sid in sids[1:])


def test_a_hanging_and_a_crashing_score_are_ended_retried_marked_error_and_the_queue_moves_on(
    make_site: Callable[..., FaultSite], files: Files
) -> None:
    fs = make_site(score_timeout_s=1.0)
    hang, crash, good = (fs.submit(p) for p in files.paths[:3])
    Fifo(fs.store, fs.sub(hang).sha256)  # nobody ever writes: a read that never returns
    broken = fs.store.path_of(fs.sub(crash).sha256)
    broken.unlink()
    broken.mkdir()  # reading it raises IsADirectoryError in the scorer: a system fault
    fs.worker()
    _scored_once(fs, good, files.paths[2])
    for sid, words in ((hang, "scoring took longer than the 1 s limit (score_timeout_s in site.yaml); ended"),
                       (crash, "IsADirectoryError")):  # fmt: skip
        sub = fs.wait_state(sid, State.ERROR)
        assert sub.attempts == 2 and sub.result_id is None and fs.results(sid) == []
        assert sub.message.startswith("attempt 2 of 2: ") and words in sub.message
        history = fs.events(sid)
        assert [s for s, _, _ in history] == ["queued", "running", "queued", "running", "error"]
        assert history[2][1].startswith("attempt 1 of 2: ") and words in history[2][1]
    assert fs.sub(good).updated_at > max(fs.sub(hang).updated_at, fs.sub(crash).updated_at)  # scored after both ended


def test_a_scoring_process_that_dies_is_replaced_and_the_job_scored_on_its_retry(
    make_site: Callable[..., FaultSite], files: Files
) -> None:
    fs = make_site()
    sid = fs.submit(files.paths[0])
    fifo = Fifo(fs.store, fs.sub(sid).sha256)
    worker = fs.worker()
    fifo.wait_reader()
    scorer = _scorer_of(worker.pid)
    fifo.restore()
    os.kill(scorer, signal.SIGKILL)  # as the OOM killer would
    while _alive(scorer):
        time.sleep(0.01)
    fifo.release()
    _scored_once(fs, sid, files.paths[0])
    messages = [m for s, m, _ in fs.events(sid) if s == "queued"]
    assert messages[-1] == "attempt 1 of 2: the scoring process died (killed by signal 9)"
    assert worker.poll() is None and _scorer_of(worker.pid) != scorer  # the worker lives on with a new scorer


def test_a_stored_file_whose_bytes_changed_is_marked_error_at_once_reported_and_mended_by_a_reupload(
    make_site: Callable[..., FaultSite], files: Files
) -> None:
    fs = make_site()
    bad, good = fs.submit(files.paths[0]), fs.submit(files.paths[1])
    path = fs.store.path_of(fs.sub(bad).sha256)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped bit-pattern: bit rot, a bad restore
    damaged = path.with_suffix(".tmp")
    damaged.write_bytes(bytes(data))
    damaged.replace(path)
    fs.worker()
    _scored_once(fs, good, files.paths[1])
    sub = fs.wait_state(bad, State.ERROR)
    assert sub.attempts == 1  # never retried: trying again cannot mend it
    assert sub.message.startswith(f"{DAMAGED}: stored file {sub.sha256} is damaged: its bytes now hash to ")
    with fs.db.session() as session:
        assert queue_status(session, lease_s=1.0).damaged == 1
    view = overview(fs.db, lease_s=1.0)
    assert [(d["submission"], d["sha256"]) for d in view["damaged"]] == [(bad, sub.sha256)]
    assert view["queue"]["damaged"] == 1
    again = fs.submit(files.paths[0])  # the team uploads the same bytes again: the stored copy is replaced
    _scored_once(fs, again, files.paths[0])
    assert fs.store.intact(sub.sha256)


_HOLDER = """
import os, sqlite3, sys, time
conn = sqlite3.connect(sys.argv[1], isolation_level=None, timeout=60)
hold_s, rounds, release = float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
for _ in range(rounds):
    conn.execute("BEGIN IMMEDIATE")
    conn.execute("CREATE TABLE IF NOT EXISTS holder (at REAL)")
    conn.execute("INSERT INTO holder VALUES (?)", (time.time(),))
    print("held", flush=True)
    time.sleep(hold_s)
    while release and not os.path.exists(release):
        time.sleep(0.02)
    conn.execute("COMMIT")
    time.sleep(0.01)
"""


def _hold_lock(
    db_file: Path, hold_s: float, rounds: int = 1, *, wait: bool = True, release: Path | None = None
) -> subprocess.Popen[str]:
    """A real concurrent writer: another process that holds SQLite's write lock `hold_s` at a time (and then until
    the file `release` exists, if given), `rounds` times; returns once it first holds the lock, if `wait`."""
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(db_file), str(hold_s), str(rounds),
                             str(release or "")], stdout=subprocess.PIPE, text=True)  # fmt: skip
    if wait:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def _done(holder: subprocess.Popen[str]) -> int:
    """Wait for a lock holder to finish its rounds; its exit status (its pipe closed)."""
    holder.communicate(timeout=WAIT_S)
    return holder.returncode


def test_a_write_waits_out_a_lock_held_past_sqlites_busy_timeout_and_a_lock_held_too_long_is_one_line(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    url = f"sqlite:///{tmp_path / 'locked.db'}"
    db = Database(url, busy_timeout_ms=100, lock_wait_s=5.0)
    upgrade(db)
    holder = _hold_lock(tmp_path / "locked.db", hold_s=1.0)
    start = time.monotonic()
    with caplog.at_level("WARNING", logger="realim.leaderboard"), db.write_session() as session:
        session.add(Team(name="after the lock", hosted=False))
    assert time.monotonic() - start > 0.8  # it did wait for the other writer
    assert sum("database is locked" in r.getMessage() for r in caplog.records) >= 2  # retried past busy_timeout
    assert _done(holder) == 0
    impatient = Database(url, busy_timeout_ms=100, lock_wait_s=0.5)
    holder = _hold_lock(tmp_path / "locked.db", hold_s=3.0)
    busy = r"^the database stayed locked by another writer for \d+ s \(\d+ tries\); retry in a few seconds$"
    with pytest.raises(DatabaseBusyError, match=busy), impatient.write_session() as session:
        session.add(Team(name="never", hosted=False))
    assert _done(holder) == 0
    with db.session() as session:
        assert list(session.scalars(select(Team.name))) == ["after the lock"]
    db.dispose()
    impatient.dispose()


def test_requests_and_workers_succeed_while_other_writers_hold_the_sqlite_lock(
    sim_dataset: Path, files: Files, tmp_path: Path
) -> None:
    fs = _new_site(sim_dataset, files, tmp_path / "site", None, lease_s=2.0)
    site, token = fs.site, fs.token
    try:
        _, url = fs.serve(workers=1)
        db_file = site.root / "realim.db"
        release = tmp_path / "release"
        long = _hold_lock(db_file, hold_s=0.0, release=release)  # until the web process has retried past its wait
        busy = [_hold_lock(db_file, hold_s=0.3, rounds=15, wait=False) for _ in range(2)]  # and more writers
        with ThreadPoolExecutor(1) as pool:
            uploads = pool.submit(lambda: [_post(url, token, path.read_bytes(), key=f"locked-{i}")
                                           for i, path in enumerate(files.paths[:3])])  # fmt: skip
            deadline = time.monotonic() + WAIT_S
            while "database is locked: write lock try" not in (site.logs_dir / "server.log").read_text():
                assert time.monotonic() < deadline, "the upload never waited for the lock"
                time.sleep(0.05)
            release.touch()  # the upload waited past SQLite's 5 s busy timeout and is retrying: let the lock go
            answers = uploads.result(timeout=WAIT_S)
        with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=60) as c:
            answers += [c.get("/api/v1/submissions"), c.get(f"/api/v1/phases/{PHASE}/board")]
        assert [a.status_code for a in answers] == [202, 202, 202, 200, 200], [a.text for a in answers]
        for proc in (long, *busy):
            assert _done(proc) == 0
        for answer, path in zip(answers[:3], files.paths, strict=False):
            _scored_once(fs, answer.json()["submission"], path)
        with sqlite3.connect(db_file) as conn:
            assert conn.execute("SELECT count(*) FROM holder").fetchone()[0] == 31  # every other write went in too
    finally:
        _close(fs)


def test_a_store_sweeps_only_the_uploads_of_dead_processes(tmp_path: Path) -> None:
    store = Store(tmp_path / "store")
    with store.receive_file(Path(__file__)) as live_upload:
        dead = store.incoming / "0123.part"
        dead.write_bytes(b"half an upload")  # no process holds its lock: its writer died
        stale = store.incoming / "4567.new"
        stale.write_bytes(b"")
        os.utime(stale, (time.time() - 7200, time.time() - 7200))
        fresh = store.incoming / "89ab.new"
        fresh.write_bytes(b"")  # another process between creating and locking its file
        planted = store.incoming / "cdef.part"
        planted.symlink_to(tmp_path / "secret")  # nothing a store writes: never opened through, never removed
        (tmp_path / "secret").write_bytes(b"kept")
        again = Store(tmp_path / "store")
        assert again.swept == 2
        names = sorted(p.name for p in store.incoming.iterdir())
        assert names == sorted([live_upload.path.name, fresh.name, planted.name])
        assert (tmp_path / "secret").read_bytes() == b"kept"
        assert stat.S_ISREG(live_upload.path.stat().st_mode)


def test_the_scoring_time_limit_is_read_from_site_yaml_and_checked(tmp_path: Path) -> None:
    path = tmp_path / "site.yaml"
    path.write_text(f"dataset: {tmp_path}\nscore_timeout_s: 90\n")
    assert load_site_config(path).score_timeout_s == 90.0
    assert site_config(tmp_path).score_timeout_s == DEFAULT_SCORE_TIMEOUT_S == 600.0
    path.write_text(f"dataset: {tmp_path}\nscore_timeout_s: 0.5\n")
    with pytest.raises(SiteError, match=r"site\.yaml: score_timeout_s must be >= 1 s, got 0\.5$"):
        load_site_config(path)
    path.write_text(f"dataset: {tmp_path}\nscore_timeout_s: soon\n")
    with pytest.raises(SiteError, match=r"site\.yaml\.score_timeout_s: expected"):
        load_site_config(path)


def test_an_upload_that_cannot_get_the_write_lock_in_time_is_a_503_with_retry_after_and_leaves_nothing(
    sim_dataset: Path, files: Files, tmp_path: Path
) -> None:
    fs = _new_site(sim_dataset, files, tmp_path / "site", None)
    try:
        app = create_app(fs.site)
        app.state.ctx.db = Database(fs.site.database_url, busy_timeout_ms=100, lock_wait_s=0.5)  # the waits, shortened
        body = files.paths[0].read_bytes()
        headers = {"Authorization": f"Bearer {fs.token}", "Content-Type": "application/octet-stream"}

        def post() -> httpx.Response:
            async def go() -> httpx.Response:
                async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://site") as c:
                    return await c.post(UPLOAD, content=body, headers=headers)

            return asyncio.run(go())

        holder = _hold_lock(fs.site.root / "realim.db", hold_s=3.0)
        refused = post()
        assert refused.status_code == 503 and refused.headers["retry-after"] == "5", refused.text
        assert refused.json()["detail"].startswith("the database stayed locked by another writer for ")
        assert fs.store.stored() == [] and _used(fs) == (0, 20)  # nothing stored, no row, no quota spent
        assert _done(holder) == 0
        assert post().status_code == 202  # the retry, once the lock is free
        app.state.ctx.db.dispose()
    finally:
        _close(fs)
