"""A dataset: a folder of canonical sequences, `dataset.json` and split files under `splits/`."""

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from realim import __version__
from realim.errors import FormatError
from realim.format.sequence import MANIFEST, Sequence, SequenceReader, write_sequence_files
from realim.io import atomic_dir, read_json, sha256_file, write_json
from realim.schema import first_schema_error

__all__ = [
    "DATASET_FILE",
    "DATASET_FORMAT",
    "FORMAT_VERSION",
    "SPLITS_DIR",
    "SPLIT_FORMAT",
    "DatasetBuilder",
    "DatasetReader",
    "Split",
    "dataset_writer",
    "open_dataset",
]

DATASET_FORMAT: Final = "realim-dataset"
SPLIT_FORMAT: Final = "realim-split"
FORMAT_VERSION: Final = 1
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
            "format_version": FORMAT_VERSION,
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


@dataclass
class DatasetBuilder:
    """Collects sequences and splits into a dataset folder under construction (see `dataset_writer`)."""

    folder: Path
    name: str
    version: str = "1.0.0"
    description: str = ""
    source: dict[str, Any] = field(default_factory=dict)
    entries: list[dict[str, Any]] = field(default_factory=list)
    splits: list[Split] = field(default_factory=list)

    def add(self, seq: Sequence) -> None:
        """Write one sequence into the dataset.

        Raises:
            ValueError: the sequence id is in the dataset already.
        """
        if any(e["id"] == seq.meta.id for e in self.entries):
            msg = f"dataset '{self.name}': sequence id '{seq.meta.id}' is used twice"
            raise ValueError(msg)
        folder = self.folder / seq.meta.id
        folder.mkdir()
        manifest = write_sequence_files(seq, folder)
        self.entries.append(
            {
                "id": seq.meta.id,
                "path": seq.meta.id,
                "building": seq.meta.building,
                "actor": seq.meta.actor,
                "duration_s": manifest["time"]["duration_s"],
                "manifest_sha256": sha256_file(folder / MANIFEST),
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
                "format_version": FORMAT_VERSION,
                "name": self.name,
                "version": self.version,
                "description": self.description,
                "created_by": {"name": "realim", "version": __version__},
                "source": self.source,
                "sequences": self.entries,
                "splits": split_index,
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
                return SequenceReader(self.path / entry["path"])
        msg = f"{self.path}: no sequence '{seq_id}' (has {', '.join(self.sequence_ids)})"
        raise FormatError(msg)

    def sequences(self) -> Iterator[SequenceReader]:
        """Readers for every sequence, in dataset order."""
        for entry in self.manifest["sequences"]:
            yield SequenceReader(self.path / entry["path"])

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
