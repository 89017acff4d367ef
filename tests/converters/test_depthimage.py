import struct
import zlib
from typing import Any

import cv2
import numpy as np
import pytest

from realim.converters.depthimage import decode_depth_message, png16_pixels, sample_depth
from realim.converters.lift import depth_windows
from realim.errors import ConvertError
from realim.raw.rosmsgs import RosVersion
from realim.raw.rtabmap.codecs import encode_png16
from realim.sim.rosout import COMPRESSED_DEPTH_HEADER, DEPTH_FORMAT, MessageFactory

F = MessageFactory(RosVersion.ROS1)
RNG = np.random.default_rng(0)
DEPTH = (RNG.normal(2500, 400, (60, 80))).clip(0, 65535).astype(np.uint16)
DEPTH[RNG.random(DEPTH.shape) < 0.05] = 0


def compressed(png: bytes, fmt: str = DEPTH_FORMAT, header: bytes = COMPRESSED_DEPTH_HEADER) -> tuple[Any, str]:
    return F.compressed_image(F.header(0, "cam"), fmt, header + png), "sensor_msgs/msg/CompressedImage"


def test_partial_png_decode_matches_opencv() -> None:
    rows, cols = RNG.integers(0, 60, 200), RNG.integers(0, 80, 200)
    up = encode_png16(DEPTH, level=1, fast=True)
    picked = png16_pixels(up, rows, cols)
    assert picked is not None and np.array_equal(picked, DEPTH[rows, cols])
    adaptive = encode_png16(DEPTH, level=6)  # libpng's adaptive filters: Sub/Avg/Paeth rows as well
    got = png16_pixels(adaptive, rows, cols)
    assert got is None or np.array_equal(got, DEPTH[rows, cols])
    assert png16_pixels(cv2.imencode(".png", DEPTH.astype(np.uint8))[1].tobytes(), rows, cols) is None  # 8-bit


def _png(chunk_rows: list[bytes], width: int) -> bytes:
    """A 16-bit grey PNG from already-filtered rows (filter byte + big-endian samples)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, len(chunk_rows), 16, 0, 0, 0, 0)
    body = chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"".join(chunk_rows))) + chunk(b"IEND", b"")
    return b"\x89PNG\r\n\x1a\n" + body


def test_partial_png_decode_with_none_rows_among_up_rows() -> None:
    be = DEPTH.astype(">u2").view(np.uint8).reshape(DEPTH.shape[0], -1)
    none_at = {0, 7, 8, 31}  # a None row restarts the running sum of the Up rows after it
    rows_out = [
        bytes([0]) + be[r].tobytes() if r in none_at else bytes([2]) + (be[r] - be[r - 1]).astype(np.uint8).tobytes()
        for r in range(DEPTH.shape[0])
    ]
    png = _png(rows_out, DEPTH.shape[1])
    whole = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert whole is not None and np.array_equal(whole, DEPTH)
    rows, cols = RNG.integers(0, 60, 300), RNG.integers(0, 80, 300)
    got = png16_pixels(png, rows, cols)
    assert got is not None and np.array_equal(got, DEPTH[rows, cols])


@pytest.mark.parametrize("fast", [True, False])
def test_samples_agree_with_whole_decode(fast: bool) -> None:
    uv = np.array([[10.0, 5.0], [79.0, 59.0], [40.0, 30.0]] + [[-5.0, 3.0]] * 14)
    valid = np.ones(17, dtype=bool)
    msg, kind = compressed(encode_png16(DEPTH, level=1, fast=fast))
    whole, unit = decode_depth_message(msg, kind)
    assert unit == 0.001 and np.array_equal(whole, DEPTH)
    got = sample_depth(msg, kind, uv, valid, 2, DEPTH.shape)
    assert np.allclose(got, depth_windows(DEPTH * np.float32(0.001), uv, valid, 2))
    assert not got[3:].any()  # off the image: nothing sampled


def test_raw_images_honour_step_and_endianness() -> None:
    padded = np.zeros((60, 96), dtype=">u2")
    padded[:, :80] = DEPTH
    msg = F.image(F.header(0, "cam"), padded, "16UC1")
    msg.width, msg.is_bigendian = 80, 1
    uv = np.array([[10.0, 5.0]] * 17)
    got = sample_depth(msg, "sensor_msgs/msg/Image", uv, np.ones(17, bool), 1, (60, 80))
    assert np.allclose(got[0], DEPTH[4:7, 9:12].ravel() * 0.001)
    metres = F.image(F.header(0, "cam"), DEPTH.astype("<f4") / 1000.0, "32FC1")
    assert np.allclose(
        sample_depth(metres, "sensor_msgs/msg/Image", uv, np.ones(17, bool), 1, (60, 80))[0],
        DEPTH[4:7, 9:12].ravel() * 0.001,
    )
    with pytest.raises(ConvertError, match="encoding 'rgb8' is not supported"):
        decode_depth_message(
            F.image(F.header(0, "cam"), np.zeros((4, 4, 3), np.uint8), "rgb8"), "sensor_msgs/msg/Image"
        )


def test_inverse_depth_and_bad_payloads() -> None:
    a, b = 100.0, 1.0  # z = a / (q - b)
    z = np.array([[2.0, 4.0], [0.0, 8.0]], dtype=np.float32)
    q = np.where(z > 0, a / np.where(z > 0, z, 1) + b, 0).round().astype(np.uint16)
    msg, kind = compressed(encode_png16(q), "32FC1; compressedDepth", struct.pack("<iff", 0, a, b))
    img, unit = decode_depth_message(msg, kind)
    assert unit == 1.0 and np.allclose(img, np.where(z > 0, a / (q - b), 0), rtol=1e-6)
    with pytest.raises(ConvertError, match="is not PNG or compressedDepth PNG"):
        decode_depth_message(*compressed(b"\xff\xd8\xff\xe0 jpeg"))
