"""2D keypoints of the person to follow: decoded from the keypoint message, or found by a detector.

A message (or a detector run on one rear colour image) holds every person seen; the converter follows one:
the highest-scoring person with at least `MIN_CONFIDENT` keypoints at or above the confidence cut-off.
"""

from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from realim.converters.detector import KeypointDetector
from realim.typing import NDArrayF32, NDArrayU8

__all__ = ["COCO", "MIN_CONFIDENT", "KeypointFrame", "follow_person", "people_in_image", "people_of_message"]

COCO: Final = 17
MIN_CONFIDENT: Final = 3  # a person with fewer confident keypoints is not followed


@dataclass(frozen=True)
class KeypointFrame:
    """One keypoint message (or detector run) reduced to the person followed.

    Attributes:
        stamp_ns: header stamp of the image the keypoints are in, rear camera clock, ns.
        uv: (17, 2) keypoints, source pixels ((0, 0) where dropped).
        conf: (17,) their confidences.
        camera: index of the rear camera model in force (`StreamResult.cameras`).
        person: whether a person was followed (False: no one, or no camera model seen yet).
    """

    stamp_ns: int
    uv: NDArrayF32
    conf: NDArrayF32
    camera: int
    person: bool


def people_of_message(msg: Any) -> tuple[NDArrayF32, NDArrayF32]:
    """The people of a decoded realim_msgs/PersonKeypoints message.

    Returns:
        (P, 17, 3) u, v (pixels), confidence per keypoint and (P,) person scores (1 where the message has none).
    """
    kp = np.asarray(msg.keypoints, dtype=np.float32)
    n = int(kp.size // (COCO * 3))
    scores = np.asarray(msg.scores, dtype=np.float32)
    if scores.size != n:
        scores = np.ones(n, np.float32)
    return kp[: n * COCO * 3].reshape(n, COCO, 3), scores


def people_in_image(detector: KeypointDetector, rgb: NDArrayU8) -> tuple[NDArrayF32, NDArrayF32]:
    """The people a detector finds in an (H, W, 3) RGB image, as `people_of_message` gives them."""
    people, scores = detector.detect(rgb)
    return np.asarray(people, np.float32).reshape(-1, COCO, 3), np.asarray(scores, np.float32)


def follow_person(people: NDArrayF32, scores: NDArrayF32, min_conf: float) -> tuple[NDArrayF32, NDArrayF32, bool]:
    """The person to follow: the highest-scoring one with enough confident keypoints.

    Args:
        people: (P, 17, 3) u, v, confidence per keypoint.
        scores: (P,) person scores.
        min_conf: confidence cut-off of a keypoint.

    Returns:
        (17, 2) keypoints, (17,) confidences, and whether anyone qualified (zeros if no one is in the image).
    """
    if people.shape[0] == 0:
        return np.zeros((COCO, 2), np.float32), np.zeros(COCO, np.float32), False
    good = (people[:, :, 2] >= min_conf).sum(axis=1)
    score = np.where(good >= MIN_CONFIDENT, scores, -1.0)
    best = int(np.argmax(score))
    return people[best, :, :2], people[best, :, 2], bool(score[best] >= 0)
