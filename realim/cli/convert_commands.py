"""Commands that read raw recordings: convert (bags + rtabmap database -> canonical sequence) and inspect."""

import dataclasses
import json
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import click

from realim.cli.options import existing_path, keyframes_option, map_fallback_option, new_path

if TYPE_CHECKING:
    from realim.converters.options import ConvertOptions


def _is_recording_folder(path: Path) -> bool:
    """A folder holding a recording's files (not itself a rosbag2 folder)."""
    return path.is_dir() and not (path / "metadata.yaml").is_file()


def _convert_folders_on_cluster(folders: list[Path], out: Path, options: "ConvertOptions", workers: int) -> None:
    """Convert recording folders into `out/<folder name>` as tasks of a local Dask cluster of `workers` processes.

    Each sequence is staged in a hidden folder inside `out` and moved into place as its task ends well; the
    failed ones are listed at the end.

    Raises:
        ConvertError: some recordings failed (the others are written).
        OutputExistsError: an output exists and `options.force` is off (checked before converting anything).
    """
    from realim.converters.batch import BatchJob, failure_summary, find_recording
    from realim.converters.cluster import batch_client, run_batch
    from realim.converters.output import move_replacing
    from realim.errors import ConvertError
    from realim.io import refuse_existing

    if not options.force:
        for f in folders:
            refuse_existing(out / f.name)
    jobs = [
        BatchJob(f.name, tuple(bags), db, dataclasses.replace(options, sequence_id=f.name, force=False, progress=False))
        for f in folders
        for bags, db in [find_recording(f)]
    ]
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".convert-", dir=out)).resolve()
    try:
        with batch_client(None, workers) as client:
            outcomes = run_batch(jobs, staging, client, keep_going=True, progress=options.progress)
        for outcome in outcomes:
            if outcome.folder is not None:
                click.echo(f"wrote {move_replacing(outcome.folder, out / outcome.sequence_id, force=options.force)}")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    failed = [o for o in outcomes if o.error is not None]
    if failed:
        msg = f"{failure_summary(failed, len(jobs))}; the others were written"
        raise ConvertError(msg)


@click.command()
@click.argument("inputs", nargs=-1, required=True, type=existing_path)
@click.option("--rtabmap", "database", type=existing_path, help="The recording's rtabmap database (.db).")
@click.option(
    "-o",
    "--out",
    type=new_path,
    required=True,
    help="Sequence folder to write; with recording folders as inputs, the folder to write them under.",
)
@click.option("--rig", default="jiang2024", show_default=True, help="Rig profile: built-in name or .yaml path.")
@click.option("--id", "sequence_id", help="Sequence id (default: the output folder's name).")
@click.option("--building", help="Building code (default: the id up to its first underscore).")
@click.option("--actor", default="unknown", show_default=True, help="Actor id.")
@click.option("--force", is_flag=True, help="Replace an existing output folder (only once the new one is complete).")
@click.option(
    "--tolerant",
    is_flag=True,
    help="Read unindexed (.bag.active) or truncated bags record by record, up to the first damage.",
)
@click.option("--detector", help="Run this detector (yolov8) on rear colour images instead of the keypoint topic.")
@click.option("--detector-weights", type=existing_path, help="Local weights file of the detector.")
@click.option(
    "--jobs",
    type=click.IntRange(1, 64),
    default=1,
    show_default=True,
    help="Recordings converted in parallel, each a task of a local Dask cluster (recording folders; "
    "needs the 'cluster' extra).",
)
@keyframes_option
@map_fallback_option
@click.option("--quiet", is_flag=True, help="No progress bar.")
def convert(
    inputs: tuple[Path, ...],
    database: Path | None,
    out: Path,
    rig: str,
    sequence_id: str | None,
    building: str | None,
    actor: str,
    force: bool,
    tolerant: bool,
    detector: str | None,
    detector_weights: Path | None,
    jobs: int,
    keyframes: int,
    map_fallback: str,
    quiet: bool,
) -> None:
    """Convert raw recordings (ROS1/ROS2 bags or MCAP + rtabmap database) into canonical sequences.

    Give the bags of one recording (all parts of a split recording, or one rosbag2 folder or MCAP file) with
    --rtabmap, or one or more recording folders (each holding its bags and one .db; ROS1 bags are preferred
    when a folder holds several formats). Inputs are only read; each sequence appears only when complete.

    \b
    Examples:
        realim convert run3_0.bag run3_1.bag --rtabmap run3.db -o kl_f2_seq3 --actor a07
        realim convert recordings/* -o dataset --jobs 2
    """
    from realim.converters.convert import ConvertOptions, convert_recording, find_recording
    from realim.converters.detector import load_detector
    from realim.converters.environment import MapFallback
    from realim.errors import ConvertError
    from realim.raw.rig import load_rig

    options = ConvertOptions(
        rig=load_rig(rig),
        sequence_id=sequence_id,
        building=building,
        actor=actor,
        tolerant=tolerant,
        force=force,
        detector=load_detector(detector, detector_weights) if detector else None,
        keyframes=keyframes,
        map_fallback=MapFallback(map_fallback),
        progress=not quiet,
    )
    folders = [p for p in inputs if _is_recording_folder(p)]
    if folders and len(folders) != len(inputs):
        msg = "give either recording folders or the bag files of one recording, not both"
        raise ConvertError(msg)
    if folders:
        if database is not None or sequence_id is not None:
            msg = "--rtabmap and --id apply to one recording given as files; recording folders carry their own"
            raise ConvertError(msg)
        if jobs > 1 and options.detector is None:
            _convert_folders_on_cluster(folders, out, options, jobs)
            return
        for f in folders:  # one at a time; a detector's model stays in this process
            bags, db = find_recording(f)
            click.echo(f"wrote {convert_recording(bags, db, out / f.name, options)}")
        return
    if database is None:
        msg = "pass the recording's rtabmap database with --rtabmap DB (or give recording folders)"
        raise ConvertError(msg)
    path = convert_recording(list(inputs), database, out, options)
    click.echo(f"wrote {path}")


@click.command()
@click.argument("paths", nargs=-1, required=True, type=existing_path)
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
@click.option("--tolerant", is_flag=True, help="Scan unindexed or truncated bags record by record.")
def inspect(paths: tuple[Path, ...], as_json: bool, tolerant: bool) -> None:
    """Summarise ROS bags, rosbag2 folders, MCAP files and rtabmap databases (read-only).

    Bags: topics, types, counts, rates, gaps. Databases: schema version, nodes, links, calibration,
    optimised poses and map.

    \b
    Example:
        realim inspect run3_0.bag run3.db
    """
    from realim.raw.inspect import format_inspection, inspect_path

    summaries = [inspect_path(p, tolerant=tolerant) for p in paths]
    if as_json:
        click.echo(json.dumps(summaries, indent=2))
    else:
        click.echo("\n".join(format_inspection(s) for s in summaries))


COMMANDS: list[click.Command] = [convert, inspect]
