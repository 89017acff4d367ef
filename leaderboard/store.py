"""The upload store: files named by their sha256, written once, read-only.

An upload streams into `incoming/` under a random name (the client's file name is never used as a path),
is hashed as it arrives, and only a validated file is moved to `<sha[:2]>/<sha>.npz` and made read-only. A file
whose bytes are already stored is not stored twice.
"""

import contextlib
import hashlib
import uuid
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Final

__all__ = ["CHUNK", "SHA256_HEX", "Incoming", "Store", "TooLarge"]

CHUNK: Final = 1 << 20
SHA256_HEX: Final = frozenset("0123456789abcdef")


class TooLarge(Exception):  # noqa: N818 (a condition, not a failure of the store)
    """The upload passed the size cap."""


@dataclass(frozen=True)
class Incoming:
    """An upload received in full: where it lies, its size and sha256."""

    path: Path
    size_bytes: int
    sha256: str


class Store:
    """A content-addressed folder of read-only files."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.incoming = self.root / "incoming"
        self.incoming.mkdir(parents=True, exist_ok=True)

    def path_of(self, sha256: str) -> Path:
        """Where the file of a sha256 lies (whether or not it is stored).

        Raises:
            ValueError: not a sha256 in lower-case hex (never turned into a path).
        """
        if len(sha256) != 64 or not set(sha256) <= SHA256_HEX:
            msg = f"not a sha256: {sha256[:80]!r}"
            raise ValueError(msg)
        return self.root / sha256[:2] / f"{sha256}.npz"

    @contextlib.asynccontextmanager
    async def receive(self, chunks: AsyncIterator[bytes], max_bytes: int) -> AsyncIterator[Incoming]:
        """Stream an upload to a temporary file, hashing it; the file is removed when the block ends.

        Raises:
            TooLarge: more than `max_bytes` arrived (reading stops there).
        """
        tmp = self.incoming / f"{uuid.uuid4().hex}.part"
        digest, size = hashlib.sha256(), 0
        try:
            with tmp.open("xb") as f:
                async for chunk in chunks:
                    size += len(chunk)
                    if size > max_bytes:
                        raise TooLarge
                    digest.update(chunk)
                    f.write(chunk)
            yield Incoming(path=tmp, size_bytes=size, sha256=digest.hexdigest())
        finally:
            tmp.unlink(missing_ok=True)

    @contextlib.contextmanager
    def receive_file(self, source: Path) -> Iterator[Incoming]:
        """A local file copied in as an upload (the hosted submissions take this door)."""
        tmp = self.incoming / f"{uuid.uuid4().hex}.part"
        digest, size = hashlib.sha256(), 0
        try:
            with source.open("rb") as src, tmp.open("xb") as dst:
                while block := src.read(CHUNK):
                    size += len(block)
                    digest.update(block)
                    dst.write(block)
            yield Incoming(path=tmp, size_bytes=size, sha256=digest.hexdigest())
        finally:
            tmp.unlink(missing_ok=True)

    def keep(self, incoming: Incoming) -> tuple[Path, bool]:
        """Move a received file to its place; returns the path and whether it is new (False: stored already)."""
        final = self.path_of(incoming.sha256)
        if final.exists():
            return final, False
        final.parent.mkdir(exist_ok=True)
        incoming.path.chmod(0o444)
        incoming.path.replace(final)
        return final, True

    def forget(self, sha256: str) -> None:
        """Remove a file kept by a transaction that then failed (its row never existed)."""
        self.path_of(sha256).unlink(missing_ok=True)

    def stored(self) -> list[str]:
        """The sha256 of every stored file."""
        return sorted(p.stem for p in self.root.glob("??/*.npz"))
