"""Writing a converted sequence: atomically, and with `--force` replacing an existing one only once complete."""

import shutil
import uuid
from pathlib import Path

from realim.format.sequence import Sequence, write_sequence
from realim.io import refuse_existing

__all__ = ["move_replacing", "write_replacing"]


def write_replacing(seq: Sequence, out: Path, *, force: bool) -> Path:
    """Write a sequence folder atomically; with force, an existing folder is replaced once the new one is complete.

    Args:
        seq: the sequence.
        out: its folder.
        force: replace `out` if it exists (otherwise `write_sequence` refuses).

    Returns:
        `out`.

    Raises:
        OutputExistsError: `out` exists and `force` is off.
    """
    if not (force and out.exists()):
        return write_sequence(seq, out)
    tmp = out.parent / f".{out.name}.new-{uuid.uuid4().hex[:8]}"
    write_sequence(seq, tmp)
    return move_replacing(tmp, out, force=True)


def move_replacing(folder: Path, out: Path, *, force: bool) -> Path:
    """Move a complete folder to `out` (same file system); with force, an existing `out` is replaced.

    Returns:
        `out`.

    Raises:
        OutputExistsError: `out` exists and `force` is off.
    """
    if not (force and out.exists()):
        refuse_existing(out)
        folder.rename(out)
        return out
    old = out.parent / f".{out.name}.old-{uuid.uuid4().hex[:8]}"
    out.rename(old)
    folder.rename(out)
    shutil.rmtree(old, ignore_errors=True)
    return out
