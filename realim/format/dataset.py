"""A dataset: a folder of canonical sequences, `dataset.json`, split files under `splits/` and, from format v1.1,
environments shared by the sequences of a building under `environments/`."""

import contextlib
import dataclasses
import hashlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from realim import __version__
from realim.errors import FormatError
from realim.format.cloud import PointCloud
from realim.format.environment import (
    ENVIRONMENT_FILE,
    ENVIRONMENTS,
    ENVIRONMENTS_DIR,
    Environment,
    EnvironmentReader,
    write_environment,
)
from realim.format.maps import OccupancyGrid
from realim.format.sequence import MANIFEST, SequenceData, SequenceReader, write_sequence_files
from realim.io import atomic_dir, read_json, sha256_file, write_json
from realim.schema import first_schema_error

__all__ = [
    "DATASET_FILE",
    "DATASET_FORMAT",
    "FORMAT_VERSION",
    "READ_VERSIONS",
    "SPLITS_DIR",
    "SPLIT_FORMAT",
    "SPLIT_VERSION",
    "DatasetBuilder",
    "DatasetReader",
    "Split",
    "dataset_writer",
    "open_dataset",
]

DATASET_FORMAT: Final = "realim-dataset"
SPLIT_FORMAT: Final = "realim-split"
FORMAT_VERSION: Final = 1.1
V1: Final = 1  # what a dataset states when it shares no environment
READ_VERSIONS: Final = (V1, FORMAT_VERSION)
SPLIT_VERSION: Final = 1
DATASET_FILE: Final = "dataset.json"
SPLITS_DIR: Final = "splits"


@dataclass(frozen=True)
class Split:
    """A named assignment of sequences to sets ("train", "val", "test", ...).

    Attributes:
        name: split name, also its file stem under splits/.
        sets: set name -> sequence ids, disjoint.
        description: how it was made (seed, rule).
    """

    name: str
    sets: dict[str, tuple[str, ...]]
    description: str = ""

    def __post_init__(self) -> None:
        seen: dict[str, str] = {}
        for set_name, ids in self.sets.items():
            for seq_id in ids:
                if seq_id in seen:
                    msg = f"split '{self.name}': sequence '{seq_id}' is in both '{seen[seq_id]}' and '{set_name}'"
                    raise ValueError(msg)
                seen[seq_id] = set_name

    def to_json(self) -> dict[str, Any]:
        """The split file's content."""
        return {
            "format": SPLIT_FORMAT,
            "format_version": SPLIT_VERSION,
            "name": self.name,
            "description": self.description,
            "sets": {k: list(v) for k, v in self.sets.items()},
        }

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> "Split":
        """Build from a split file's parsed content (already schema-checked)."""
        return cls(
            name=obj["name"], sets={k: tuple(v) for k, v in obj["sets"].items()}, description=obj.get("description", "")
        )


def _environment_digest(building: str, grid: OccupancyGrid, cloud: PointCloud | None) -> str:
    """sha256 of an environment's content (building, map cells and placement, cloud points and colours)."""
    h = hashlib.sha256(f"{building}|{grid.resolution_m!r}|{grid.origin_xy_m!r}|{grid.shape}".encode())
    h.update(grid.data.tobytes())
    if cloud is not None:
        h.update(cloud.points_map.astype("<f4").tobytes())
        h.update(cloud.colors.astype("u1").tobytes())
    return h.hexdigest()


@dataclass
class DatasetBuilder:
    """Collects sequences, shared environments and splits into a dataset folder under construction (see
    `dataset_writer`).

    Attributes:
        share_environments: store each distinct (building, map, cloud) once under `environments/` and let its
            sequences refer to it, instead of a copy in every sequence folder.
    """

    folder: Path
    name: str
    version: str = "1.0.0"
    description: str = ""
    source: dict[str, Any] = field(default_factory=dict)
    share_environments: bool = False
    entries: list[dict[str, Any]] = field(default_factory=list)
    splits: list[Split] = field(default_factory=list)
    environments: dict[str, dict[str, Any]] = field(default_factory=dict)  # id -> dataset.json entry
    _digests: dict[str, str] = field(default_factory=dict, repr=False)  # content digest -> environment id

    def add_environment(self, env: Environment) -> None:
        """Store a building's environment once; sequences added with `environment=env.id` refer to it.

        Raises:
            ValueError: the id is in the dataset already.
        """
        if env.id in self.environments:
            msg = f"dataset '{self.name}': environment id '{env.id}' is used twice"
            raise ValueError(msg)
        folder = self.folder / ENVIRONMENTS_DIR / env.id
        folder.mkdir(parents=True)
        write_environment(env, folder)
        self.environments[env.id] = {
            "building": env.building,
            "manifest_sha256": sha256_file(folder / ENVIRONMENT_FILE),
        }
        self._digests[_environment_digest(env.building, env.grid, env.cloud)] = env.id

    def add(self, seq: SequenceData) -> None:
        """Write one sequence into the dataset (referring to its shared environment where it names one, or,
        with `share_environments`, to the stored one of identical content, stored first if new).

        Raises:
            ValueError: the sequence id is in the dataset already, or the sequence names an environment the
                dataset does not hold or whose map or cloud differ from the sequence's.
        """
        folder = self._new_folder(seq.meta.id)
        if seq.environment is None and self.share_environments:
            seq = dataclasses.replace(seq, environment=self._shared_id(seq))
        sha = None if seq.environment is None else self._environment_sha256(seq)
        folder.mkdir()
        self._record(write_sequence_files(seq, folder, environment_sha256=sha))

    def _shared_id(self, seq: SequenceData) -> str:
        """The stored environment with the sequence's content, stored now (id: building, or building.k) if new."""
        building = seq.meta.building
        digest = _environment_digest(building, seq.grid, seq.cloud)
        if digest not in self._digests:
            taken = sum(e["building"] == building for e in self.environments.values())
            env_id = building if taken == 0 else f"{building}.{taken + 1}"
            self.add_environment(Environment(id=env_id, building=building, grid=seq.grid, cloud=seq.cloud))
        return self._digests[digest]

    def _environment_sha256(self, seq: SequenceData) -> str:
        """sha256 of the environment.json a sequence refers to, after checking the sequence holds its content."""
        entry = self.environments.get(str(seq.environment))
        if entry is None:
            msg = (
                f"sequence '{seq.meta.id}' refers to environment '{seq.environment}', which dataset '{self.name}' "
                f"does not hold (has {', '.join(self.environments) or 'none'}); add_environment it first"
            )
            raise ValueError(msg)
        if self._digests.get(_environment_digest(seq.meta.building, seq.grid, seq.cloud)) != seq.environment:
            msg = (
                f"sequence '{seq.meta.id}' (building '{seq.meta.building}') refers to environment "
                f"'{seq.environment}' of building '{entry['building']}', but its map or cloud differ from it"
            )
            raise ValueError(msg)
        return str(entry["manifest_sha256"])

    def adopt(self, sequence: Path) -> None:
        """Move a complete sequence folder (as `write_sequence` writes it) into the dataset, under its id.

        Raises:
            FormatError: `sequence` is not a sequence folder.
            ValueError: its id is in the dataset already.
        """
        manifest = SequenceReader(sequence).manifest
        sequence.rename(self._new_folder(manifest["id"]))
        self._record(manifest)

    def _new_folder(self, seq_id: str) -> Path:
        """The folder of a sequence not yet in the dataset."""
        if any(e["id"] == seq_id for e in self.entries):
            msg = f"dataset '{self.name}': sequence id '{seq_id}' is used twice"
            raise ValueError(msg)
        return self.folder / seq_id

    def _record(self, manifest: dict[str, Any]) -> None:
        """Add the dataset.json entry of a sequence written into the dataset, from its manifest."""
        self.entries.append(
            {
                "id": manifest["id"],
                "path": manifest["id"],
                "building": manifest["building"],
                "actor": manifest["actor"],
                "duration_s": manifest["time"]["duration_s"],
                "manifest_sha256": sha256_file(self.folder / manifest["id"] / MANIFEST),
            }
        )

    def add_split(self, split: Split) -> None:
        """Record a split; its ids are checked against the sequences when the dataset is finished."""
        self.splits.append(split)

    def finish(self) -> None:
        """Write the split files and dataset.json.

        Raises:
            ValueError: a split names a sequence the dataset does not hold.
        """
        ids = {e["id"] for e in self.entries}
        (self.folder / SPLITS_DIR).mkdir()
        split_index: dict[str, dict[str, str]] = {}
        for split in self.splits:
            unknown = sorted({i for v in split.sets.values() for i in v} - ids)
            if unknown:
                msg = f"split '{split.name}' names sequences not in the dataset: {', '.join(unknown)}"
                raise ValueError(msg)
            rel = f"{SPLITS_DIR}/{split.name}.json"
            write_json(self.folder / rel, split.to_json())
            split_index[split.name] = {"path": rel, "sha256": sha256_file(self.folder / rel)}
        write_json(
            self.folder / DATASET_FILE,
            {
                "format": DATASET_FORMAT,
                "format_version": FORMAT_VERSION if self.environments else V1,
                "name": self.name,
                "version": self.version,
                "description": self.description,
                "created_by": {"name": "realim", "version": __version__},
                "source": self.source,
                "sequences": self.entries,
                "splits": split_index,
                **({"environments": dict(sorted(self.environments.items()))} if self.environments else {}),
            },
        )


@contextlib.contextmanager
def dataset_writer(out: Path, name: str, **kwargs: Any) -> Iterator[DatasetBuilder]:
    """Write a dataset folder sequence by sequence; it appears at `out` only once every part is written.

    An exception or Ctrl-C inside the block leaves nothing at `out`.

    Raises:
        OutputExistsError: `out` exists already.
    """
    with atomic_dir(out) as tmp:
        builder = DatasetBuilder(folder=tmp, name=name, **kwargs)
        yield builder
        builder.finish()


class DatasetReader:
    """Read-only access to a dataset folder."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not (self.path / DATASET_FILE).is_file():
            msg = f"{self.path}: not a realim dataset (no {DATASET_FILE})"
            raise FormatError(msg)
        self.manifest: dict[str, Any] = read_json(self.path / DATASET_FILE)
        if not isinstance(self.manifest, dict) or self.manifest.get("format") != DATASET_FORMAT:
            msg = f"{self.path / DATASET_FILE}: field 'format' must be '{DATASET_FORMAT}'"
            raise FormatError(msg)
        version = self.manifest.get("format_version")
        if isinstance(version, bool) or version not in READ_VERSIONS:
            msg = (
                f"{self.path / DATASET_FILE}: format_version {version!r} is not supported by realim {__version__} "
                f"(reads {', '.join(map(str, READ_VERSIONS))})"
            )
            raise FormatError(msg)

    @property
    def name(self) -> str:
        """Dataset name."""
        return str(self.manifest["name"])

    @property
    def sequence_ids(self) -> list[str]:
        """Sequence ids in dataset order."""
        return [e["id"] for e in self.manifest["sequences"]]

    def sequence(self, seq_id: str) -> SequenceReader:
        """Reader for one sequence.

        Raises:
            FormatError: no such sequence.
        """
        for entry in self.manifest["sequences"]:
            if entry["id"] == seq_id:
                return SequenceReader(self.path / entry["path"], environments=self.path / ENVIRONMENTS_DIR)
        msg = f"{self.path}: no sequence '{seq_id}' (has {', '.join(self.sequence_ids)})"
        raise FormatError(msg)

    def sequences(self) -> Iterator[SequenceReader]:
        """Readers for every sequence, in dataset order."""
        for entry in self.manifest["sequences"]:
            yield SequenceReader(self.path / entry["path"], environments=self.path / ENVIRONMENTS_DIR)

    @property
    def environment_ids(self) -> list[str]:
        """Ids of the environments the dataset shares between sequences (none before format v1.1)."""
        return list(self.manifest.get("environments", {}))

    def environment(self, env_id: str) -> EnvironmentReader:
        """The reader of one shared environment (opened once per process, see `ENVIRONMENTS`).

        Raises:
            FormatError: no such environment, or it changed since the dataset was written.
        """
        entry = self.manifest.get("environments", {}).get(env_id)
        if entry is None:
            msg = f"{self.path}: no environment '{env_id}' (has {', '.join(self.environment_ids) or 'none'})"
            raise FormatError(msg)
        return ENVIRONMENTS.open(self.path / ENVIRONMENTS_DIR / env_id, str(entry["manifest_sha256"]))

    @property
    def split_names(self) -> list[str]:
        """Names of the dataset's split files."""
        return list(self.manifest.get("splits", {}))

    def split(self, name_or_file: str) -> Split:
        """Load one of the dataset's splits by name, or a split file by path, checked against the dataset.

        Raises:
            FormatError: unknown split, or a split file that breaks the schema, overlaps sets or names
                sequences the dataset lacks.
        """
        splits = self.manifest.get("splits", {})
        if name_or_file in splits:
            path = self.path / splits[name_or_file]["path"]
        elif Path(name_or_file).suffix == ".json" and Path(name_or_file).is_file():
            path = Path(name_or_file)
        else:
            msg = f"{self.path}: no split '{name_or_file}' (has {', '.join(splits) or 'none'}; or pass a split file)"
            raise FormatError(msg)
        doc = read_json(path)
        if error := first_schema_error(doc, "split"):
            msg = f"{path}: {error}"
            raise FormatError(msg)
        try:
            split = Split.from_json(doc)
        except ValueError as err:
            msg = f"{path}: {err}"
            raise FormatError(msg) from err
        known = set(self.sequence_ids)
        for set_name, ids in split.sets.items():
            unknown = [i for i in ids if i not in known]
            if unknown:
                msg = f"{path}: sets.{set_name} names sequence '{unknown[0]}', which the dataset lacks"
                raise FormatError(msg)
        return split


def open_dataset(path: Path) -> DatasetReader:
    """Open a dataset folder for reading.

    Raises:
        FormatError: not a dataset.
    """
    return DatasetReader(path)
