"""YOLOv8-pose-like 2D keypoints of the person in the rear camera's images.

Per image: the 17 COCO joints projected through the camera model (distortion included), pixel noise added,
a confidence drawn high for joints the camera sees and low for occluded ones (by the scene or the person's own
body, judged on the rendered depth), and, as ultralytics does, (u, v) set to (0, 0) where the confidence is
below 0.5. Whole detections are missed at random; the message is published some tens of milliseconds after
the image's stamp (inference time), which is the stamp its header carries.
"""

from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.errors import SimError
from realim.format.camera import PinholeCamera
from realim.sim.params import check_finite_nonnegative
from realim.sim.sensors import visible_points
from realim.typing import NDArrayF32, NDArrayF64, NDArrayFloat

__all__ = [
    "COCO",
    "CONF_CUTOFF",
    "JOINT_HALF_DEPTH_M",
    "NOISE_FREE",
    "Detection",
    "KeypointModel",
    "detect_person",
    "publish_latency_s",
]

COCO: Final = 17
CONF_CUTOFF: Final = 0.5  # ultralytics zeroes the coordinates of keypoints below this confidence
# Half-depth of the body at each COCO joint, metres: how far in front of a joint its own visible surface may
# lie before the joint counts as occluded (matches the capsule radii of realim.sim.sensors.BONES).
JOINT_HALF_DEPTH_M: Final = np.array(
    [0.02, 0.03, 0.03, 0.03, 0.03, 0.07, 0.07, 0.045, 0.045, 0.035, 0.035, 0.09, 0.09, 0.07, 0.07, 0.05, 0.05]
)


@dataclass(frozen=True)
class KeypointModel:
    """How the simulated detector errs.

    Attributes:
        pixel_sd_frac: standard deviation of the keypoint position noise as a fraction of the person's size in
            the image (square root of the box area), so errors scale with the person as a detector's do
            (0.01 is about 3 px for a person 2.5 m away at 1280x720; 0: exact projections).
        miss_rate: chance that the person is not detected in an image.
        latency_s: (low, high) delay of the published message after the image stamp.
        visible_conf: (low, high) confidence of joints the camera sees.
        occluded_conf: (low, high) confidence of occluded joints (the detector still infers many of them).
        min_keypoints: fewer joints than this inside the image: no detection.
    """

    pixel_sd_frac: float = 0.01
    miss_rate: float = 0.03
    latency_s: tuple[float, float] = (0.04, 0.09)
    visible_conf: tuple[float, float] = (0.7, 0.98)
    occluded_conf: tuple[float, float] = (0.3, 0.75)
    min_keypoints: int = 5

    def __post_init__(self) -> None:
        check_finite_nonnegative(self)
        if not (self.miss_rate <= 1 and self.visible_conf[1] <= 1 and self.occluded_conf[1] <= 1):
            msg = f"KeypointModel: miss_rate and confidences must lie in [0, 1], got {self}"
            raise SimError(msg)


NOISE_FREE: Final = KeypointModel(pixel_sd_frac=0.0, miss_rate=0.0)


@dataclass(frozen=True)
class Detection:
    """One person as the detector reports it.

    Attributes:
        keypoints: (17, 3) float32 u, v (pixels) and confidence; u = v = 0 where confidence < 0.5.
        box: (4,) float32 x1, y1, x2, y2 around the joints in the image, pixels.
        score: box confidence.
    """

    keypoints: NDArrayF32
    box: NDArrayF32
    score: float


def detect_person(
    joints_cam: NDArrayFloat,
    camera: PinholeCamera,
    depth_true_m: NDArrayF32,
    rng: np.random.Generator,
    model: KeypointModel = KeypointModel(),
) -> Detection | None:
    """The detector's output for one image.

    Args:
        joints_cam: (17, 3) COCO joints in the camera's optical frame, metres.
        camera: the camera model the image was made with.
        depth_true_m: (H, W) exact z-depth of the rendered image (person included), metres.
        rng: randomness of this image's detection.
        model: noise, misses and confidences.

    Returns:
        The detection, or None (missed, or too little of the person in the image).
    """
    uv, inside = camera.project(joints_cam)
    seen = visible_points(depth_true_m, uv, np.asarray(joints_cam, dtype=np.float64)[:, 2], JOINT_HALF_DEPTH_M) & inside
    missed = rng.random() < model.miss_rate
    if missed or inside.sum() < model.min_keypoints:
        return None
    conf = np.where(seen, rng.uniform(*model.visible_conf, COCO), rng.uniform(*model.occluded_conf, COCO))
    conf = np.where(inside, conf, 0.0)
    box_uv = uv[inside]
    size = box_uv.max(axis=0) - box_uv.min(axis=0)
    sd = model.pixel_sd_frac * float(np.sqrt(max(size[0] * size[1], 1.0)))
    noisy = uv + rng.normal(0.0, sd, uv.shape) if sd > 0 else uv
    keep = conf >= CONF_CUTOFF
    kp = np.column_stack([np.where(keep[:, None], noisy, 0.0), conf]).astype(np.float32)
    pad = 0.1 * size
    lo = np.clip(box_uv.min(axis=0) - pad, 0, [camera.width - 1, camera.height - 1])
    hi = np.clip(box_uv.max(axis=0) + pad, 0, [camera.width - 1, camera.height - 1])
    return Detection(keypoints=kp, box=np.concatenate([lo, hi]).astype(np.float32), score=float(rng.uniform(0.8, 0.95)))


def publish_latency_s(n: int, rng: np.random.Generator, model: KeypointModel) -> NDArrayF64:
    """(n,) delays of the keypoint messages after their image stamps, seconds."""
    return rng.uniform(*model.latency_s, n)
