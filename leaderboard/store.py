"""The upload store: files named by their sha256, written once, read-only.

An upload streams into `incoming/` under a random name (the client's file name is never used as a path),
is hashed as it arrives, and only a validated file is moved to `<sha[:2]>/<sha>.npz` and made read-only. A file
whose bytes are already stored is not stored twice (unless the stored copy is damaged: the new one replaces it).

A file in flight is held under an exclusive `flock` by the process writing it, from before it is named `.part`
until it is moved or removed. A process killed mid-upload (SIGKILL, a power cut) leaves its `.part` behind with the
lock released by the kernel; opening the store sweeps such leftovers (every web process and worker opens it at
its start), so a partial upload is never stored and never lingers. Several processes, on several machines over a
shared file system, may use one store: a file whose lock is held is another live upload and is left alone.
"""

import contextlib
import fcntl
import hashlib
import os
import stat
import time
import uuid
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Final

from realim.io import sha256_file

__all__ = ["CHUNK", "SHA256_HEX", "STALE_NEW_S", "Damaged", "Incoming", "Store", "TooLarge"]

CHUNK: Final = 1 << 20
SHA256_HEX: Final = frozenset("0123456789abcdef")
STALE_NEW_S: Final = 3600.0  # a `.new` file (created, not yet locked) older than this was left by a dead process


class TooLarge(Exception):  # noqa: N818 (a condition, not a failure of the store)
    """The upload passed the size cap."""


class Damaged(Exception):  # noqa: N818 (a condition the worker reports, not a fault of this module)
    """A stored file's bytes no longer hash to its name (bit rot, a bad copy or restore, a hand edit)."""


@dataclass(frozen=True)
class Incoming:
    """An upload received in full: where it lies, its size and sha256."""

    path: Path
    size_bytes: int
    sha256: str


def _try_lock(f: BinaryIO) -> bool:
    """Take the exclusive lock of an open file without waiting; False when another process holds it."""
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


class Store:
    """A content-addressed folder of read-only files."""

    def __init__(self, root: Path) -> None:
        """Open (or make) a store and sweep the uploads that dead processes left in `incoming/`."""
        self.root = Path(root)
        self.incoming = self.root / "incoming"
        self.incoming.mkdir(parents=True, exist_ok=True)
        self.swept = self.sweep()

    def sweep(self) -> int:
        """Remove the files in flight whose writer is gone: `.part` files nobody locks, stale `.new` files.

        Returns:
            How many were removed.
        """
        removed = 0
        for part in self.incoming.glob("*.part"):
            with contextlib.suppress(OSError):  # gone meanwhile (done or swept), or a symlink (not ours)
                fd = os.open(part, os.O_RDONLY | os.O_NOFOLLOW)  # a symlink is nothing this store wrote: left alone
                with os.fdopen(fd, "rb") as f:
                    if stat.S_ISREG(os.fstat(fd).st_mode) and _try_lock(f):  # nobody writes it: its writer died
                        part.unlink(missing_ok=True)
                        removed += 1
        cutoff = time.time() - STALE_NEW_S
        for new in self.incoming.glob("*.new"):
            with contextlib.suppress(FileNotFoundError):
                info = new.lstat()
                if stat.S_ISREG(info.st_mode) and info.st_mtime < cutoff:
                    new.unlink()
                    removed += 1
        return removed

    def path_of(self, sha256: str) -> Path:
        """Where the file of a sha256 lies (whether or not it is stored).

        Raises:
            ValueError: not a sha256 in lower-case hex (never turned into a path).
        """
        if len(sha256) != 64 or not set(sha256) <= SHA256_HEX:
            msg = f"not a sha256: {sha256[:80]!r}"
            raise ValueError(msg)
        return self.root / sha256[:2] / f"{sha256}.npz"

    def verify(self, sha256: str) -> Path:
        """The stored file of a sha256, checked: its bytes must hash to its name.

        Reads the whole file (a hung shared file system hangs here: the worker's time limit covers it).

        Raises:
            FileNotFoundError: the file is not there (a store not mounted, or deleted: a system fault).
            Damaged: its bytes hash to another sha256.
        """
        path = self.path_of(sha256)
        found = sha256_file(path)
        if found != sha256:
            msg = (f"stored file {sha256} is damaged: its bytes now hash to {found[:12]}...; restore it from a "
                   "backup (or have its team upload it again), then re-score the phase")  # fmt: skip
            raise Damaged(msg)
        return path

    @contextlib.contextmanager
    def _in_flight(self) -> Iterator[tuple[Path, BinaryIO]]:
        """A new locked file in `incoming/` (named `.part` only once locked, so a sweep never takes a live one)."""
        name = uuid.uuid4().hex
        new, part = self.incoming / f"{name}.new", self.incoming / f"{name}.part"
        f = new.open("xb")
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)  # a fresh file: nobody else holds it
            new.rename(part)  # the lock belongs to the open file and survives the rename
            yield part, f
        finally:
            new.unlink(missing_ok=True)
            part.unlink(missing_ok=True)  # moved into the store already, or refused: either way gone
            f.close()  # releases the lock, after the name is gone

    @contextlib.asynccontextmanager
    async def receive(self, chunks: AsyncIterator[bytes], max_bytes: int) -> AsyncIterator[Incoming]:
        """Stream an upload to a temporary file, hashing it; the file is removed when the block ends.

        Raises:
            TooLarge: more than `max_bytes` arrived (reading stops there).
        """
        with self._in_flight() as (tmp, f):
            digest, size = hashlib.sha256(), 0
            async for chunk in chunks:
                size += len(chunk)
                if size > max_bytes:
                    raise TooLarge
                digest.update(chunk)
                f.write(chunk)
            f.flush()
            yield Incoming(path=tmp, size_bytes=size, sha256=digest.hexdigest())

    @contextlib.contextmanager
    def receive_file(self, source: Path) -> Iterator[Incoming]:
        """A local file copied in as an upload (the hosted submissions take this door)."""
        with self._in_flight() as (tmp, dst), source.open("rb") as src:
            digest, size = hashlib.sha256(), 0
            while block := src.read(CHUNK):
                size += len(block)
                digest.update(block)
                dst.write(block)
            dst.flush()
            yield Incoming(path=tmp, size_bytes=size, sha256=digest.hexdigest())

    def intact(self, sha256: str) -> bool:
        """Whether a regular file whose bytes hash to `sha256` is stored (never opens a FIFO or a device)."""
        path = self.path_of(sha256)
        return path.is_file() and sha256_file(path) == sha256

    def keep(self, incoming: Incoming) -> tuple[Path, bool]:
        """Move a received file to its place; returns the path and whether it is new (False: stored already).

        A stored copy that is damaged is replaced by the new one (the same bytes as its name says).
        """
        final = self.path_of(incoming.sha256)
        if final.exists() and self.intact(incoming.sha256):
            return final, False
        final.parent.mkdir(exist_ok=True)
        incoming.path.chmod(0o444)
        incoming.path.replace(final)  # atomic: readers see the old file or the whole new one
        return final, True

    def forget(self, sha256: str) -> None:
        """Remove a file kept by a transaction that then failed (its row never existed)."""
        self.path_of(sha256).unlink(missing_ok=True)

    def stored(self) -> list[str]:
        """The sha256 of every stored file."""
        return sorted(p.stem for p in self.root.glob("??/*.npz"))
