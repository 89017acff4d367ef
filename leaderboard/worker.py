"""A scoring worker: a process of its own that reaps, claims, scores under a heartbeat, and writes results.

Scoring runs here, never in the web process, so a slow score never blocks the API. Run as many as wanted
(`realim leaderboard worker SITE`); they share the database and the store.
"""

import os
import signal
import socket
import threading
import time
import traceback
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from types import FrameType

from sqlalchemy import delete

from realim.errors import SubmissionError
from realim.leaderboard.db import Database
from realim.leaderboard.models import Phase, Worker
from realim.leaderboard.queue import (
    Job,
    LeaseLost,
    claim,
    finish_error,
    finish_failed,
    finish_scored,
    heartbeat,
    queue_status,
    reap,
)
from realim.leaderboard.scoring import Scorer
from realim.leaderboard.site import Site
from realim.leaderboard.store import Store
from realim.leaderboard.verdicts import errors_path, save_errors

__all__ = ["Echo", "WorkerOptions", "run_worker", "wait_for_queue"]

Echo = Callable[[str], None]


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
            if not heartbeat(self.db, self.job, self.worker, self.lease_s):
                self.lost = True  # cancelled or reclaimed: the final write will be refused too
                return


def _process(site: Site, db: Database, scorer: Scorer, store: Store, job: Job, worker: str, echo: Echo) -> None:
    beat = _Beat(db, job, worker, site.config.lease_s)
    beat.start()
    try:
        with db.session() as session:
            phase = session.get_one(Phase, job.phase_id)
        path = store.path_of(job.sha256)
        try:
            if not path.is_file():
                msg = f"stored file {job.sha256} is missing from {store.root}"
                raise FileNotFoundError(msg)  # noqa: TRY301 (a system fault, handled with the others below)
            scored = scorer.score(path, phase)
        except SubmissionError as err:
            finish_failed(db, job, worker, str(err))
            echo(f"submission {job.submission_id}: failed: {err}")
            return
        except Exception as err:  # any other fault is the system's: retried, never the team's
            state = finish_error(db, job, worker, f"{type(err).__name__}: {err}", site.config.max_attempts)
            echo(f"submission {job.submission_id}: system error, now {state.value}:\n{traceback.format_exc()}")
            return
        for half, errors in scored.errors.items():  # before the result, so a board never lists a row without them
            save_errors(errors_path(store.root, job.phase_id, job.sha256, half), errors)
        finish_scored(db, job, worker, scored.result)
        echo(f"submission {job.submission_id}: scored (attempt {job.attempt})")
    except LeaseLost:
        echo(f"submission {job.submission_id}: lease lost (cancelled or reclaimed); result discarded")
    finally:
        beat.done.set()
        beat.join()


def run_worker(site: Site, options: WorkerOptions | None = None, echo: Echo = print) -> int:
    """Score jobs until stopped (SIGTERM, SIGINT), drained or `max_jobs` done.

    Returns:
        The number of jobs handled.
    """
    options = options or WorkerOptions()
    worker = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
    db = site.database()
    store = Store(site.store_dir)
    scorer = Scorer(site.config.dataset, site.secret)
    stop = threading.Event()

    def _stop(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop)
        signal.signal(signal.SIGINT, _stop)
    with db.session() as session:
        session.add(Worker(id=worker, host=socket.gethostname(), pid=os.getpid(), scored=0))
    echo(f"worker {worker} scoring jobs of {site.root}")
    handled = 0
    try:
        while not stop.is_set() and (options.max_jobs is None or handled < options.max_jobs):
            if options.parent_pid is not None and os.getppid() != options.parent_pid:
                echo(f"worker {worker}: its server (pid {options.parent_pid}) is gone; stopping")
                break
            for sub_id in reap(db, site.config.max_attempts):
                echo(f"submission {sub_id}: lease expired, back in the queue")
            job = claim(db, worker, site.config.lease_s)
            if job is None:
                if options.drain:
                    break
                stop.wait(options.poll_s)
                continue
            _process(site, db, scorer, store, job, worker, echo)
            handled += 1
    finally:
        with db.session() as session:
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
