"""`realim convert`'s public API: one raw recording (ROS bags + rtabmap database) -> one canonical sequence.

The conversion is a chain of stages in modules of their own (`realim.converters.pipeline` lists them); this
module gathers what callers use. docs/convert.md is the user guide.
"""

from realim.converters.batch import find_recording
from realim.converters.keyframes import KEYFRAME_GAP_S, KEYFRAMES_PER_CAMERA, pick_keyframes
from realim.converters.options import ConvertOptions
from realim.converters.pipeline import convert_recording

__all__ = [
    "KEYFRAMES_PER_CAMERA",
    "KEYFRAME_GAP_S",
    "ConvertOptions",
    "convert_recording",
    "find_recording",
    "pick_keyframes",
]
