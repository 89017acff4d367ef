"""The 18-joint skeleton of the authors' code: COCO-17 order, then joint 17 = hip centre, the root."""

from enum import IntEnum, unique
from typing import Final

import numpy as np

from realim.typing import NDArrayFloat

__all__ = [
    "DRAW_BONES",
    "JOINT_NAMES",
    "LAYOUT_NAME",
    "NUM_JOINTS",
    "RIGID_BONES",
    "ROOT",
    "Joint",
    "bone_lengths",
    "hip_center",
]


@unique
class Joint(IntEnum):
    """Joint indices; COCO-17 order (left before right), then the hip centre."""

    NOSE = 0
    LEFT_EYE = 1
    RIGHT_EYE = 2
    LEFT_EAR = 3
    RIGHT_EAR = 4
    LEFT_SHOULDER = 5
    RIGHT_SHOULDER = 6
    LEFT_ELBOW = 7
    RIGHT_ELBOW = 8
    LEFT_WRIST = 9
    RIGHT_WRIST = 10
    LEFT_HIP = 11
    RIGHT_HIP = 12
    LEFT_KNEE = 13
    RIGHT_KNEE = 14
    LEFT_ANKLE = 15
    RIGHT_ANKLE = 16
    HIP_CENTER = 17


NUM_JOINTS: Final = 18
ROOT: Final = int(Joint.HIP_CENTER)
LAYOUT_NAME: Final = "coco17+hip_center"
JOINT_NAMES: Final[tuple[str, ...]] = tuple(j.name.lower() for j in Joint)

# Pairs whose distance is fixed for a rigid-segment body: limbs, pelvis, shoulder girdle, torso sides and the
# head (a rigid body of nose, eyes and ears). Used to check a skeleton's bone lengths stay constant.
RIGID_BONES: Final[tuple[tuple[int, int], ...]] = (
    (Joint.LEFT_HIP, Joint.LEFT_KNEE),
    (Joint.LEFT_KNEE, Joint.LEFT_ANKLE),
    (Joint.RIGHT_HIP, Joint.RIGHT_KNEE),
    (Joint.RIGHT_KNEE, Joint.RIGHT_ANKLE),
    (Joint.LEFT_SHOULDER, Joint.LEFT_ELBOW),
    (Joint.LEFT_ELBOW, Joint.LEFT_WRIST),
    (Joint.RIGHT_SHOULDER, Joint.RIGHT_ELBOW),
    (Joint.RIGHT_ELBOW, Joint.RIGHT_WRIST),
    (Joint.LEFT_HIP, Joint.RIGHT_HIP),
    (Joint.LEFT_SHOULDER, Joint.RIGHT_SHOULDER),
    (Joint.LEFT_SHOULDER, Joint.LEFT_HIP),
    (Joint.RIGHT_SHOULDER, Joint.RIGHT_HIP),
    (Joint.NOSE, Joint.LEFT_EYE),
    (Joint.NOSE, Joint.RIGHT_EYE),
    (Joint.LEFT_EYE, Joint.RIGHT_EYE),
    (Joint.LEFT_EYE, Joint.LEFT_EAR),
    (Joint.RIGHT_EYE, Joint.RIGHT_EAR),
)

# The COCO drawing skeleton (what viewers draw as bones), 0-based.
DRAW_BONES: Final[tuple[tuple[int, int], ...]] = (
    (15, 13),
    (13, 11),
    (16, 14),
    (14, 12),
    (11, 12),
    (5, 11),
    (6, 12),
    (5, 6),
    (5, 7),
    (6, 8),
    (7, 9),
    (8, 10),
    (1, 2),
    (0, 1),
    (0, 2),
    (1, 3),
    (2, 4),
    (3, 5),
    (4, 6),
)


def hip_center(joints: NDArrayFloat) -> NDArrayFloat:
    """Root joint as the mean of the left and right hips.

    Args:
        joints: (..., 18, 3) or (..., 17, 3) joints, any frame.

    Returns:
        (..., 3) hip centre in the same frame; NaN where either hip is NaN.
    """
    return 0.5 * (joints[..., Joint.LEFT_HIP, :] + joints[..., Joint.RIGHT_HIP, :])


def bone_lengths(joints: NDArrayFloat, bones: tuple[tuple[int, int], ...] = RIGID_BONES) -> NDArrayFloat:
    """Length of each bone in each frame.

    Args:
        joints: (N, 18, 3) joints, metres.
        bones: pairs of joint indices.

    Returns:
        (N, B) lengths, metres.
    """
    a = np.array([b[0] for b in bones])
    b = np.array([b[1] for b in bones])
    return np.linalg.norm(joints[:, a] - joints[:, b], axis=-1)
