"""`realim convert-batch`: a recordings list converted on Dask distributed into one dataset, with its splits."""

import contextlib
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Final

import click

from realim.cli.options import existing_path, keyframes_option, new_path

if TYPE_CHECKING:
    from realim.converters.batch import JobOutcome, RecordingList
    from realim.format.dataset import Split

__all__ = ["COMMANDS", "convert_to_dataset", "dataset_splits", "default_workers"]

STAGING: Final = ".attempts"  # inside the dataset under construction: the tasks' attempt folders


def default_workers() -> int:
    """Local worker processes by default: one per two cores (a conversion keeps about two cores busy)."""
    return max(1, len(os.sched_getaffinity(0)) // 2)


def dataset_splits(building_of: dict[str, str], *, seed: int) -> "list[Split]":
    """The splits a converted dataset ships: by sequence; cross-building given two buildings or more; the
    authors' Real-IM split when its five sequences are there.

    Args:
        building_of: sequence id -> building code.
        seed: the split makers' seed.
    """
    from realim.benchmark.splits import authors_realim, by_sequence, cross_building
    from realim.errors import ProtocolError

    ids = sorted(building_of)
    splits = [by_sequence(ids, seed=seed)]
    if len(set(building_of.values())) >= 2:
        splits.append(cross_building(building_of, seed=seed))
    with contextlib.suppress(ProtocolError):  # not the Real-IM recordings
        splits.append(authors_realim(ids, seed=seed))
    return splits


def convert_to_dataset(
    recordings: "RecordingList",
    out: Path,
    *,
    scheduler: str | None,
    workers: int,
    keep_going: bool,
    progress: bool,
    seed: int = 0,
) -> "list[JobOutcome]":
    """Convert every recording of a list as one Dask task and assemble the dataset at `out` atomically.

    The tasks write into a staging folder inside the dataset under construction (a hidden sibling of `out`,
    so on the same shared storage); the dataset takes exactly one attempt per sequence id, in the list's
    order, adds its splits (`dataset_splits`) and appears at `out` only once complete. Any error or Ctrl-C
    leaves nothing at `out` (the local cluster is stopped first, so no worker writes afterwards).

    Args:
        recordings: the parsed list.
        out: the dataset folder to write (must not exist).
        scheduler: a Dask scheduler's address, or None for a local cluster of `workers` processes.
        workers: the local cluster's worker processes.
        keep_going: assemble the dataset from the recordings that converted when others fail.
        progress: show a progress bar.
        seed: the splits' seed.

    Returns:
        One outcome per recording, in the list's order.

    Raises:
        ConvertError: a recording failed without `keep_going` (the others are cancelled), or every one failed.
        OutputExistsError: `out` exists already.
    """
    from realim.converters.batch import failure_summary
    from realim.converters.cluster import batch_client, run_batch
    from realim.errors import ConvertError
    from realim.format.dataset import dataset_writer

    jobs = recordings.jobs
    source = {"kind": "convert-batch", "recordings": recordings.path.name}
    name = recordings.name or out.name
    with dataset_writer(out, name, description=recordings.description, source=source) as ds:
        staging = ds.folder / STAGING
        staging.mkdir()
        with batch_client(scheduler, workers) as client:
            outcomes = run_batch(jobs, staging.resolve(), client, keep_going=keep_going, progress=progress)
        failed = [o for o in outcomes if o.error is not None]
        if failed and (not keep_going or len(failed) == len(jobs)):
            unfinished = f", {len(jobs) - len(outcomes)} cancelled" if len(outcomes) < len(jobs) else ""
            fix = "fix them" if keep_going else "fix it or pass --keep-going to write the others"
            msg = f"{failure_summary(failed, len(jobs))}{unfinished}; nothing written at {out}; {fix}"
            raise ConvertError(msg)
        for outcome in outcomes:
            if outcome.folder is not None:
                ds.adopt(outcome.folder)
        shutil.rmtree(staging)
        if failed:
            ds.source["failed"] = [{"id": o.sequence_id, "error": o.error} for o in failed]
        for split in dataset_splits({e["id"]: e["building"] for e in ds.entries}, seed=seed):
            ds.add_split(split)
    return outcomes


@click.command("convert-batch")
@click.argument("recordings", type=existing_path)
@click.option("-o", "--out", type=new_path, required=True, help="Dataset folder to write (must not exist).")
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Address of a Dask scheduler (tcp://host:8786) whose workers see the recordings and the output at the "
    "same paths; default: a local cluster.",
)
@click.option(
    "--workers",
    type=click.IntRange(1, 256),
    help="Worker processes of the local cluster [default: one per two cores].",
)
@click.option("--keep-going", is_flag=True, help="Write the dataset from the recordings that converted; list the rest.")
@keyframes_option
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the dataset's splits.")
@click.option("--quiet", is_flag=True, help="No progress bar (the line per recording stays).")
@click.pass_context
def convert_batch(
    ctx: click.Context,
    recordings: Path,
    out: Path,
    scheduler: str | None,
    workers: int | None,
    keep_going: bool,
    keyframes: int,
    seed: int,
    quiet: bool,
) -> None:
    """Convert a list of recordings (RECORDINGS.yaml) into one dataset, one Dask task per recording.

    Each entry names a recording folder, or its bags and rtabmap database, with its sequence id and
    optionally rig, building, actor and --tolerant reading (schemas/recordings.schema.json; relative paths
    start at the list's folder). The dataset (dataset.json, the sequences, its splits) appears at OUT only
    once complete. A failed recording is reported by name; without --keep-going it stops the batch and
    nothing is written (exit status 2); with it the dataset holds the others and the command exits with 1.
    A worker that dies has its task re-run on another.

    \b
    Examples:
        realim convert-batch recordings.yaml -o real-im --workers 2
        realim convert-batch recordings.yaml -o /shared/real-im --scheduler tcp://head:8786 --keep-going
    """
    from realim.converters.batch import failure_summary, read_recordings
    from realim.errors import ConvertError

    if scheduler is not None and workers is not None:
        msg = "--workers sizes the local cluster; a cluster at --scheduler has its own workers (leave one out)"
        raise ConvertError(msg)
    listing = read_recordings(recordings, keyframes=keyframes)
    outcomes = convert_to_dataset(
        listing,
        out,
        scheduler=scheduler,
        workers=workers or default_workers(),
        keep_going=keep_going,
        progress=not quiet,
        seed=seed,
    )
    failed = [o for o in outcomes if o.error is not None]
    click.echo(f"wrote {out} ({len(outcomes) - len(failed)} sequences)")
    if failed:
        click.echo(f"realim: {failure_summary(failed, len(outcomes))}; the dataset holds the others", err=True)
        ctx.exit(1)


COMMANDS: list[click.Command] = [convert_batch]
