"""Encodings of rtabmap's database blobs (corelib Compression.cpp, CameraModel.cpp, rvl_codec.cpp).

All little-endian:
- transform: 12 float32, row-major 3x4 [R|t]; all zeros or NaN means null;
- compressData2 (grids, opt_*, statistics): zlib stream of the raw matrix bytes, then a 12-byte trailer
  int32 rows, cols, OpenCV type (depth + 8 * (channels - 1));
- calibration (rtabmap >= 0.18), per mono model: 11 int32 [version major, minor, patch, type 0 mono, width,
  height, #K, #D, #R, #P, #local], K D R P float64, local transform (base -> optical) 12 float32; models are
  concatenated; 0.11-0.17 stored 18 float32 [fx fy cx cy width height | local];
- image: cv::imencode JPEG of BGR; depth: 16-bit PNG (mm), PNG of 8UC4 aliasing float32 (m), or RVL
  ("DEPTHRVL", uint32 cols, rows, then the RVL bitstream), told apart by the first bytes.
"""

import struct
import zlib
from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np

from realim.errors import ConvertError
from realim.typing import NDArrayF32, NDArrayF64, NDArrayU8

__all__ = [
    "PNG_MAGIC",
    "RVL_MAGIC",
    "Calibration",
    "CorruptBlobError",
    "compress_data",
    "compress_string",
    "cv_type",
    "decode_calibration",
    "decode_depth",
    "decode_image",
    "decode_transform",
    "decode_transforms",
    "encode_calibration",
    "encode_image",
    "encode_png16",
    "encode_transform",
    "rvl_decode",
    "rvl_encode",
    "uncompress_data",
    "uncompress_string",
]

CV_8U, CV_8S, CV_16U, CV_16S, CV_32S, CV_32F, CV_64F = range(7)
_CV_DTYPES: Final = {
    CV_8U: "u1",
    CV_8S: "i1",
    CV_16U: "<u2",
    CV_16S: "<i2",
    CV_32S: "<i4",
    CV_32F: "<f4",
    CV_64F: "<f8",
}
_DEPTH_OF_KIND: Final = {(np.dtype(v).kind, np.dtype(v).itemsize): k for k, v in _CV_DTYPES.items()}
RVL_MAGIC: Final = b"DEPTHRVL"
PNG_MAGIC: Final = b"\x89PNG\r\n\x1a\n"
_TRAILER: Final = struct.Struct("<iii")
_MONO_HEADER: Final = struct.Struct("<11i")
_LEGACY_FLOATS: Final = 18
_VLE_LIMITS: Final = 8 ** np.arange(1, 11, dtype=np.int64)  # a value needs one more nibble past each


class CorruptBlobError(ConvertError):
    """A database blob does not decode."""


def cv_type(dtype: np.dtype, channels: int) -> int:
    """OpenCV type code of a dtype and channel count (CV_32FC3 = 21, ...)."""
    dt = np.dtype(dtype)
    return _DEPTH_OF_KIND[(dt.kind, dt.itemsize)] + 8 * (channels - 1)


def encode_transform(T: NDArrayF64) -> bytes:
    """(4, 4) transform -> 48-byte blob (3x4 float32, row-major)."""
    return np.ascontiguousarray(np.asarray(T)[:3, :4], dtype="<f4").tobytes()


def decode_transform(blob: bytes | None) -> NDArrayF64 | None:
    """48-byte blob -> (4, 4) float64 transform, or None for a null (all-zero, NaN or missing) transform.

    Raises:
        CorruptBlobError: the blob is not 48 bytes.
    """
    if blob is None:
        return None
    if len(blob) != 48:
        msg = f"transform blob has {len(blob)} bytes, expected 48"
        raise CorruptBlobError(msg)
    m = np.frombuffer(blob, dtype="<f4").astype(np.float64).reshape(3, 4)
    if not np.isfinite(m).all() or not m.any():
        return None
    T = np.eye(4)
    T[:3] = m
    return T


def decode_transforms(values: NDArrayF32) -> NDArrayF64:
    """(12N,) float32 row-major 3x4 matrices (as opt_poses holds them) -> (N, 4, 4) float64."""
    n = values.size // 12
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3] = values[: 12 * n].astype(np.float64).reshape(n, 3, 4)
    return T


def compress_data(array: np.ndarray, *, channels: int = 1) -> bytes:
    """rtabmap's compressData2: zlib of the raw bytes + trailer (rows, cols, type).

    Args:
        array: (rows, cols * channels) or (rows, cols, channels) matrix, or a 1D row.
        channels: channel count when `array` is 2D or 1D.
    """
    a = np.asarray(array)
    if a.ndim == 1:
        a = a[None]
    if a.ndim == 3:
        channels = a.shape[2]
    rows, cols = a.shape[0], (a.shape[1] if a.ndim == 3 else a.shape[1] // channels)
    raw = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<")).tobytes()
    return zlib.compress(raw) + _TRAILER.pack(rows, cols, cv_type(a.dtype, channels))


def uncompress_data(blob: bytes) -> np.ndarray:
    """compressData2 blob -> (rows, cols, channels) array of the stored type.

    Raises:
        CorruptBlobError: not zlib, no 12-byte trailer, or a size that disagrees with it.
    """
    inflater = zlib.decompressobj()
    try:
        raw = inflater.decompress(blob)
    except zlib.error as err:
        msg = f"compressed blob does not inflate ({err})"
        raise CorruptBlobError(msg) from err
    trailer = inflater.unused_data
    if not inflater.eof or len(trailer) != _TRAILER.size:
        msg = f"compressed blob has no 12-byte rows/cols/type trailer ({len(trailer)} bytes after the stream)"
        raise CorruptBlobError(msg)
    rows, cols, code = _TRAILER.unpack(trailer)
    depth, channels = code & 7, (code >> 3) + 1
    if depth not in _CV_DTYPES or rows < 0 or cols < 0:
        msg = f"compressed blob has an invalid trailer (rows {rows}, cols {cols}, type {code})"
        raise CorruptBlobError(msg)
    dtype = np.dtype(_CV_DTYPES[depth])
    if len(raw) != rows * cols * channels * dtype.itemsize:
        msg = f"compressed blob holds {len(raw)} bytes, its trailer says {rows}x{cols}x{channels} {dtype}"
        raise CorruptBlobError(msg)
    return np.frombuffer(raw, dtype=dtype).reshape(rows, cols, channels)


def compress_string(text: str) -> bytes:
    """A string as rtabmap stores it: 1 x (len + 1) CV_8SC1 with the trailing NUL, compressData2."""
    return compress_data(np.frombuffer(text.encode() + b"\0", dtype=np.int8))


def uncompress_string(blob: bytes) -> str:
    """Inverse of `compress_string`."""
    return uncompress_data(blob).astype(np.uint8).tobytes().rstrip(b"\0").decode(errors="replace")


@dataclass(frozen=True)
class Calibration:
    """One mono camera model of a node (rtabmap CameraModel).

    Attributes:
        width: image width, pixels (0 when unknown).
        height: image height, pixels.
        K: (3, 3) intrinsic matrix.
        D: (n,) distortion; n = 5 plumb_bob, 6 equidistant (k1 k2 p1 p2 k3 k4), 8/12/14 rational.
        T_base_optical: (4, 4) local transform: the optical frame (z forward, x right, y down) in base.
        version: rtabmap version that wrote it.
    """

    width: int
    height: int
    K: NDArrayF64
    D: NDArrayF64
    T_base_optical: NDArrayF64
    version: tuple[int, int, int] = (0, 20, 0)


def encode_calibration(cal: Calibration) -> bytes:
    """A mono model as rtabmap >= 0.18 serialises it (372 bytes with 5 distortion coefficients)."""
    R = np.eye(3)
    P = np.zeros((3, 4))
    P[:, :3] = cal.K
    header = _MONO_HEADER.pack(*cal.version, 0, cal.width, cal.height, 9, cal.D.size, 9, 12, 12)
    doubles = np.concatenate([cal.K.ravel(), cal.D.ravel(), R.ravel(), P.ravel()]).astype("<f8").tobytes()
    return header + doubles + encode_transform(cal.T_base_optical)


def decode_calibration(blob: bytes) -> list[Calibration]:
    """All mono models of a calibration blob (current and 0.11-0.17 legacy layouts).

    Raises:
        CorruptBlobError: truncated, stereo, or inconsistent sizes.
    """
    if len(blob) == 4 * _LEGACY_FLOATS:
        v = np.frombuffer(blob, dtype="<f4").astype(np.float64)
        K = np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])
        T = decode_transform(blob[24:])
        return [Calibration(int(v[4]), int(v[5]), K, np.zeros(0), T if T is not None else np.eye(4), (0, 17, 0))]
    models, pos = [], 0
    while pos < len(blob):
        if len(blob) - pos < _MONO_HEADER.size:
            msg = f"calibration blob is truncated at byte {pos} of {len(blob)}"
            raise CorruptBlobError(msg)
        h = _MONO_HEADER.unpack_from(blob, pos)
        if h[3] != 0:
            msg = f"calibration blob holds a stereo model (type {h[3]}); realim reads RGB-D (mono) databases"
            raise CorruptBlobError(msg)
        nk, nd, nr, np_, nl = h[6:11]
        if (nk, nr, np_) != (9, 9, 12) or nl not in (0, 12) or nd not in (0, 4, 5, 6, 8, 12, 14):
            msg = f"calibration blob has unexpected sizes K {nk}, D {nd}, R {nr}, P {np_}, local {nl}"
            raise CorruptBlobError(msg)
        size = _MONO_HEADER.size + 8 * (nk + nd + nr + np_) + 4 * nl
        if len(blob) - pos < size:
            msg = f"calibration blob is truncated ({len(blob) - pos} of {size} bytes of a model)"
            raise CorruptBlobError(msg)
        d = np.frombuffer(blob, dtype="<f8", count=nk + nd + nr + np_, offset=pos + _MONO_HEADER.size)
        local = decode_transform(blob[pos + size - 48 : pos + size]) if nl else None
        models.append(
            Calibration(
                h[4],
                h[5],
                d[:9].reshape(3, 3).copy(),
                d[9 : 9 + nd].copy(),
                local if local is not None else np.eye(4),
                (h[0], h[1], h[2]),
            )
        )
        pos += size
    if not models:
        msg = "calibration blob is empty"
        raise CorruptBlobError(msg)
    return models


def _vle_nibbles(values: np.ndarray) -> np.ndarray:
    """Variable-length nibbles of non-negative values: 3 bits each, least significant first, bit 3 = more."""
    v = values.astype(np.int64)
    count = 1 + (v[:, None] >= _VLE_LIMITS[None]).sum(axis=1)
    start = np.repeat(np.cumsum(count) - count, count)
    k = np.arange(start.size) - start
    owner = np.repeat(v, count)
    more = k < np.repeat(count, count) - 1
    return (((owner >> (3 * k)) & 7) | (more << 3)).astype(np.uint32)


def rvl_encode(depth_mm: np.ndarray) -> bytes:
    """16-bit depth (mm, 0 invalid) -> rtabmap's RVL blob: "DEPTHRVL", uint32 cols, uint32 rows, bitstream.

    The bitstream is Wilson's RVL: runs of (zero count, non-zero count, zig-zag deltas of the non-zero values
    to the previous non-zero value), each a VLE of nibbles packed 8 per little-endian 32-bit word, first
    nibble in the top bits; the last word is left-aligned.
    """
    d = np.ascontiguousarray(depth_mm, dtype=np.uint16)
    flat = d.ravel()
    nz = flat != 0
    edges = np.flatnonzero(np.diff(nz.astype(np.int8))) + 1
    bounds = np.concatenate([[0], edges, [flat.size]])
    lengths = np.diff(bounds)
    if flat.size and nz[0]:  # every pair starts with a zero run, possibly empty
        lengths = np.concatenate([[0], lengths])
    if lengths.size % 2:  # the last pair may end without a non-zero run
        lengths = np.concatenate([lengths, [0]])
    zeros, nonzeros = lengths[0::2], lengths[1::2]
    values = flat[nz].astype(np.int32)
    delta = np.diff(values, prepend=0)
    zigzag = ((delta << 1) ^ (delta >> 31)).astype(np.int64)
    pair_start = np.cumsum(2 + nonzeros) - (2 + nonzeros)
    stream = np.empty(2 * zeros.size + values.size, dtype=np.int64)
    is_count = np.zeros(stream.size, dtype=bool)
    is_count[pair_start] = is_count[pair_start + 1] = True
    stream[pair_start], stream[pair_start + 1] = zeros, nonzeros
    stream[~is_count] = zigzag
    nibbles = _vle_nibbles(stream)
    nibbles = np.concatenate([nibbles, np.zeros(-nibbles.size % 8, dtype=np.uint32)]).reshape(-1, 8)
    words = (nibbles << (28 - 4 * np.arange(8, dtype=np.uint32))).sum(axis=1, dtype=np.uint32)
    return RVL_MAGIC + struct.pack("<II", d.shape[1], d.shape[0]) + words.astype("<u4").tobytes()


def rvl_decode(blob: bytes) -> np.ndarray:
    """rtabmap RVL blob -> (rows, cols) uint16 depth, mm.

    Raises:
        CorruptBlobError: bad magic, or a bitstream that does not fill the image.
    """
    if blob[:8] != RVL_MAGIC or len(blob) < 16:
        msg = "depth blob is not RVL (no DEPTHRVL header)"
        raise CorruptBlobError(msg)
    cols, rows = struct.unpack_from("<II", blob, 8)
    n = rows * cols
    body = blob[16 : 16 + (len(blob) - 16) // 4 * 4]
    words = np.frombuffer(body, dtype="<u4")
    nib = ((words[:, None] >> (28 - 4 * np.arange(8, dtype=np.uint32))) & 0xF).ravel().astype(np.int64)
    last = (nib & 8) == 0  # the nibble that ends a value; trailing padding nibbles are zero values
    if not last.any():
        msg = "RVL depth stream holds no complete value"
        raise CorruptBlobError(msg)
    nib = nib[: np.flatnonzero(last)[-1] + 1]
    last = last[: nib.size]
    group = np.cumsum(last) - last  # index of the value each nibble belongs to
    starts = np.flatnonzero(np.concatenate([[True], last[:-1]]))
    k = np.arange(nib.size) - starts[group]
    values = np.add.reduceat((nib & 7) << (3 * k), starts)
    # Walk the (zeros, non-zeros, values...) pairs: a loop over runs, not pixels.
    zero_runs, value_runs, pos, filled, vals = [], [], 0, 0, values.tolist()
    while filled < n:
        if pos + 1 >= len(vals):
            msg = f"RVL depth stream ends after {filled} of {n} pixels"
            raise CorruptBlobError(msg)
        z, nzc = vals[pos], vals[pos + 1]
        zero_runs.append(z)
        value_runs.append(nzc)
        filled += z + nzc
        pos += 2 + nzc
    if filled != n or pos > len(vals):
        msg = f"RVL depth stream decodes to {filled} pixels, expected {n}"
        raise CorruptBlobError(msg)
    z_arr, v_arr = np.array(zero_runs), np.array(value_runs)
    pair_start = np.cumsum(2 + v_arr) - (2 + v_arr)
    is_value = np.ones(pos, dtype=bool)
    is_value[pair_start] = is_value[pair_start + 1] = False
    zz = values[:pos][is_value]
    delta = (zz >> 1) ^ -(zz & 1)
    mask = np.repeat(np.tile([False, True], z_arr.size), np.column_stack([z_arr, v_arr]).ravel())
    out = np.zeros(n, dtype=np.uint16)
    out[mask] = np.cumsum(delta).astype(np.uint16)
    return out.reshape(rows, cols)


def encode_png16(depth_mm: np.ndarray, *, level: int = 3, fast: bool = False) -> bytes:
    """16-bit single-channel PNG (what rtabmap <= 0.21.9 stores for depth, and compressedDepth wraps).

    `fast` uses the Up filter on every row with run-length zlib, about twice as fast to encode as libpng's
    adaptive filters, for a file any PNG reader decodes.
    """
    params = [cv2.IMWRITE_PNG_COMPRESSION, level]
    if fast:
        params += [
            cv2.IMWRITE_PNG_FILTER,
            cv2.IMWRITE_PNG_FILTER_UP,
            cv2.IMWRITE_PNG_STRATEGY,
            cv2.IMWRITE_PNG_STRATEGY_RLE,
        ]
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(depth_mm, dtype=np.uint16), params)
    if not ok:
        msg = "OpenCV could not encode a 16-bit PNG"
        raise ConvertError(msg)
    return buf.tobytes()


def decode_depth(blob: bytes) -> NDArrayF32:
    """A stored depth image -> (rows, cols) float32 metres, 0 where invalid (RVL, 16-bit PNG, float PNG).

    Raises:
        CorruptBlobError: an unknown or undecodable format.
    """
    if blob[:8] == RVL_MAGIC:
        return rvl_decode(blob).astype(np.float32) * np.float32(0.001)
    if blob[:8] != PNG_MAGIC:
        msg = f"depth blob is neither RVL nor PNG (starts {blob[:8]!r})"
        raise CorruptBlobError(msg)
    img = cv2.imdecode(np.frombuffer(blob, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        msg = "depth PNG does not decode"
        raise CorruptBlobError(msg)
    if img.dtype == np.uint16 and img.ndim == 2:
        return img.astype(np.float32) * np.float32(0.001)
    if img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 4:  # float32 metres aliased as 8UC4
        return np.ascontiguousarray(img).view("<f4")[..., 0].copy()
    msg = f"depth PNG has type {img.dtype} x {img.shape[2] if img.ndim == 3 else 1}; expected 16UC1 or 8UC4"
    raise CorruptBlobError(msg)


def encode_image(rgb: NDArrayU8, *, quality: int = 95) -> bytes:
    """RGB image -> JPEG of its BGR channels, as rtabmap stores images."""
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)  # 20x faster than copying a reversed view
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        msg = "OpenCV could not encode a JPEG"
        raise ConvertError(msg)
    return buf.tobytes()


def decode_image(blob: bytes) -> NDArrayU8:
    """A stored (BGR) JPEG/PNG image -> (rows, cols, 3) uint8 RGB.

    Raises:
        CorruptBlobError: it does not decode.
    """
    img = cv2.imdecode(np.frombuffer(blob, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        msg = "image blob does not decode as JPEG or PNG"
        raise CorruptBlobError(msg)
    return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), dtype=np.uint8)  # 5x faster than a reversed view
