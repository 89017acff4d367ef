"""The sha256 of a conversion's inputs (the sequence's provenance), computed on a thread beside the conversion."""

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from realim.io import sha256_file

__all__ = ["InputFile", "InputHashes", "input_files"]

_CHUNK: Final = 1 << 22  # 4 MiB reads


@dataclass(frozen=True)
class InputFile:
    """One input file: name relative to the folder of the input it belongs to, sha256 (hex), size in bytes."""

    name: str
    sha256: str
    bytes: int

    def as_json(self) -> dict[str, str | int]:
        """The `source.files` entry of the manifest."""
        return {"name": self.name, "sha256": self.sha256, "bytes": self.bytes}


def input_files(paths: list[Path]) -> list[InputFile]:
    """sha256 and size of every input file (a folder: each file inside it), sorted by name."""
    out = []
    for path in paths:
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for f in files:
            name = f.relative_to(path.parent).as_posix()
            out.append(InputFile(name=name, sha256=sha256_file(f, chunk=_CHUNK), bytes=f.stat().st_size))
    return sorted({f.name: f for f in out}.values(), key=lambda f: f.name)


class InputHashes:
    """`input_files` on a daemon thread: an interrupted conversion exits without waiting for gigabytes of hashing."""

    def __init__(self, paths: list[Path]) -> None:
        """Start hashing the inputs."""
        self._files: list[InputFile] = []
        self._error: Exception | None = None
        self._thread = threading.Thread(target=self._run, args=(paths,), daemon=True)
        self._thread.start()

    def _run(self, paths: list[Path]) -> None:
        try:
            self._files = input_files(paths)
        except Exception as err:  # handed to the caller by `result`
            self._error = err

    def result(self) -> list[InputFile]:
        """The input files, once hashed.

        Raises:
            OSError: an input could not be read.
        """
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._files
