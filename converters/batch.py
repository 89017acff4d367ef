"""Recordings in bulk: a recording folder's files, and a recordings list (RECORDINGS.yaml) as batch jobs.

What runs the jobs (Dask distributed) is `realim.converters.cluster`; this module needs no Dask, so
`realim convert` without the 'cluster' extra reads recording folders through it.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from realim.converters.options import ConvertOptions
from realim.errors import ConvertError
from realim.raw.rig import DEFAULT_RIG, RigProfile, load_rig
from realim.schema import schema_errors

__all__ = ["BatchJob", "JobOutcome", "RecordingList", "failure_summary", "find_recording", "read_recordings"]

_DOCS = "docs/convert.md#batch-conversion-on-a-dask-cluster"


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


@dataclass(frozen=True)
class BatchJob:
    """One recording of a batch.

    Attributes:
        sequence_id: the sequence's id, unique in the batch (also the name of its folder).
        bags: the recording's ROS1 bag parts, or one rosbag2 folder or MCAP file (absolute paths, the same on
            every worker).
        database: its rtabmap database (absolute path).
        options: how to convert it; `options.sequence_id` is `sequence_id` and there is no detector (a
            detector's model stays in the process that loaded it).
    """

    sequence_id: str
    bags: tuple[Path, ...]
    database: Path
    options: ConvertOptions

    def __post_init__(self) -> None:
        if self.options.sequence_id != self.sequence_id or self.options.detector is not None:
            msg = f"batch job '{self.sequence_id}': options must carry its sequence id and no detector"
            raise ConvertError(msg)


@dataclass(frozen=True)
class JobOutcome:
    """What became of one batch job.

    Attributes:
        sequence_id: the job's sequence id.
        folder: the converted sequence folder (in the batch's staging folder), or None if it failed.
        error: why it failed, one line, or None if it succeeded.
    """

    sequence_id: str
    folder: Path | None = None
    error: str | None = None

    @property
    def line(self) -> str:
        """The line printed when the job ends."""
        return f"converted {self.sequence_id}" if self.error is None else f"failed {self.sequence_id}: {self.error}"


def failure_summary(failed: list[JobOutcome], total: int) -> str:
    """One line for the failed jobs: '2 of 5 recordings failed: a (why); b (why)'."""
    why = "; ".join(f"{o.sequence_id} ({o.error})" for o in failed)
    return f"{len(failed)} of {total} recordings failed: {why}"


@dataclass(frozen=True)
class RecordingList:
    """A parsed recordings list.

    Attributes:
        path: the file.
        name: the dataset's name, if the file gives one.
        description: the dataset's description.
        jobs: one job per recording, in the file's order.
    """

    path: Path
    name: str | None
    description: str
    jobs: tuple[BatchJob, ...]


def _load_yaml(path: Path) -> Any:
    """The parsed file.

    Raises:
        ConvertError: unreadable or not YAML.
    """
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or type(err).__name__
        msg = f"{path}: not valid YAML ({problem}{where}); fix the file ({_DOCS})"
        raise ConvertError(msg) from err
    except UnicodeDecodeError as err:
        msg = f"{path}: not a UTF-8 text file; give a recordings list in YAML ({_DOCS})"
        raise ConvertError(msg) from err


def _existing(base: Path, name: str, where: str) -> Path:
    """`name` resolved against `base`, which must exist.

    Raises:
        ConvertError: it does not.
    """
    path = (base / name).resolve()
    if not path.exists():
        msg = f"{where}: {name} not found (looked at {path}); fix the path (relative ones start at the list's folder)"
        raise ConvertError(msg)
    return path


def _job(entry: dict[str, Any], base: Path, where: str, rigs: dict[str, RigProfile], keyframes: int) -> BatchJob:
    """The batch job of one recordings-list entry (defaults applied), its paths checked.

    Raises:
        ConvertError: a path is missing, the folder is not a recording folder, or the rig cannot be loaded.
    """
    seq_id = entry["id"]
    if "folder" in entry:
        folder = _existing(base, entry["folder"], where)
        try:
            found, database = find_recording(folder)
        except ConvertError as err:
            msg = f"{where}: {err}"
            raise ConvertError(msg) from err
        bags = tuple(found)
    else:
        bags = tuple(_existing(base, b, where) for b in entry["bags"])
        database = _existing(base, entry["rtabmap"], where)
    rig_name = entry.get("rig", DEFAULT_RIG)
    if rig_name not in rigs:
        try:  # a .yaml path is relative to the list's folder, a bare name is a built-in profile
            rigs[rig_name] = load_rig(base / rig_name if rig_name.endswith((".yaml", ".yml")) else rig_name)
        except ConvertError as err:
            msg = f"{where}: {err}"
            raise ConvertError(msg) from err
    options = ConvertOptions(
        rig=rigs[rig_name],
        sequence_id=seq_id,
        building=entry.get("building"),
        actor=entry.get("actor", "unknown"),
        tolerant=entry.get("tolerant", False),
        keyframes=keyframes,
    )
    return BatchJob(seq_id, bags, database, options)


def read_recordings(path: Path, *, keyframes: int) -> RecordingList:
    """Read and check a recordings list (schemas/recordings.schema.json); every path must exist here.

    Args:
        path: the YAML file; relative paths in it are relative to its folder.
        keyframes: keyframe images kept per camera (`ConvertOptions.keyframes`), for every recording.

    Raises:
        ConvertError: the file is not YAML, breaks the schema, repeats an id, names a missing path or a folder
            that is not a recording, or a rig that cannot be loaded; one line saying where.
    """
    doc = _load_yaml(path)
    if errors := schema_errors(doc, "recordings"):
        field, message = errors[0]
        if "valid under" in message:  # the oneOf of the inputs: jsonschema would quote the whole entry
            message = "give either 'folder', or 'bags' and 'rtabmap'"
        msg = f"{path}: {field}: {message}; see {_DOCS}"
        raise ConvertError(msg)
    first_at: dict[str, int] = {}
    for i, entry in enumerate(doc["recordings"]):
        seq_id = entry["id"]
        if seq_id in first_at:
            msg = f"{path}: recordings[{i}]: id '{seq_id}' is also recordings[{first_at[seq_id]}]'s; ids must be unique"
            raise ConvertError(msg)
        first_at[seq_id] = i
    base, rigs = path.resolve().parent, dict[str, RigProfile]()
    defaults = doc.get("defaults", {})
    jobs = tuple(
        _job({**defaults, **entry}, base, f"{path}: recordings[{i}] ({entry['id']})", rigs, keyframes)
        for i, entry in enumerate(doc["recordings"])
    )
    return RecordingList(path=path, name=doc.get("name"), description=doc.get("description", ""), jobs=jobs)
