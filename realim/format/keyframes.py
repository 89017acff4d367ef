"""Keyframe images of a sequence: the optional `keyframes/` folder of JPEGs, `<stamp>_<camera>.jpg`.

`<stamp>` is the image's header stamp, either seconds since the epoch with a decimal point
(`1700000012.533_rear.jpg`) or integer nanoseconds (`1700000012533000000_rear.jpg`, what realim writes);
`<camera>` is `front` or `rear`. Other files in the folder are ignored.
"""

import re
from dataclasses import dataclass
from enum import StrEnum, unique
from pathlib import Path
from typing import Final

import numpy as np

from realim.errors import FormatError
from realim.typing import NDArrayF64, NDArrayI64, NDArrayU8

__all__ = [
    "JPEG_MAGIC",
    "KEYFRAMES_DIR",
    "Camera",
    "Keyframe",
    "KeyframeSet",
    "find_keyframes",
    "parse_stamp_ns",
    "read_jpeg",
]

KEYFRAMES_DIR: Final = "keyframes"
_NAME: Final = re.compile(r"^(?P<stamp>[^_]+)_(?P<camera>front|rear)\.jpe?g$", re.IGNORECASE)
_NS_DIGITS: Final = 16  # an integer stamp this long is nanoseconds (seconds since 1970 have 10 digits)
JPEG_MAGIC: Final = b"\xff\xd8\xff"  # start of image


@unique
class Camera(StrEnum):
    """The robot's cameras that keyframes come from."""

    REAR = "rear"
    FRONT = "front"


@dataclass(frozen=True)
class KeyframeSet:
    """The keyframes of one camera, in time order.

    Attributes:
        camera: which camera.
        stamps_ns: (K,) int64 header stamps, nanoseconds since the epoch, increasing.
        paths: the K JPEG files.
    """

    camera: Camera
    stamps_ns: NDArrayI64
    paths: tuple[Path, ...]

    @property
    def stamps(self) -> NDArrayF64:
        """(K,) the stamps in seconds since the epoch."""
        return self.stamps_ns.astype(np.float64) * 1e-9

    def nearest(self, stamp_s: float) -> int:
        """Index of the keyframe nearest in time to a stamp."""
        return int(np.argmin(np.abs(self.stamps - stamp_s)))


@dataclass(frozen=True)
class Keyframe:
    """One camera image kept with a sequence, as the camera's driver compressed it.

    Attributes:
        stamp_ns: the image's header stamp, integer nanoseconds since the epoch (exact, as in the file name).
        camera: which camera took it.
        jpeg: the JPEG file's bytes.
    """

    stamp_ns: int
    camera: Camera
    jpeg: bytes

    def __post_init__(self) -> None:
        if not self.jpeg.startswith(JPEG_MAGIC):
            msg = f"keyframe {self.camera} at {self.stamp_s:.3f} s: not JPEG data (no FF D8 FF start of image)"
            raise FormatError(msg)

    @classmethod
    def at(cls, stamp_s: float, camera: Camera, jpeg: bytes) -> "Keyframe":
        """A keyframe stamped in float seconds (rounded to the nanosecond)."""
        return cls(round(stamp_s * 1e9), camera, jpeg)

    @property
    def stamp_s(self) -> float:
        """The stamp in seconds since the epoch."""
        return self.stamp_ns * 1e-9

    @property
    def name(self) -> str:
        """Its path inside the sequence folder."""
        return f"{KEYFRAMES_DIR}/{self.stamp_ns}_{self.camera.value}.jpg"


def parse_stamp_ns(text: str, where: Path) -> int:
    """A file-name stamp as integer nanoseconds since the epoch.

    Raises:
        FormatError: the text is not a decimal number.
    """
    if re.fullmatch(r"\d+", text) and len(text) >= _NS_DIGITS:
        return int(text)
    try:
        return round(float(text) * 1e9)
    except ValueError as err:
        msg = f"{where}: stamp '{text}' is not a number; name keyframes <seconds>_<front|rear>.jpg"
        raise FormatError(msg) from err


def find_keyframes(sequence_dir: Path) -> dict[Camera, KeyframeSet]:
    """The keyframes of a sequence folder, per camera; empty when it has no `keyframes/` folder.

    Raises:
        FormatError: a keyframe's name has a stamp that is not a number.
    """
    folder = Path(sequence_dir) / KEYFRAMES_DIR
    found: dict[Camera, list[tuple[int, Path]]] = {}
    if folder.is_dir():
        for path in sorted(folder.iterdir()):
            m = _NAME.match(path.name)
            if m is not None and path.is_file():
                found.setdefault(Camera(m["camera"].lower()), []).append((parse_stamp_ns(m["stamp"], path), path))
    out: dict[Camera, KeyframeSet] = {}
    for camera, items in found.items():
        items.sort(key=lambda item: item[0])
        stamps_ns = np.array([s for s, _ in items], dtype=np.int64)
        out[camera] = KeyframeSet(camera=camera, stamps_ns=stamps_ns, paths=tuple(p for _, p in items))
    return out


def read_jpeg(path: Path) -> NDArrayU8:
    """Decode a keyframe to (H, W, 3) uint8 RGB.

    Raises:
        FormatError: the file is not a readable image.
    """
    import cv2  # only sequences with keyframes need it

    bgr = cv2.imdecode(np.fromfile(path, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        msg = f"{path}: not a readable JPEG"
        raise FormatError(msg)
    return np.ascontiguousarray(bgr[..., ::-1])
