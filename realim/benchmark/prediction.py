"""Prediction files: writing, and the validator that `realim score` and the benchmark server share.

A prediction file is an .npz without pickles holding `window_id` (W,) str, `joints` (W, F, 18, 3) float32 in
`map` (metres), optionally `samples` (W, K, F, 18, 3) float32 with `prob` (W, K), and `metadata`: a 0-d str
array of JSON text (protocol, split, set, dataset, method, parameter count, inputs used). docs/protocol.md
specifies it.
"""

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from realim import __version__
from realim.benchmark.protocol import Protocol
from realim.errors import FormatError, SubmissionError
from realim.format.skeleton import NUM_JOINTS, ROOT
from realim.io import atomic_file, read_npz, write_npz
from realim.schema import first_schema_error
from realim.typing import NDArrayF32, NDArrayStr

__all__ = [
    "KNOWN_ARRAYS",
    "MAX_FILE_BYTES",
    "MAX_MEMBERS",
    "PROB_TOL",
    "Prediction",
    "check_archive",
    "make_metadata",
    "read_prediction",
    "write_prediction",
]

MAX_FILE_BYTES: Final = 2 << 30  # 2 GiB: far above any real test split, far below what would exhaust memory
MAX_MEMBERS: Final = 16  # a prediction file holds at most five arrays (KNOWN_ARRAYS)
_COMPRESSIONS: Final = frozenset({zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED})  # what numpy.savez[_compressed] writes
PROB_TOL: Final = 1e-3
KNOWN_ARRAYS: Final = frozenset({"window_id", "joints", "samples", "prob", "metadata"})


@dataclass(frozen=True)
class Prediction:
    """A validated prediction file in memory.

    Attributes:
        window_ids: (W,) window ids.
        joints: (W, F, 18, 3) float32 forecasts in `map`, metres (NaN limbs only in path-only files).
        samples: (W, K, F, 18, 3) float32 alternative forecasts, or None.
        prob: (W, K) sample probabilities summing to 1 per window, or None.
        metadata: the JSON metadata block.
    """

    window_ids: NDArrayStr
    joints: NDArrayF32
    samples: NDArrayF32 | None
    prob: NDArrayF32 | None
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def path_only(self) -> bool:
        """True when the file forecasts the root only (every non-root joint NaN)."""
        limbs = np.delete(self.joints, ROOT, axis=2)
        return bool(np.isnan(limbs).all())


def make_metadata(
    *,
    protocol: Protocol,
    split: str,
    set_name: str,
    dataset: dict[str, str],
    method: str,
    parameters: int = 0,
    uses_map: bool = False,
    uses_cloud: bool = False,
    external_data: bool = False,
    oracle: bool = False,
    description: str = "",
) -> dict[str, Any]:
    """The metadata block every prediction file carries."""
    return {
        "format": "realim-prediction",
        "format_version": 1,
        "protocol": protocol.name,
        "protocol_sha256": protocol.sha256,
        "split": split,
        "set": set_name,
        "dataset": dataset,
        "method": method,
        "description": description,
        "parameters": int(parameters),
        "inputs": {"map": uses_map, "cloud": uses_cloud, "external_data": external_data},
        "oracle": oracle,
        "created_by": {"name": "realim", "version": __version__},
    }


def write_prediction(path: Path, pred: Prediction) -> None:
    """Write a prediction file atomically; refuses to overwrite."""
    arrays: dict[str, np.ndarray] = {
        "window_id": np.asarray(pred.window_ids, dtype=np.str_),
        "joints": np.asarray(pred.joints, dtype=np.float32),
        "metadata": np.array(json.dumps(pred.metadata)),
    }
    if pred.samples is not None and pred.prob is not None:
        arrays["samples"] = np.asarray(pred.samples, dtype=np.float32)
        arrays["prob"] = np.asarray(pred.prob, dtype=np.float32)
    with atomic_file(path) as tmp:
        write_npz(tmp, arrays, compress=False)  # float forecasts barely compress; stored, they load faster


def _check_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, shown_as: str) -> None:
    """Refuse a member that is not a plain .npy array whose header matches its size.

    Only the member's first bytes are inflated (the .npy header): an absurd shape is refused before numpy would
    allocate it, an object dtype before anything could be unpickled.

    Raises:
        SubmissionError: one line naming the member.
    """
    where = f"{shown_as}: member '{info.filename[:80]}'"
    if not info.filename.endswith(".npy") or "/" in info.filename:
        msg = f"{where} is not a .npy array; a prediction file holds only arrays (numpy.savez)"
        raise SubmissionError(msg)
    if info.flag_bits & 0x1 or info.compress_type not in _COMPRESSIONS:
        msg = f"{where} is encrypted or uses zip compression {info.compress_type}; save it with numpy.savez"
        raise SubmissionError(msg)
    try:
        with zf.open(info) as f:
            version = np.lib.format.read_magic(f)  # 2.0 and 3.0 share the layout of the header's length
            fmt = np.lib.format
            shape, _fortran, dtype = (fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0)(f)
            header_bytes = f.tell()
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
        msg = f"{where} is not a readable .npy array ({str(err)[:120]}); save it with numpy.savez"
        raise SubmissionError(msg) from err
    if dtype.hasobject:
        msg = f"{where} holds Python objects (a pickle), which realim never loads; save plain arrays"
        raise SubmissionError(msg)
    data_bytes = math.prod(shape) * dtype.itemsize  # Python ints: no overflow for absurd shapes
    if data_bytes != info.file_size - header_bytes:
        msg = (f"{where} declares {dtype} {shape} ({data_bytes} bytes) but holds {info.file_size - header_bytes} "
               f"bytes of data; write the file with numpy.savez")  # fmt: skip
        raise SubmissionError(msg)


def check_archive(path: Path, max_bytes: int, shown_as: str) -> None:
    """Refuse a hostile .npz from its zip directory and array headers, before any array is read.

    A zip bomb (members that inflate past `max_bytes`), too many members, a member that is not .npy, an object
    (pickled) array, or a header whose shape does not match the member's size is refused here; reading a member
    later inflates at most its declared size (zipfile stops there), so memory stays bounded by `max_bytes`. A
    file that is not a zip archive at all is left to the validator, which names it.

    Raises:
        SubmissionError: one line naming `shown_as` and the member.
    """
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError):
        return  # not an archive: read_prediction says so in its own words
    with zf:
        members = zf.infolist()
        if len(members) > MAX_MEMBERS:
            msg = f"{shown_as}: {len(members)} members in the archive (a prediction file holds at most five arrays)"
            raise SubmissionError(msg)
        unpacked = sum(info.file_size for info in members)
        if unpacked > max_bytes:
            msg = (f"{shown_as}: its arrays unpack to {unpacked / 2**20:.0f} MiB, over the "
                   f"{max_bytes / 2**20:.0f} MiB limit for prediction files")  # fmt: skip
            raise SubmissionError(msg)
        for info in members:
            _check_member(zf, info, shown_as)


def _metadata(path: Path, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    raw = arrays.get("metadata")
    if raw is None or raw.dtype.kind != "U" or raw.shape != ():
        msg = f"{path}: 'metadata' must be a 0-d string array of JSON text (see docs/protocol.md)"
        raise SubmissionError(msg)
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as err:
        msg = f"{path}: 'metadata' is not valid JSON ({err.msg} at character {err.pos})"
        raise SubmissionError(msg) from err
    if error := first_schema_error(meta, "prediction"):
        msg = f"{path}: metadata.{error}"
        raise SubmissionError(msg)
    return dict(meta)


def read_prediction(
    path: Path,
    *,
    protocol: Protocol,
    expected_ids: NDArrayStr,
    split: str | None = None,
    set_name: str | None = None,
    max_bytes: int = MAX_FILE_BYTES,
) -> Prediction:
    """Load a prediction file and check it against what the protocol and split expect.

    Args:
        path: the .npz.
        protocol: the protocol being scored.
        expected_ids: (W,) the window ids of the scored set, every one required.
        split: the split being scored; the file's metadata must name it.
        set_name: the set being scored ("test"); the file's metadata must name it.
        max_bytes: refuse files (compressed or not) larger than this.

    Returns:
        The prediction, rows reordered to follow `expected_ids`.

    Raises:
        SubmissionError: the first thing wrong, in one line naming the file and field.
    """
    path = Path(path)
    if not path.is_file():
        msg = f"{path}: prediction file is missing"
        raise SubmissionError(msg)
    size = path.stat().st_size
    if size > max_bytes:
        msg = f"{path}: {size / 2**20:.0f} MiB is over the {max_bytes / 2**20:.0f} MiB limit for prediction files"
        raise SubmissionError(msg)
    check_archive(path, max_bytes, str(path))
    try:
        arrays = read_npz(path)
    except FormatError as err:
        raise SubmissionError(str(err)) from err
    extra = sorted(set(arrays) - KNOWN_ARRAYS)
    if extra:
        msg = f"{path}: unknown arrays {extra} (allowed: {sorted(KNOWN_ARRAYS)})"
        raise SubmissionError(msg)
    meta = _metadata(path, arrays)
    if meta["protocol"] != protocol.name:
        msg = f"{path}: made for protocol '{meta['protocol']}', scoring '{protocol.name}'; predict again for it"
        raise SubmissionError(msg)
    for key, want in (("split", split), ("set", set_name)):
        if want is not None and meta[key] != want:
            msg = f"{path}: metadata.{key} is '{meta[key]}', scoring {key} '{want}'"
            raise SubmissionError(msg)
    for key in ("window_id", "joints"):
        if key not in arrays:
            msg = f"{path}: array '{key}' is missing"
            raise SubmissionError(msg)
    ids = arrays["window_id"]
    if ids.ndim != 1 or ids.dtype.kind != "U":
        msg = f"{path}: 'window_id' must be a (W,) string array, got {ids.dtype} {ids.shape}"
        raise SubmissionError(msg)
    order = _match_ids(path, ids, expected_ids)
    joints = _checked_joints(path, "joints", arrays["joints"], (ids.size, protocol.future, NUM_JOINTS, 3))
    samples, prob = _checked_samples(path, arrays, ids.size, protocol.future)
    return Prediction(
        window_ids=ids[order],
        joints=joints[order],
        samples=None if samples is None else samples[order],
        prob=None if prob is None else prob[order],
        metadata=meta,
    )


def _match_ids(path: Path, ids: NDArrayStr, expected: NDArrayStr) -> np.ndarray | slice:
    """Row order that puts the file's windows in `expected` order; every expected id exactly once."""
    unique, counts = np.unique(ids, return_counts=True)
    if (counts > 1).any():
        dup = unique[counts > 1]
        msg = f"{path}: window_id '{dup[0]}' appears {counts[counts > 1][0]} times ({dup.size} duplicated ids)"
        raise SubmissionError(msg)
    missing = np.setdiff1d(expected, ids)
    if missing.size:
        msg = f"{path}: {missing.size} window ids are missing, e.g. '{missing[0]}' (the set has {expected.size})"
        raise SubmissionError(msg)
    extra = np.setdiff1d(ids, expected)
    if extra.size:
        msg = f"{path}: {extra.size} window ids are not in the scored set, e.g. '{extra[0]}'"
        raise SubmissionError(msg)
    if np.array_equal(ids, expected):
        return slice(None)  # already in order (as realim writes them): no copy
    sorter = np.argsort(ids)
    return sorter[np.searchsorted(ids, expected, sorter=sorter)]


def _checked_joints(path: Path, key: str, a: np.ndarray, shape: tuple[int, ...]) -> NDArrayF32:
    if a.dtype != np.float32 or a.shape != shape:
        msg = f"{path}: '{key}' must be {shape} float32 (map frame, metres), got {a.dtype} {a.shape}"
        raise SubmissionError(msg)
    finite = np.isfinite(a)
    if finite.all():
        return a
    if np.isinf(a).any():
        msg = f"{path}: '{key}' holds {int(np.isinf(a).sum())} infinite values"
        raise SubmissionError(msg)
    if not finite[..., ROOT, :].all():
        msg = f"{path}: '{key}' has NaN in the root joint (17); every forecast needs a root"
        raise SubmissionError(msg)
    limbs = np.delete(finite, ROOT, axis=-2)
    if not (limbs.all() or not limbs.any()):
        msg = f"{path}: '{key}' has {int((~limbs).sum())} NaN values; only path-only files (every limb NaN) may"
        raise SubmissionError(msg)
    return a


def _checked_samples(
    path: Path, arrays: dict[str, np.ndarray], w: int, future: int
) -> tuple[NDArrayF32 | None, NDArrayF32 | None]:
    if ("samples" in arrays) != ("prob" in arrays):
        msg = f"{path}: 'samples' and 'prob' come together; the file has only one of them"
        raise SubmissionError(msg)
    if "samples" not in arrays:
        return None, None
    samples, prob = arrays["samples"], arrays["prob"]
    k = samples.shape[1] if samples.ndim == 5 else -1
    _checked_joints(path, "samples", samples, (w, k, future, NUM_JOINTS, 3))
    if prob.shape != (w, k) or prob.dtype.kind != "f" or not np.isfinite(prob).all() or (prob < 0).any():
        msg = f"{path}: 'prob' must be ({w}, {k}) non-negative floats, got {prob.dtype} {prob.shape}"
        raise SubmissionError(msg)
    sums = prob.sum(-1)
    if (bad := np.flatnonzero(np.abs(sums - 1.0) > PROB_TOL)).size:
        msg = f"{path}: 'prob' of window {bad[0]} sums to {sums[bad[0]]:.4f}, must be 1 (+-{PROB_TOL})"
        raise SubmissionError(msg)
    return samples, prob.astype(np.float32)
