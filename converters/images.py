"""Rear colour image messages: RGB pixels (for a detector) and JPEG bytes (for keyframe images)."""

from typing import Any, Final

import numpy as np

from realim.converters.topics import COMPRESSED, IMAGE
from realim.errors import ConvertError
from realim.format.keyframes import JPEG_MAGIC
from realim.raw.bags import Message
from realim.raw.rtabmap.codecs import CorruptBlobError, decode_image, encode_image
from realim.typing import NDArrayU8

__all__ = ["JPEG_QUALITY", "jpeg_of", "rgb_of"]

JPEG_QUALITY: Final = 90  # for keyframes re-encoded from raw images


def rgb_of(msg: Any, m: Message) -> NDArrayU8:
    """(H, W, 3) RGB of a decoded sensor_msgs/Image (rgb8/bgr8) or CompressedImage.

    Args:
        msg: the decoded message.
        m: the message as read (topic, type, stamp).

    Raises:
        ConvertError: a raw image in another encoding, or a compressed image that does not decode.
    """
    if m.msgtype == IMAGE:
        if str(msg.encoding) not in {"rgb8", "bgr8"}:
            text = f"{m.topic}: colour image encoding '{msg.encoding}' is not supported; detectors read rgb8, bgr8"
            raise ConvertError(text)
        rows = np.frombuffer(msg.data, np.uint8).reshape(int(msg.height), int(msg.step))
        pixels = rows[:, : 3 * int(msg.width)].reshape(int(msg.height), int(msg.width), 3)
        return np.ascontiguousarray(pixels[..., ::-1] if str(msg.encoding) == "bgr8" else pixels)
    try:
        return decode_image(bytes(msg.data))
    except CorruptBlobError as err:
        text = f"{m.topic}: a colour image at stamp {m.stamp_ns} ns does not decode; the recording is corrupt"
        raise ConvertError(text) from err


def jpeg_of(msg: Any, m: Message) -> bytes:
    """A colour image message as JPEG: a compressed image's own JPEG payload, else encoded from its pixels.

    Raises:
        ConvertError: as `rgb_of`, for an image that must be encoded.
    """
    if m.msgtype == COMPRESSED:
        data = bytes(msg.data)
        if data.startswith(JPEG_MAGIC):
            return data
    return encode_image(rgb_of(msg, m), quality=JPEG_QUALITY)
