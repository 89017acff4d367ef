"""16-bit depth PNGs for the simulated compressedDepth streams, deflated by ISA-L (python-isal).

A standard PNG (any reader decodes it to the same pixels): IHDR, one IDAT, IEND; every row Up-filtered, as
`compressed_depth_image_transport` writes through libpng with the Up filter. ISA-L deflates the filtered rows
about 6x faster than libpng's zlib (measured on 1280 x 720 rear depth: 4.4 ms against 27 ms, and 9 % smaller),
which was the largest cost of a rendered frame after the ray casting; the simulator writes one per camera frame.
"""

import struct
from typing import Final

import numpy as np
from isal import isal_zlib

__all__ = ["PNG_SIGNATURE", "encode_depth_png"]

PNG_SIGNATURE: Final = b"\x89PNG\r\n\x1a\n"
_FILTER_UP: Final = 2
_GREY_16: Final = (16, 0, 0, 0, 0)  # bit depth, colour type grey, deflate, adaptive filtering, no interlace


def _chunk(kind: bytes, data: bytes) -> bytes:
    """One PNG chunk: length, type, data, CRC-32 of type and data."""
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", isal_zlib.crc32(data, isal_zlib.crc32(kind)))


def encode_depth_png(depth_mm: np.ndarray, level: int = 1) -> bytes:
    """(H, W) uint16 depth, mm -> a 16-bit grey PNG, every row Up-filtered.

    Args:
        depth_mm: the image, millimetres (0 invalid).
        level: deflate level; ISA-L has levels 0-3 (higher ones take 3).
    """
    h, w = depth_mm.shape
    rows = np.ascontiguousarray(depth_mm, dtype=">u2").view(np.uint8).reshape(h, 2 * w)
    filtered = np.empty((h, 2 * w + 1), dtype=np.uint8)
    filtered[:, 0] = _FILTER_UP  # on row 0 Up adds a zero row above: the bytes as they are
    filtered[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])  # uint8 wraps modulo 256, as PNG's filter does
    idat = isal_zlib.compress(filtered.data, min(level, isal_zlib.ISAL_BEST_COMPRESSION))
    header = struct.pack(">II5B", w, h, *_GREY_16)
    return PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")
