"""What every importer records of its source: names realim accepts, and the input files' checksums."""

import re
from pathlib import Path
from typing import Final

from realim.io import sha256_file

__all__ = ["file_record", "realim_name"]

_NAME_BAD: Final = re.compile(r"[^A-Za-z0-9_.-]+")
_NAME_MAX: Final = 128


def realim_name(text: str) -> str:
    """A realim name (ids, buildings, actors: `^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$`) from free text.

    >>> realim_name("biwi eth/ped 3")
    'biwi_eth_ped_3'
    """
    return (_NAME_BAD.sub("_", text).strip("_.-") or "x")[:_NAME_MAX]


def file_record(path: Path) -> dict[str, object]:
    """A source file as the manifest's `source.files` lists it: name, sha256 and size in bytes."""
    return {"name": path.name, "sha256": sha256_file(path), "bytes": path.stat().st_size}
