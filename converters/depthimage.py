"""Aligned depth messages: decoding, and sampling only the pixels the lift needs.

- Raw `sensor_msgs/Image` (16UC1 mm, 32FC1 m) is viewed in place, honouring step and endianness.
- compressedDepth `sensor_msgs/CompressedImage` is a 12-byte header and a PNG (16UC1 depth, or quantised
  inverse depth for 32FC1); a plain PNG CompressedImage also occurs. For a 16-bit PNG whose rows use only the
  None and Up filters, the zlib stream is inflated (by ISA-L, about 3x faster than zlib on these PNGs) just up
  to the last row needed and only the needed columns are un-filtered (a column sum); any other PNG is decoded
  whole by OpenCV.
"""

import struct
from typing import Any, Final, cast

import cv2
import numpy as np
from isal import isal_zlib

from realim.converters.lift import window_pixels
from realim.errors import ConvertError
from realim.raw.rtabmap.codecs import PNG_MAGIC
from realim.typing import NDArrayBool, NDArrayF32, NDArrayFloat, NDArrayInt

__all__ = ["IMAGE", "decode_depth_message", "png16_pixels", "sample_depth"]

IMAGE: Final = "sensor_msgs/msg/Image"
_FILTER_NONE, _FILTER_UP = 0, 2
# python-isal's stub types `error` as an instance; it is the exception class (igzip_lib.IsalError)
_INFLATE_ERROR: Final = cast(type[Exception], isal_zlib.error)


def png16_pixels(png: bytes | memoryview, rows: NDArrayInt, cols: NDArrayInt) -> np.ndarray | None:
    """Values of some pixels of a 16-bit grey PNG, inflating only what they need.

    Args:
        png: the PNG file's bytes.
        rows: (K,) pixel rows, inside the image.
        cols: (K,) pixel columns, inside the image.

    Returns:
        (K,) uint16 values, or None when the PNG is not a plain 16-bit grey image with None/Up row filters
        (the caller then decodes it whole).
    """
    png = memoryview(png)  # slices below are views: the 0.5-2 MB payload is copied once, into the inflater
    pos, idat, header = 8, [], None
    while pos + 8 <= len(png):
        (length,) = struct.unpack_from(">I", png, pos)
        kind = bytes(png[pos + 4 : pos + 8])
        if kind == b"IHDR":
            header = struct.unpack_from(">IIBBBBB", png, pos + 8)
        elif kind == b"IDAT":
            idat.append(png[pos + 8 : pos + 8 + length])
        elif kind == b"IEND":
            break
        pos += 12 + length
    if header is None or header[2:] != (16, 0, 0, 0, 0) or rows.size == 0:
        return None
    width = header[0]
    stride = 1 + 2 * width
    last = int(rows.max()) + 1
    try:  # raw deflate after the 2-byte zlib header: the Adler-32 of a stream read only in part is never checked
        stream = idat[0] if len(idat) == 1 else memoryview(b"".join(idat))
        raw = isal_zlib.decompressobj(-isal_zlib.MAX_WBITS).decompress(stream[2:], last * stride)
    except _INFLATE_ERROR:
        return None
    if len(raw) < last * stride:
        return None
    lines = np.frombuffer(raw, dtype=np.uint8, count=last * stride).reshape(last, stride)
    filters = lines[:, 0].copy()
    filters[0] = _FILTER_NONE if filters[0] == _FILTER_UP else filters[0]  # Up on row 0 sees a zero row
    none = filters == _FILTER_NONE
    if not (none | (filters == _FILTER_UP)).all():
        return None
    # Up rows add the byte above (mod 256): a column's bytes are its running sum since the last None row.
    byte_cols = np.unique(np.concatenate([1 + 2 * cols, 2 + 2 * cols]))
    values = np.cumsum(lines[:, byte_cols], axis=0, dtype=np.uint8)
    if none[1:].any():  # a None row restarts the sum (encoders that pick filters per row)
        restart = np.maximum.accumulate(np.where(none, np.arange(last), 0))
        values -= np.where((restart > 0)[:, None], values[np.maximum(restart - 1, 0)], 0).astype(np.uint8)
    hi = values[rows, np.searchsorted(byte_cols, 1 + 2 * cols)].astype(np.uint16)
    lo = values[rows, np.searchsorted(byte_cols, 2 + 2 * cols)].astype(np.uint16)
    return (hi << 8) | lo  # PNG stores 16-bit samples big-endian


def _decode(msg: Any, msgtype: str) -> tuple[np.ndarray, float, memoryview | None]:
    """(image or None, unit in metres, the 16-bit PNG bytes when the whole image is not decoded yet)."""
    if msgtype == IMAGE:
        enc = str(msg.encoding)
        if enc not in {"16UC1", "mono16", "32FC1"}:
            msg_ = f"depth image encoding '{enc}' is not supported; expected 16UC1 (mm) or 32FC1 (m)"
            raise ConvertError(msg_)
        order = ">" if msg.is_bigendian else "<"
        dtype = np.dtype(f"{order}f4" if enc == "32FC1" else f"{order}u2")
        lines = np.frombuffer(msg.data, dtype=np.uint8).reshape(int(msg.height), int(msg.step))
        return lines[:, : int(msg.width) * dtype.itemsize].view(dtype), (1.0 if enc == "32FC1" else 0.001), None
    data = np.asarray(msg.data, dtype=np.uint8)
    fmt = str(msg.format)
    start = 12 if bytes(data[12:20]) == PNG_MAGIC else 0
    if bytes(data[start : start + 8]) != PNG_MAGIC:
        msg_ = f"depth CompressedImage format '{fmt}' is not PNG or compressedDepth PNG; realim reads those"
        raise ConvertError(msg_)
    if not (fmt.startswith("32FC1") and start == 12):
        return np.zeros((0, 0), np.uint16), 0.001, data[start:].data
    img = cv2.imdecode(data[start:], cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint16:
        msg_ = f"depth image ({fmt}) does not decode to 16-bit"
        raise ConvertError(msg_)
    a, b = struct.unpack_from("<ff", bytes(data[4:12]))  # quantised inverse depth: z = a / (q - b)
    q = img.astype(np.float32)
    with np.errstate(divide="ignore"):
        return np.where(q > 0, a / (q - b), 0.0).astype(np.float32), 1.0, None


def decode_depth_message(msg: Any, msgtype: str) -> tuple[np.ndarray, float]:
    """A whole depth image and its unit in metres (uint16 mm -> 0.001, float32 m -> 1).

    Raises:
        ConvertError: an encoding realim does not read, or a PNG that does not decode.
    """
    img, unit, png = _decode(msg, msgtype)
    if png is None:
        return img, unit
    full = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if full is None or full.dtype != np.uint16 or full.ndim != 2:
        msg_ = f"depth PNG ({msg.format}) does not decode to 16-bit single channel"
        raise ConvertError(msg_)
    return full, unit


def sample_depth(
    msg: Any, msgtype: str, uv: NDArrayFloat, valid: NDArrayBool, radius_px: int, shape: tuple[int, int]
) -> NDArrayF32:
    """Depth windows around keypoints, metres (see `realim.converters.lift.depth_windows`).

    Args:
        msg: the deserialised depth message.
        msgtype: its type.
        uv: (K, 2) keypoints, pixels.
        valid: (K,) which to sample.
        radius_px: half-size of the windows.
        shape: (H, W) of the image (from camera_info).

    Returns:
        (K, (2r + 1)^2) float32 depths, metres, 0 where invalid or off the image.

    Raises:
        ConvertError: an encoding realim does not read (found at the first frame with a keypoint to sample).
    """
    rows, cols, inside = window_pixels(uv, valid, radius_px, shape)
    values = np.zeros(rows.shape, dtype=np.float32)
    if not inside.any():  # no confident keypoint on the image: nothing to decode
        return values.reshape(len(uv), -1)
    img, unit, png = _decode(msg, msgtype)
    if png is not None:
        picked = png16_pixels(png, rows[inside], cols[inside])
        if picked is None:
            img, unit = decode_depth_message(msg, msgtype)
        else:
            values[inside] = picked * np.float32(unit)
            return values.reshape(len(uv), -1)
    values[inside] = img[rows[inside], cols[inside]].astype(np.float32) * np.float32(unit)
    return values.reshape(len(uv), -1)
