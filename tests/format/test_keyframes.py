from pathlib import Path

import cv2
import numpy as np
import pytest

from realim.errors import FormatError
from realim.format.keyframes import Camera, find_keyframes, parse_stamp_ns, read_jpeg


def write_jpeg(path: Path, rgb: tuple[int, int, int]) -> None:
    image = np.zeros((48, 64, 3), dtype=np.uint8)
    image[:] = rgb[::-1]  # OpenCV writes BGR
    assert cv2.imwrite(str(path), image)


def test_keyframes_are_grouped_by_camera_and_sorted_by_stamp(tmp_path: Path) -> None:
    folder = tmp_path / "keyframes"
    folder.mkdir()
    write_jpeg(folder / "1700000002.5_rear.jpg", (255, 0, 0))
    write_jpeg(folder / "1700000000500000000_rear.jpg", (0, 255, 0))
    write_jpeg(folder / "1700000001.0_front.JPEG", (0, 0, 255))
    (folder / "index.json").write_text("{}")
    (folder / "1700000001.0_side.jpg").write_bytes(b"")
    found = find_keyframes(tmp_path)
    assert set(found) == {Camera.REAR, Camera.FRONT}
    rear = found[Camera.REAR]
    np.testing.assert_allclose(rear.stamps, [1700000000.5, 1700000002.5])
    assert [p.name for p in rear.paths] == ["1700000000500000000_rear.jpg", "1700000002.5_rear.jpg"]
    assert rear.stamps_ns.tolist() == [1700000000500000000, 1700000002500000000]
    assert rear.nearest(1700000001.4) == 0 and rear.nearest(1700000001.6) == 1
    rgb = read_jpeg(rear.paths[1])
    assert rgb.shape == (48, 64, 3) and abs(int(rgb[..., 0].mean()) - 255) < 8 and rgb[..., 2].mean() < 8


def test_a_sequence_without_keyframes_has_none(tmp_path: Path) -> None:
    assert find_keyframes(tmp_path) == {}


def test_a_stamp_that_is_not_a_number_is_refused_in_one_line(tmp_path: Path) -> None:
    (tmp_path / "keyframes").mkdir()
    (tmp_path / "keyframes" / "noon_rear.jpg").write_bytes(b"")
    with pytest.raises(FormatError, match=r"noon_rear\.jpg: stamp 'noon' is not a number"):
        find_keyframes(tmp_path)
    assert parse_stamp_ns("1700000000", tmp_path) == 1_700_000_000 * 10**9  # 10 digits: seconds


def test_an_unreadable_jpeg_is_a_format_error(tmp_path: Path) -> None:
    bad = tmp_path / "1_rear.jpg"
    bad.write_bytes(b"not a jpeg")
    with pytest.raises(FormatError, match="not a readable JPEG"):
        read_jpeg(bad)
