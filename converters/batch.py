"""Recording folders: finding a recording's files, and converting several recordings at once."""

import dataclasses
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from realim.converters.options import ConvertOptions
from realim.converters.pipeline import convert_recording
from realim.errors import ConvertError

__all__ = ["convert_many", "find_recording"]


def find_recording(folder: Path) -> tuple[list[Path], Path]:
    """The bags and database of a recording folder: ROS1 bags if any, else one rosbag2 folder, else one MCAP.

    Raises:
        ConvertError: no or several databases, or no bags.
    """
    dbs = sorted(folder.glob("*.db"))
    if len(dbs) != 1:
        msg = f"{folder}: expected one rtabmap .db in the recording folder, found {len(dbs)}; pass BAG... --rtabmap DB"
        raise ConvertError(msg)
    ros1 = sorted([*folder.glob("*.bag"), *folder.glob("*.bag.active")])
    ros2 = sorted(p for p in folder.iterdir() if p.is_dir() and (p / "metadata.yaml").is_file())
    mcap = sorted(folder.glob("*.mcap"))
    for found in (ros1, ros2[:1], mcap[:1]):
        if found:
            return found, dbs[0]
    msg = f"{folder}: no .bag, rosbag2 folder or .mcap in the recording folder"
    raise ConvertError(msg)


def _convert_job(args: tuple[list[Path], Path, Path, ConvertOptions]) -> Path:
    return convert_recording(*args)


def convert_many(jobs: list[tuple[list[Path], Path, Path]], options: ConvertOptions, *, workers: int) -> list[Path]:
    """Convert several recordings, `workers` at a time in separate processes (each names its own output).

    Args:
        jobs: (bags, database, output folder) per recording.
        options: settings shared by all (the sequence id comes from each output folder's name).
        workers: processes at a time; a detector keeps the work in this process (its model is loaded here).

    Returns:
        The output folders, in the order of `jobs`.

    Raises:
        ConvertError: a recording cannot be converted (those converted before it stay).
    """
    per_job = [
        (bags, db, out, dataclasses.replace(options, sequence_id=None, progress=False)) for bags, db, out in jobs
    ]
    if workers <= 1 or len(jobs) <= 1 or options.detector is not None:
        return [_convert_job(j) for j in per_job]
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(_convert_job, per_job))
