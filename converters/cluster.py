"""Many recordings converted on Dask distributed, one task each: a local cluster, or any Dask scheduler.

Each task converts one recording into an attempt folder of its own under a staging folder that every worker
sees at the same path (shared storage): `STAGING/<sequence id>/<random hex>/<sequence id>`. A task re-run after
its worker died (Dask reschedules the tasks of a lost worker, up to `distributed.scheduler.allowed-failures`
times) writes a fresh attempt, so a half-written or orphaned attempt never mixes with the one whose result the
client receives: the caller takes exactly that one per sequence id and discards the staging folder.
docs/convert.md ("Batch conversion on a Dask cluster") is the user guide.
"""

import contextlib
import importlib.metadata
import logging
import signal
import sys
import threading
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Final

from distributed import Client, Future, LocalCluster, as_completed
from distributed.scheduler import KilledWorker
from tqdm import tqdm

from realim import __version__
from realim.converters.batch import BatchJob, JobOutcome
from realim.converters.pipeline import convert_recording
from realim.errors import ConvertError, RealimError

__all__ = ["batch_client", "convert_attempt", "run_batch"]

CONNECT_TIMEOUT_S: Final = 10


def convert_attempt(job: BatchJob, staging: Path) -> Path:
    """The task: convert one recording into a fresh attempt folder under `staging` (runs on a worker).

    Returns:
        The sequence folder, `staging/<id>/<random hex>/<id>`.

    Raises:
        ConvertError: the recording cannot be converted (see `convert_recording`).
    """
    attempt = staging / job.sequence_id / uuid.uuid4().hex
    attempt.mkdir(parents=True)
    return convert_recording(job.bags, job.database, attempt / job.sequence_id, job.options)


@contextlib.contextmanager
def batch_client(scheduler: str | None, workers: int) -> Iterator[Client]:
    """A Dask client: of a scheduler at `scheduler`, or of a local cluster of `workers` processes.

    The local cluster's workers run one task at a time each (a conversion keeps about two cores busy on its
    own threads) and are stopped when the block ends, before the caller cleans up after an error.

    Raises:
        ConvertError: `scheduler` is no address or no scheduler answers there, or one of its workers lacks
            realim or runs another version of it.
    """
    if scheduler is None:
        with _sigint_ignored():
            cluster = LocalCluster(  # type: ignore[no-untyped-call]  # distributed leaves its constructors unannotated
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # any free port: never the warning that 8787 is taken
                silence_logs=logging.CRITICAL,  # outcomes are reported per recording; worker shutdown noise is not
            )
        with cluster, Client(cluster) as client:  # type: ignore[no-untyped-call]
            yield client
        return
    try:
        client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")  # type: ignore[no-untyped-call]
    except ValueError as err:
        msg = f"--scheduler {scheduler}: not a scheduler address ({err}); give one such as tcp://head:8786"
        raise ConvertError(msg) from err
    except (OSError, TimeoutError) as err:
        msg = (
            f"--scheduler {scheduler}: no Dask scheduler answered within {CONNECT_TIMEOUT_S} s; start one with "
            "`dask scheduler` (docs/convert.md), or leave out --scheduler for a local cluster"
        )
        raise ConvertError(msg) from err
    with client:
        _check_workers(client)
        yield client


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT while a local cluster starts (in the main thread; elsewhere signals cannot be set).

    Worker processes inherit an ignored SIGINT (Python leaves it ignored at start-up), so Ctrl-C in a terminal,
    which reaches the whole process group, interrupts only this process, which then stops the workers in order;
    interrupted themselves they would print tracebacks and leak semaphores. A Ctrl-C during the start is lost.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _check_workers(client: Client) -> None:
    """Refuse a cluster whose workers lack realim or run another version of it than this process.

    Raises:
        ConvertError: a worker has no realim, or another version.
    """
    found = client.run(importlib.metadata.version, "realim", on_error="return")
    for worker, version in sorted(found.items()):
        if isinstance(version, BaseException):
            msg = f"Dask worker {worker} cannot import realim ({version}); install realim[convert] on every worker"
            raise ConvertError(msg)
        if version != __version__:
            msg = (
                f"Dask worker {worker} runs realim {version}, this client {__version__}; install one version everywhere"
            )
            raise ConvertError(msg)


def _outcome(sequence_id: str, future: "Future[Path]") -> JobOutcome:
    """The outcome of a finished future: its folder, or its error in one line."""
    if future.status == "finished":
        return JobOutcome(sequence_id, folder=Path(future.result()))
    err = future.exception()  # type: ignore[no-untyped-call]
    if isinstance(err, RealimError):
        why = str(err)
    elif isinstance(err, KilledWorker):
        why = (
            "every worker that ran it died (distributed.scheduler.allowed-failures reached); "
            "it may need more memory than a worker has"
        )
    else:
        why = f"{type(err).__name__}: {err}"
    return JobOutcome(sequence_id, error=why)


def run_batch(
    jobs: Sequence[BatchJob], staging: Path, client: Client, *, keep_going: bool, progress: bool
) -> list[JobOutcome]:
    """Convert every job as one Dask task on `client`'s cluster and collect the outcomes.

    Prints one line per job as it ends and, with `progress`, a bar with rate and ETA on stderr. On Ctrl-C
    (or any error here) the tasks not yet finished are cancelled.

    Args:
        jobs: the recordings, sequence ids unique.
        staging: an existing folder every worker sees at the same path; the attempts are written under it.
        client: the cluster's client.
        keep_going: go on after a failed job; otherwise cancel the rest at the first failure.
        progress: show the bar.

    Returns:
        One outcome per job, in the order of `jobs`; without `keep_going`, only the jobs that ended before the
        first failure, and that failure.
    """
    batch = uuid.uuid4().hex[:8]  # keys unique per run: another batch on the same scheduler never collides
    futures = {
        client.submit(convert_attempt, job, staging, key=f"convert-{job.sequence_id}-{batch}", retries=0): job
        for job in jobs
    }
    outcomes: dict[str, JobOutcome] = {}
    try:
        with tqdm(
            total=len(jobs), desc="convert-batch", unit="rec", disable=not progress, file=sys.stderr, dynamic_ncols=True
        ) as bar:
            for future in as_completed(futures):  # type: ignore[no-untyped-call]
                outcome = _outcome(futures[future].sequence_id, future)
                outcomes[outcome.sequence_id] = outcome
                bar.write(outcome.line, file=sys.stdout)
                bar.update(1)
                if outcome.error is not None and not keep_going:
                    break
    finally:
        client.cancel(list(futures), force=True)  # type: ignore[no-untyped-call]
    return [outcomes[j.sequence_id] for j in jobs if j.sequence_id in outcomes]
