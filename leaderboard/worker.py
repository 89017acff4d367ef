"""A scoring worker: a process of its own that reaps, claims, scores under a heartbeat and a time limit, and writes
results.

Scoring runs here, never in the web process, so a slow score never blocks the API. Run as many as wanted
(`realim leaderboard worker SITE`); they share the database and the store.

Each score runs in a child process of the worker (`ScoringProcess`: one process, kept between jobs so each
phase's truth is loaded once, as in the worker itself before), which first checks the stored file's sha256 and
then scores it. The worker waits for it at most the site's `score_timeout_s`; a child over the limit is killed
(SIGKILL) and replaced, and the job counts as a system error: queued again, then `error` after `max_attempts`.
A child that dies (the OOM killer, a crash in native code) is the same system error. The child dies with the
worker (Linux: `PR_SET_PDEATHSIG`), so a worker killed mid-score leaves no scorer running; its lease expires and
another worker scores the job.
"""

import contextlib
import ctypes
import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import signal
import socket
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path
from types import FrameType
from typing import Final

from sqlalchemy import delete
from sqlalchemy.exc import SQLAlchemyError

from realim.errors import SubmissionError
from realim.leaderboard.db import Database, DatabaseBusyError
from realim.leaderboard.models import Phase, Worker
from realim.leaderboard.queue import (
    Job,
    LeaseLost,
    claim,
    finish_damaged,
    finish_error,
    finish_failed,
    finish_scored,
    heartbeat,
    queue_status,
    reap,
)
from realim.leaderboard.scoring import Scored, Scorer
from realim.leaderboard.site import Site
from realim.leaderboard.store import Damaged, Store
from realim.leaderboard.verdicts import errors_path, save_errors

__all__ = ["Echo", "Outcome", "Reply", "ScoringProcess", "WorkerOptions", "run_worker", "wait_for_queue"]

Echo = Callable[[str], None]
_PR_SET_PDEATHSIG: Final = 1  # linux/prctl.h
_READY: Final = "ready"  # the child's word that it started (its imports are not counted against the time limit)
_LOADED: Final = "loaded"  # the child's word that the phase's truth is loaded and the file's time starts
_START_S: Final = 120.0  # the longest a new scoring process may take to start (a fresh interpreter's imports)
_DB_RETRY_S: Final = (1.0, 30.0)  # the worker's pause after a database fault, first and longest (doubling)


@unique
class Outcome(StrEnum):
    """How one scoring in the child ended."""

    SCORED = "scored"  # the payload is the Scored
    FAILED = "failed"  # the file's fault: the validator's one line
    DAMAGED = "damaged"  # the stored file's bytes no longer match its sha256
    ERROR = "error"  # the system's fault: "Type: message", and the traceback for the log


@dataclass(frozen=True)
class Reply:
    """The child's answer to one job."""

    outcome: Outcome
    scored: Scored | None = None
    message: str = ""
    detail: str = ""


@dataclass(frozen=True)
class _Task:
    """One job as the child gets it: the stored file's sha256 and the phase (a detached row)."""

    sha256: str
    phase: Phase


def _die_with_parent() -> None:
    """Linux: have the kernel SIGKILL this process when its parent dies (even by SIGKILL); elsewhere nothing."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


def _error_reply(err: Exception) -> Reply:
    return Reply(Outcome.ERROR, message=f"{type(err).__name__}: {err}", detail=traceback.format_exc())


def _score_one(scorer: Scorer, store: Store, task: _Task) -> Reply:
    try:
        path = store.verify(task.sha256)  # before scoring: a damaged file is never scored
        scored = scorer.score(path, task.phase)
    except Damaged as err:
        return Reply(Outcome.DAMAGED, message=str(err))
    except SubmissionError as err:
        return Reply(Outcome.FAILED, message=str(err))
    except Exception as err:  # any other fault is the system's: retried, never the team's
        return _error_reply(err)
    return Reply(Outcome.SCORED, scored=scored)


def _child_main(conn: mpc.Connection, dataset: Path, key: bytes, store_root: Path) -> None:
    """The scoring child: for each task, load its phase's truth (once) and say so, then check and score the file;
    until the worker closes the pipe or dies."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the worker decides
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    scorer = Scorer(dataset, key)
    store = Store(store_root)
    conn.send(_READY)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        try:
            scorer.phase_set(task.phase)
        except Exception as err:  # the truth cannot be read: the system's fault
            conn.send(_error_reply(err))
            continue
        conn.send(_LOADED)
        conn.send(_score_one(scorer, store, task))


class ScoringProcess:
    """A persistent child process that scores one job at a time under a time limit; replaced after a kill.

    The child is started on first use by multiprocessing's fork server (a fresh interpreter, started once, that
    imports the scoring code and forks each new child: a replaced child starts in milliseconds and inherits none
    of the worker's threads or database connections). It keeps its Scorer, so a phase's truth is loaded once per
    child. Its start is not counted against the time limit. The fork server exits with the worker, and the child
    with it.
    """

    def __init__(self, dataset: Path, key: bytes, store_root: Path) -> None:
        """Remember how to start the child; nothing starts yet."""
        self.dataset, self.key, self.store_root = dataset, key, store_root
        self._ctx = mp.get_context("forkserver")
        self._ctx.set_forkserver_preload([__name__])
        self._proc: mp.process.BaseProcess | None = None
        self._conn: mpc.Connection | None = None
        self.started = 0

    @property
    def pid(self) -> int | None:
        """The child's pid (None before the first job or after a kill)."""
        return None if self._proc is None else self._proc.pid

    def _start(self) -> mpc.Connection:
        here, there = self._ctx.Pipe()
        proc = self._ctx.Process(target=_child_main, name="realim-scorer", daemon=True,
                                 args=(there, self.dataset, self.key, self.store_root))  # fmt: skip
        proc.start()
        there.close()
        self._proc, self._conn = proc, here
        self.started += 1
        try:
            ready = here.poll(_START_S) and here.recv() == _READY
        except (EOFError, OSError):  # it died starting
            ready = False
        if not ready:
            code = self._stop(kill=True)
            msg = f"the scoring process did not start within {_START_S:g} s (exit status {code})"
            raise ChildProcessError(msg)
        return here

    def score(self, sha256: str, phase: Phase, timeout_s: float) -> Reply:
        """Score a stored file of a phase in the child: its truth loaded within `timeout_s` (at once when the child
        has loaded it before), then the file checked and scored within `timeout_s`.

        Returns:
            The child's reply; a child over a limit, or one that died, gives an `ERROR` reply saying so.
        """
        proc = self._proc
        conn = self._conn if proc is not None and proc.is_alive() else None
        try:
            if conn is None:
                self.close()  # a child that died between jobs
                conn = self._start()
        except ChildProcessError as err:
            return Reply(Outcome.ERROR, message=str(err))
        try:
            conn.send(_Task(sha256=sha256, phase=phase))
            for step in (f"loading the truth of phase '{phase.name}'", "scoring"):
                if not conn.poll(timeout_s):
                    self._stop(kill=True)
                    msg = f"{step} took longer than the {timeout_s:g} s limit (score_timeout_s in site.yaml); ended"
                    return Reply(Outcome.ERROR, message=msg)
                reply: Reply | str = conn.recv()
                if isinstance(reply, Reply):
                    return reply
        except (EOFError, OSError):
            pass
        code = self._stop(kill=True)
        how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit status {code}"
        return Reply(Outcome.ERROR, message=f"the scoring process died ({how})")

    def _stop(self, *, kill: bool) -> int | None:
        """End the child (SIGKILL when `kill`, else a closed pipe and a short wait); returns its exit code."""
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        if conn is not None:
            conn.close()
        if proc is None:
            return None
        if not kill:
            proc.join(timeout=5.0)
        if proc.is_alive():
            proc.kill()
        proc.join()
        code = proc.exitcode
        proc.close()
        return code

    def close(self) -> None:
        """Stop the child (it finishes nothing: call between jobs)."""
        self._stop(kill=False)


@dataclass(frozen=True)
class WorkerOptions:
    """How a worker runs.

    Attributes:
        poll_s: wait between looks at an empty queue.
        drain: stop once the queue is empty (for seeding and batch re-scores).
        max_jobs: stop after this many jobs (None: never).
        parent_pid: stop when this process is gone (the `serve` that started the worker was killed).
    """

    poll_s: float = 1.0
    drain: bool = False
    max_jobs: int | None = None
    parent_pid: int | None = None


class _Beat(threading.Thread):
    """Extends the lease of the job being scored every lease/3 seconds until stopped."""

    def __init__(self, db: Database, job: Job, worker: str, lease_s: float) -> None:
        super().__init__(daemon=True)
        self.db, self.job, self.worker, self.lease_s = db, job, worker, lease_s
        self.done = threading.Event()
        self.lost = False

    def run(self) -> None:
        while not self.done.wait(self.lease_s / 3.0):
            try:
                held = heartbeat(self.db, self.job, self.worker, self.lease_s)
            except (SQLAlchemyError, DatabaseBusyError):  # the database is locked or away: the next beat tries again
                continue
            if not held:
                self.lost = True  # cancelled or reclaimed: the final write will be refused too
                return


def _process(site: Site, db: Database, scoring: ScoringProcess, store: Store, job: Job, worker: str,
             echo: Echo) -> None:  # fmt: skip
    beat = _Beat(db, job, worker, site.config.lease_s)
    beat.start()
    try:
        with db.session() as session:
            phase = session.get_one(Phase, job.phase_id)
        reply = scoring.score(job.sha256, phase, site.config.score_timeout_s)
        if reply.outcome is Outcome.FAILED:
            finish_failed(db, job, worker, reply.message)
            echo(f"submission {job.submission_id}: failed: {reply.message}")
        elif reply.outcome is Outcome.DAMAGED:
            finish_damaged(db, job, worker, reply.message)
            echo(f"submission {job.submission_id}: {reply.message}")
        elif reply.outcome is Outcome.ERROR or reply.scored is None:
            state = finish_error(db, job, worker, reply.message, site.config.max_attempts)
            echo(f"submission {job.submission_id}: system error, now {state.value}: {reply.message}\n{reply.detail}")
        else:
            for half, errors in reply.scored.errors.items():  # before the result: a board never lists a row without
                save_errors(errors_path(store.root, job.phase_id, job.sha256, half), errors)
            finish_scored(db, job, worker, reply.scored.result)
            echo(f"submission {job.submission_id}: scored (attempt {job.attempt})")
    except LeaseLost:
        echo(f"submission {job.submission_id}: lease lost (cancelled or reclaimed); result discarded")
    finally:
        beat.done.set()
        beat.join()


def run_worker(site: Site, options: WorkerOptions | None = None, echo: Echo = print) -> int:
    """Score jobs until stopped (SIGTERM, SIGINT), drained or `max_jobs` done.

    A database fault (SQLite locked past its wait, PostgreSQL restarting) is logged and waited out with back-off;
    a job it interrupted stays `running` until its lease expires and is then scored again.

    Returns:
        The number of jobs handled.
    """
    options = options or WorkerOptions()
    worker = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
    scoring = ScoringProcess(site.config.dataset, site.secret, site.store_dir)
    db = site.database()
    store = Store(site.store_dir)
    stop = threading.Event()

    def _stop(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop)
        signal.signal(signal.SIGINT, _stop)
    with db.write_session() as session:
        session.add(Worker(id=worker, host=socket.gethostname(), pid=os.getpid(), scored=0))
    echo(f"worker {worker} scoring jobs of {site.root}")
    handled = 0
    pause_s = _DB_RETRY_S[0]
    try:
        while not stop.is_set() and (options.max_jobs is None or handled < options.max_jobs):
            if options.parent_pid is not None and os.getppid() != options.parent_pid:
                echo(f"worker {worker}: its server (pid {options.parent_pid}) is gone; stopping")
                break
            try:
                for sub_id in reap(db, site.config.max_attempts):
                    echo(f"submission {sub_id}: lease expired, back in the queue")
                job = claim(db, worker, site.config.lease_s)
                if job is None:
                    if options.drain:
                        break
                    stop.wait(options.poll_s)
                    continue
                _process(site, db, scoring, store, job, worker, echo)
            except SQLAlchemyError as err:  # DatabaseBusyError is a SiteError, not an SQLAlchemyError: caught below
                echo(f"worker {worker}: database fault ({type(err).__name__}: {err}); trying again in {pause_s:g} s")
            except DatabaseBusyError as err:
                echo(f"worker {worker}: {err}; trying again in {pause_s:g} s")
            else:
                handled += 1
                pause_s = _DB_RETRY_S[0]
                continue
            stop.wait(pause_s)
            pause_s = min(2 * pause_s, _DB_RETRY_S[1])
    finally:
        scoring.close()
        with contextlib.suppress(SQLAlchemyError, DatabaseBusyError), db.write_session() as session:
            session.execute(delete(Worker).where(Worker.id == worker))
        db.dispose()
    echo(f"worker {worker} stopped after {handled} jobs")
    return handled


def wait_for_queue(db: Database, *, timeout_s: float, poll_s: float = 0.2) -> bool:
    """Wait until nothing is queued or running; False on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with db.session() as session:
            status = queue_status(session, lease_s=1.0)
        if status.queued == 0 and status.running == 0:
            return True
        time.sleep(poll_s)
    return False
