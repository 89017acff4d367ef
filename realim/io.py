"""File primitives every writer and reader shares: atomic outputs, reproducible npz, pickle-free loading."""

import contextlib
import hashlib
import io
import json
import shutil
import uuid
import zipfile
from collections.abc import Iterator, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from realim.errors import FormatError, OutputExistsError

__all__ = [
    "atomic_dir",
    "atomic_file",
    "dumps_json",
    "read_json",
    "read_npz",
    "read_shipped_or_file",
    "refuse_existing",
    "save_json",
    "sha256_file",
    "shipped_names",
    "write_json",
    "write_npz",
]

# Fixed zip member time so that the same arrays give the same bytes (np.savez stamps the wall clock).
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def sha256_file(path: Path, *, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def refuse_existing(path: Path) -> None:
    """Raise if an output path exists already.

    Raises:
        OutputExistsError: `path` exists.
    """
    if path.exists() or path.is_symlink():
        msg = f"{path}: exists already, not overwriting; choose another output or remove it"
        raise OutputExistsError(msg)


def _aside(out: Path) -> Path:
    """A hidden temporary sibling for `out`, after checking `out` is free and its folder exists."""
    refuse_existing(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return out.parent / f".{out.name}.partial-{uuid.uuid4().hex[:8]}"


@contextlib.contextmanager
def atomic_dir(out: Path) -> Iterator[Path]:
    """Build a directory aside and rename it into place only if the block succeeds.

    Yields a temporary sibling of `out`; on any exception (KeyboardInterrupt included) it is removed and
    `out` never appears half-written.

    Raises:
        OutputExistsError: `out` exists already.
    """
    out = Path(out)
    tmp = _aside(out)
    tmp.mkdir()
    try:
        yield tmp
        refuse_existing(out)  # someone may have created it meanwhile
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def atomic_file(out: Path) -> Iterator[Path]:
    """Write a file aside and rename it into place only if the block succeeds.

    Raises:
        OutputExistsError: `out` exists already.
    """
    out = Path(out)
    tmp = _aside(out)
    try:
        yield tmp
        refuse_existing(out)
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_npz(path: Path, arrays: Mapping[str, np.ndarray], *, compress: bool = True) -> None:
    """Write arrays to an .npz that numpy reads, with byte-identical output for identical input.

    Object arrays are refused, so the file never needs pickle to load.

    Raises:
        ValueError: an array has dtype object.
    """
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", compression=method) as zf:
        for name in sorted(arrays):
            array = np.asarray(arrays[name])
            if array.dtype.hasobject:
                msg = f"{path}: array '{name}' has dtype object; only plain dtypes are written"
                raise ValueError(msg)
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.require(array, requirements="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """Load every array of an .npz without ever unpickling.

    Raises:
        FormatError: missing, not an npz, or holds pickled objects.
    """
    try:
        with path.open("rb") as f:
            if f.read(4) != b"PK\x03\x04":
                msg = f"{path}: not a readable npz (no zip archive header)"
                raise FormatError(msg)
            f.seek(0)
            with np.load(f, allow_pickle=False) as npz:
                return {key: npz[key] for key in npz.files}
    except FileNotFoundError as err:
        msg = f"{path}: file is missing"
        raise FormatError(msg) from err
    except ValueError as err:
        if "pickle" in str(err).lower():
            msg = f"{path}: holds pickled objects, which realim never loads; save plain arrays"
            raise FormatError(msg) from err
        msg = f"{path}: not a readable npz ({err})"
        raise FormatError(msg) from err
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        msg = f"{path}: not a readable npz ({err})"
        raise FormatError(msg) from err


def dumps_json(obj: Any) -> str:
    """Stable JSON text: two-space indent, keys in insertion order, newline at the end."""
    return json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def write_json(path: Path, obj: Any) -> None:
    """Write stable JSON text (see `dumps_json`)."""
    path.write_text(dumps_json(obj), encoding="utf-8")


def save_json(path: Path, obj: Any) -> None:
    """Write stable JSON text to a new file atomically.

    Raises:
        OutputExistsError: `path` exists already.
    """
    with atomic_file(path) as tmp:
        write_json(tmp, obj)


def read_json(path: Path) -> Any:
    """Parse a JSON file.

    Raises:
        FormatError: missing or not valid JSON.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        msg = f"{path}: file is missing"
        raise FormatError(msg) from err
    except (OSError, UnicodeDecodeError) as err:
        msg = f"{path}: cannot be read as UTF-8 text ({err})"
        raise FormatError(msg) from err
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        msg = f"{path}: not valid JSON (line {err.lineno}, column {err.colno}: {err.msg})"
        raise FormatError(msg) from err


def shipped_names(package: str) -> list[str]:
    """Names of the JSON documents shipped in a data package ("realim.benchmark.protocols"), without `.json`."""
    return sorted(p.name.removesuffix(".json") for p in resources.files(package).iterdir() if p.name.endswith(".json"))


def read_shipped_or_file(name_or_path: str | Path, package: str, what: str) -> tuple[Any, str]:
    """A JSON document shipped in `package` by name, or a JSON file by path; and where it came from.

    Args:
        name_or_path: a shipped name ("realim-v1") or a file path.
        package: the data package of the shipped documents.
        what: what the documents are ("protocol"), for messages.

    Returns:
        The parsed document, and "protocol 'realim-v1'" or the file's path, to name it in messages.

    Raises:
        FormatError: neither a shipped name nor a readable JSON file.
    """
    text = str(name_or_path)
    shipped = shipped_names(package)
    if text in shipped:
        doc = json.loads(resources.files(package).joinpath(f"{text}.json").read_text(encoding="utf-8"))
        return doc, f"{what} '{text}'"
    if not Path(text).is_file():
        msg = f"no {what} '{text}': not a shipped {what} ({', '.join(shipped)}) nor a file"
        raise FormatError(msg)
    return read_json(Path(text)), text
