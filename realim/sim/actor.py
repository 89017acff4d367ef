"""Actor bodies for Sim-IM: stature and the segment lengths of the 18-joint skeleton, sampled per actor."""

from dataclasses import dataclass, fields
from typing import Final

import numpy as np

from realim.errors import SimError
from realim.format.skeleton import ROOT, Joint
from realim.typing import NDArrayF64, NDArrayFloat

__all__ = [
    "EYE_HEIGHT_PER_STATURE",
    "FACE_JOINTS",
    "FACE_TEMPLATE",
    "HEIGHT_MEAN_M",
    "HEIGHT_RANGE_M",
    "HEIGHT_SD_M",
    "MEAN_PROPORTIONS",
    "PROPORTION_SD",
    "ActorBody",
    "body_from_joints",
    "mean_body",
    "sample_actor",
]

# Standing eye height as a fraction of stature (Winter 2009, fig. 4.1, after Drillis & Contini 1966).
EYE_HEIGHT_PER_STATURE: Final = 0.936
# Mean segment lengths as fractions of stature. Limbs are joint-centre lengths of de Leva (1996, J. Biomech.
# 29:1223), mean of his male and female tables; ankle height after Winter (2009, fig. 4.1). Breadths follow
# the COCO keypoint convention (annotators mark hips and shoulders wider than the joint centres): between
# the joint-centre separations and Winter's surface breadths (hip 0.191, shoulder 0.259).
MEAN_PROPORTIONS: Final[dict[str, float]] = {
    "ankle_height_m": 0.039,
    "thigh_m": 0.2275,
    "shin_m": 0.2494,
    "torso_m": 0.284,  # hip-joint centres (0.516) to shoulder-joint centres (0.800)
    "pelvis_width_m": 0.140,
    "shoulder_width_m": 0.215,
    "upper_arm_m": 0.1602,
    "forearm_m": 0.1534,
    "head_breadth_m": 0.083,  # tragion to tragion
    "neck_m": 0.0697,  # what remains between the shoulders and the eyes at 0.936 H (see FACE_TEMPLATE)
}
_VERTICAL: Final = ("ankle_height_m", "thigh_m", "shin_m", "torso_m")  # the standing chain below the neck
# Per-actor spread of each proportion (relative standard deviation) and of stature.
PROPORTION_SD: Final = 0.03
HEIGHT_MEAN_M: Final = 1.72
HEIGHT_SD_M: Final = 0.09
HEIGHT_RANGE_M: Final = (1.55, 1.95)

# Nose, left eye, right eye, left ear, right ear in the head frame (x forward, y left, z up) from the head
# pivot at the top of the neck, in units of head breadth: eyes 6.4 cm apart and 2 cm above the ear canals,
# nose tip 3.5 cm below the eyes, for a 14 cm head.
FACE_TEMPLATE: Final = np.array([
    [0.74, 0.0, 0.55],
    [0.60, 0.225, 0.80],
    [0.60, -0.225, 0.80],
    [0.0, 0.5, 0.65],
    [0.0, -0.5, 0.65],
])  # fmt: skip
FACE_JOINTS: Final = (Joint.NOSE, Joint.LEFT_EYE, Joint.RIGHT_EYE, Joint.LEFT_EAR, Joint.RIGHT_EAR)


@dataclass(frozen=True)
class ActorBody:
    """Stature and segment lengths of one actor, metres.

    Standing upright, the chain ankle_height + thigh + shin + torso + neck + eye offset of the face puts the
    eyes at EYE_HEIGHT_PER_STATURE * height for sampled bodies.

    Attributes:
        height_m: stature.
        pelvis_width_m: left hip to right hip (joints 11-12).
        thigh_m: hip to knee.
        shin_m: knee to ankle.
        ankle_height_m: ankle joint above the floor with the foot flat.
        torso_m: hip centre to shoulder centre.
        shoulder_width_m: left shoulder to right shoulder (joints 5-6).
        upper_arm_m: shoulder to elbow.
        forearm_m: elbow to wrist.
        neck_m: shoulder centre to the head pivot (top of the neck).
        head_breadth_m: ear to ear; scales FACE_TEMPLATE.
    """

    height_m: float
    pelvis_width_m: float
    thigh_m: float
    shin_m: float
    ankle_height_m: float
    torso_m: float
    shoulder_width_m: float
    upper_arm_m: float
    forearm_m: float
    neck_m: float
    head_breadth_m: float

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if not (np.isfinite(value) and value > 0.0):
                msg = f"ActorBody: {field.name}={value!r} must be a positive length in metres"
                raise SimError(msg)
        if not 0.5 <= self.height_m <= 2.5:
            msg = f"ActorBody: height_m={self.height_m!r} is not a human stature; pass metres (0.5-2.5)"
            raise SimError(msg)

    @property
    def leg_m(self) -> float:
        """Hip to ankle with the knee straight (thigh + shin), metres."""
        return self.thigh_m + self.shin_m

    def face_offsets_m(self) -> NDArrayF64:
        """(5, 3) nose, eyes, ears in the head frame (x forward, y left, z up) from the head pivot, metres."""
        return FACE_TEMPLATE * self.head_breadth_m


def mean_body(height_m: float = HEIGHT_MEAN_M) -> ActorBody:
    """The default actor: MEAN_PROPORTIONS at the given stature.

    Args:
        height_m: stature, metres.

    Raises:
        SimError: height_m is not a human stature.
    """
    return _body(height_m, {name: 1.0 for name in MEAN_PROPORTIONS})


def sample_actor(rng: np.random.Generator) -> ActorBody:
    """A random actor: stature ~ N(1.72, 0.09) m clipped to 1.55-1.95 m, each proportion scaled by
    N(1, 0.03) clipped to +-2.5 sd; then ankle height, thigh, shin and torso share one factor that puts the
    standing eye height at EYE_HEIGHT_PER_STATURE * height.

    Args:
        rng: source of randomness; the same state gives the same body.
    """
    height_m = float(np.clip(rng.normal(HEIGHT_MEAN_M, HEIGHT_SD_M), *HEIGHT_RANGE_M))
    factors = np.clip(rng.normal(1.0, PROPORTION_SD, len(MEAN_PROPORTIONS)), 1 - 2.5 * PROPORTION_SD,
                      1 + 2.5 * PROPORTION_SD)  # fmt: skip
    return _body(height_m, dict(zip(MEAN_PROPORTIONS, factors.tolist(), strict=True)))


def body_from_joints(joints_zup_m: NDArrayFloat, *, height_m: float | None = None) -> ActorBody:
    """The body whose segment lengths match a joint track (median over frames), e.g. a motion capture.

    Args:
        joints_zup_m: (N, 18, 3) joints, z up, floor at z = 0, metres; a walk, so the ankles touch the floor.
        height_m: stature; None estimates it as mean eye height / EYE_HEIGHT_PER_STATURE.

    Returns:
        The body; its neck is what remains between the shoulders and the eyes.

    Raises:
        SimError: the track is not (N, 18, 3) or the lengths are not those of a person.
    """
    joints = np.asarray(joints_zup_m, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (18, 3) or not np.isfinite(joints).all():
        msg = f"joint track: shape {joints.shape} or values unusable; pass finite (N, 18, 3) joints"
        raise SimError(msg)

    def length(a: tuple[Joint, ...], b: tuple[Joint, ...]) -> float:
        return float(np.median(np.linalg.norm(joints[:, list(a)] - joints[:, list(b)], axis=-1)))

    if height_m is None:
        height_m = float(joints[:, [Joint.LEFT_EYE, Joint.RIGHT_EYE], 2].mean() / EYE_HEIGHT_PER_STATURE)
    shoulder_centre = 0.5 * (joints[:, Joint.LEFT_SHOULDER] + joints[:, Joint.RIGHT_SHOULDER])
    lengths = {
        "pelvis_width_m": length((Joint.LEFT_HIP,), (Joint.RIGHT_HIP,)),
        "thigh_m": length((Joint.LEFT_HIP, Joint.RIGHT_HIP), (Joint.LEFT_KNEE, Joint.RIGHT_KNEE)),
        "shin_m": length((Joint.LEFT_KNEE, Joint.RIGHT_KNEE), (Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE)),
        "ankle_height_m": float(np.percentile(joints[:, [Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE], 2], 5)),
        "torso_m": float(np.median(np.linalg.norm(shoulder_centre - joints[:, ROOT], axis=-1))),
        "shoulder_width_m": length((Joint.LEFT_SHOULDER,), (Joint.RIGHT_SHOULDER,)),
        "upper_arm_m": length((Joint.LEFT_SHOULDER, Joint.RIGHT_SHOULDER), (Joint.LEFT_ELBOW, Joint.RIGHT_ELBOW)),
        "forearm_m": length((Joint.LEFT_ELBOW, Joint.RIGHT_ELBOW), (Joint.LEFT_WRIST, Joint.RIGHT_WRIST)),
        "head_breadth_m": length((Joint.LEFT_EAR,), (Joint.RIGHT_EAR,)) / (2.0 * FACE_TEMPLATE[3, 1]),
    }
    lengths["neck_m"] = _eye_height_gap(height_m, lengths)
    return ActorBody(height_m=height_m, **lengths)


def _body(height_m: float, factors: dict[str, float]) -> ActorBody:
    if not 0.5 <= height_m <= 2.5:
        msg = f"actor: height_m={height_m!r} is not a human stature; pass metres (0.5-2.5)"
        raise SimError(msg)
    lengths = {name: MEAN_PROPORTIONS[name] * factors[name] * height_m for name in MEAN_PROPORTIONS}
    below = sum(lengths[name] for name in _VERTICAL)
    scale = (below + _eye_height_gap(height_m, lengths)) / below
    lengths.update({name: lengths[name] * scale for name in _VERTICAL})
    return ActorBody(height_m=height_m, **lengths)


def _eye_height_gap(height_m: float, lengths: dict[str, float]) -> float:
    """How far the standing eyes sit below EYE_HEIGHT_PER_STATURE * height, metres (the neck counts if given)."""
    chain = sum(lengths[name] for name in (*_VERTICAL, "neck_m") if name in lengths)
    return float(EYE_HEIGHT_PER_STATURE * height_m - chain - FACE_TEMPLATE[1, 2] * lengths["head_breadth_m"])
