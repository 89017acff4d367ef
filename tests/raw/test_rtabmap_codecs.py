import struct
import zlib

import cv2
import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from realim.raw.rtabmap.codecs import (
    Calibration,
    CorruptBlobError,
    compress_data,
    compress_string,
    decode_calibration,
    decode_depth,
    decode_transform,
    encode_calibration,
    encode_png16,
    encode_transform,
    rvl_decode,
    rvl_encode,
    uncompress_data,
    uncompress_string,
)


def reference_rvl(depth: npt.NDArray[np.uint16]) -> bytes:
    """A line-by-line port of rtabmap's RvlCodec::CompressRVL (corelib/src/rvl_codec.cpp), as the oracle."""
    flat = [int(v) for v in np.asarray(depth, np.uint16).ravel()]
    words: list[int] = []
    state = {"word": 0, "n": 0}

    def vle(value: int) -> None:
        while True:
            nibble = value & 7
            value >>= 3
            if value:
                nibble |= 8
            state["word"] = ((state["word"] << 4) | nibble) & 0xFFFFFFFF
            state["n"] += 1
            if state["n"] == 8:
                words.append(state["word"])
                state["word"] = state["n"] = 0
            if not value:
                break

    i, previous, n = 0, 0, len(flat)
    while i != n:
        zeros = 0
        while i != n and flat[i] == 0:
            i += 1
            zeros += 1
        vle(zeros)
        nonzeros, p = 0, i
        while p != n and flat[p]:
            p += 1
            nonzeros += 1
        vle(nonzeros)
        for _ in range(nonzeros):
            current = flat[i]
            i += 1
            delta = current - previous
            vle(((delta << 1) ^ (delta >> 31)) & 0xFFFFFFFF)
            previous = current
    if state["n"]:
        words.append((state["word"] << (4 * (8 - state["n"]))) & 0xFFFFFFFF)
    h, w = np.asarray(depth).shape
    return b"DEPTHRVL" + struct.pack("<II", w, h) + struct.pack(f"<{len(words)}I", *words)


@settings(max_examples=60, deadline=None)
@given(
    arrays(
        np.uint16,
        st.tuples(st.integers(1, 12), st.integers(1, 12)),
        elements=st.one_of(st.just(0), st.integers(0, 65535)),
    )
)
def test_rvl_matches_rtabmaps_codec_and_round_trips(depth: npt.NDArray[np.uint16]) -> None:
    blob = rvl_encode(depth)
    assert blob == reference_rvl(depth)
    assert np.array_equal(rvl_decode(blob), depth)


def test_rvl_on_a_depth_image_with_holes() -> None:
    rng = np.random.default_rng(0)
    depth = rng.normal(2000, 300, (48, 64)).astype(np.uint16)
    depth[rng.random(depth.shape) < 0.1] = 0
    depth[:, :5] = 0
    blob = rvl_encode(depth)
    assert blob == reference_rvl(depth) and np.array_equal(rvl_decode(blob), depth)
    assert np.allclose(decode_depth(blob), depth * 0.001)
    with pytest.raises(CorruptBlobError, match="RVL depth stream"):
        rvl_decode(blob[: len(blob) // 2])


def test_transform_blob_is_3x4_float32_row_major() -> None:
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [1.5, -2.0, 0.25]
    blob = encode_transform(T)
    assert len(blob) == 48 and struct.unpack("<12f", blob)[3] == 1.5
    T_decoded = decode_transform(blob)
    assert T_decoded is not None and np.allclose(T_decoded, T)
    assert decode_transform(bytes(48)) is None and decode_transform(None) is None
    with pytest.raises(CorruptBlobError, match="48"):
        decode_transform(bytes(40))


def test_compress_data_is_zlib_plus_rows_cols_type_trailer() -> None:
    grid = np.array([[-1, 0, 100], [100, 0, -1]], dtype=np.int8)
    blob = compress_data(grid)
    assert blob[:2] == b"\x78\x9c"  # zlib, default level
    inflater = zlib.decompressobj()
    assert inflater.decompress(blob) == grid.tobytes()
    assert struct.unpack("<iii", inflater.unused_data) == (2, 3, 1)  # rows, cols, CV_8SC1
    assert np.array_equal(uncompress_data(blob)[..., 0], grid)
    cells = np.arange(12, dtype=np.float32).reshape(1, 4, 3)
    assert struct.unpack("<iii", compress_data(cells)[-12:]) == (1, 4, 21)  # CV_32FC3
    assert np.array_equal(uncompress_data(compress_data(cells)), cells)
    assert uncompress_string(compress_string("Grid/CellSize:0.05;")) == "Grid/CellSize:0.05;"
    for bad in (b"not zlib", zlib.compress(b"abc"), blob[:-4]):
        with pytest.raises(CorruptBlobError):
            uncompress_data(bad)


def test_calibration_blob_layout() -> None:
    K = np.array([[385.0, 0, 320.5], [0, 386.0, 240.25], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # base -> optical, rtabmap's default local transform
    T[:3, 3] = [0.25, 0.0, 1.2]
    blob = encode_calibration(Calibration(640, 480, K, np.array([0.1, -0.2, 0.0, 0.0, 0.05]), T, (0, 21, 13)))
    assert len(blob) == 372  # 11 int32 + (9 + 5 + 9 + 12) float64 + 12 float32
    header = struct.unpack_from("<11i", blob)
    assert header == (0, 21, 13, 0, 640, 480, 9, 5, 9, 12, 12)
    fx, cx, fy, cy = (struct.unpack_from("<d", blob, off)[0] for off in (44, 60, 76, 84))
    assert (fx, cx, fy, cy) == (385.0, 320.5, 386.0, 240.25)
    (model,) = decode_calibration(blob)
    assert model.width == 640 and np.allclose(model.K, K) and np.allclose(model.T_base_optical, T)
    assert len(decode_calibration(blob + blob)) == 2  # several models are concatenated
    legacy = np.array([385, 386, 320.5, 240.25, 640, 480, *T[:3].ravel()], dtype="<f4").tobytes()
    (old,) = decode_calibration(legacy)
    assert old.K[0, 0] == 385 and old.width == 640 and np.allclose(old.T_base_optical, T)
    with pytest.raises(CorruptBlobError, match="truncated"):
        decode_calibration(blob[:300])


def test_depth_formats_are_told_apart_by_their_first_bytes() -> None:
    depth = (np.arange(24, dtype=np.uint16).reshape(4, 6) * 100) + 500
    assert np.allclose(decode_depth(encode_png16(depth)), depth * 0.001)
    assert np.allclose(decode_depth(encode_png16(depth, level=1, fast=True)), depth * 0.001)
    metres = depth.astype(np.float32) * 0.001
    ok, png = cv2.imencode(".png", metres.view(np.uint8).reshape(4, 6, 4))  # float32 aliased as 8UC4
    assert ok and np.array_equal(decode_depth(png.tobytes()), metres)
    with pytest.raises(CorruptBlobError, match="neither RVL nor PNG"):
        decode_depth(b"JFIF....")
