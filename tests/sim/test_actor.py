"""Actor bodies: mean proportions, sampling spread and determinism, fitting a body to a joint track."""

import dataclasses

import numpy as np
import pytest

from realim.errors import SimError
from realim.sim.actor import (
    EYE_HEIGHT_PER_STATURE,
    HEIGHT_RANGE_M,
    MEAN_PROPORTIONS,
    ActorBody,
    body_from_joints,
    mean_body,
    sample_actor,
)
from realim.sim.gait import GaitStyle, pose_walk
from realim.sim.walker import Walk

LENGTHS = tuple(MEAN_PROPORTIONS)


def standing_eye_height(body: ActorBody) -> float:
    """Eye height of the body standing upright, summed along its vertical chain."""
    chain = body.ankle_height_m + body.thigh_m + body.shin_m + body.torso_m + body.neck_m
    return chain + float(body.face_offsets_m()[1, 2])


def test_mean_body_has_the_published_proportions() -> None:
    body = mean_body(1.80)
    # de Leva (1996) joint-centre lengths, male/female mean: thigh 0.2275 H, shank 0.2494 H.
    assert body.leg_m == pytest.approx((0.2275 + 0.2494) * 1.80)
    assert body.shin_m / body.thigh_m == pytest.approx(1.096, abs=1e-3)
    assert body.ankle_height_m == pytest.approx(0.039 * 1.80)
    assert standing_eye_height(body) == pytest.approx(EYE_HEIGHT_PER_STATURE * 1.80)
    assert 0.05 * 1.8 < body.neck_m < 0.09 * 1.8  # what remains for the neck is anatomical


def test_face_template_is_a_plausible_head() -> None:
    face = mean_body(1.72).face_offsets_m()
    nose, left_eye, right_eye, left_ear, right_ear = face
    assert np.linalg.norm(left_eye - right_eye) == pytest.approx(0.064, abs=0.005)  # interpupillary distance
    assert np.linalg.norm(left_ear - right_ear) == pytest.approx(0.143, abs=0.01)
    assert nose[0] > left_eye[0] > left_ear[0]  # nose in front of the eyes in front of the ears
    assert left_eye[2] > nose[2] and left_eye[2] > left_ear[2]
    np.testing.assert_allclose(face[[1, 3], 1], -face[[2, 4], 1])  # symmetric about the mid-plane


def test_sampled_actors_spread_in_height_and_proportions() -> None:
    rng = np.random.default_rng(3)
    bodies = [sample_actor(rng) for _ in range(300)]
    heights = np.array([b.height_m for b in bodies])
    assert heights.min() >= HEIGHT_RANGE_M[0] and heights.max() <= HEIGHT_RANGE_M[1]
    assert heights.min() < 1.60 and heights.max() > 1.85  # the range is used, not just the mean
    ratios = np.array([[getattr(b, name) / (MEAN_PROPORTIONS[name] * b.height_m) for name in LENGTHS]
                       for b in bodies])  # fmt: skip
    vertical = np.isin(LENGTHS, ("ankle_height_m", "thigh_m", "shin_m", "torso_m"))
    assert np.all(np.abs(ratios[:, ~vertical] - 1.0) <= 0.075 + 1e-12)  # +-2.5 sd of 3 %
    assert np.all(np.abs(ratios[:, vertical] - 1.0) <= 0.12)  # and the shared factor fitting the stature
    assert np.all((ratios.std(axis=0) > 0.02) & (ratios.std(axis=0) < 0.04))
    # Proportions vary independently of each other (shin/thigh differs between actors).
    assert np.std([b.shin_m / b.thigh_m for b in bodies]) > 0.02
    for b in bodies:
        assert standing_eye_height(b) == pytest.approx(EYE_HEIGHT_PER_STATURE * b.height_m)


def test_sampling_is_deterministic_per_seed() -> None:
    same = [sample_actor(np.random.default_rng(11)) for _ in range(2)]
    assert same[0] == same[1]
    assert sample_actor(np.random.default_rng(12)) != same[0]


def test_body_from_joints_recovers_the_posing_body() -> None:
    body = sample_actor(np.random.default_rng(5))
    t = np.arange(300) / 30.0
    walk = Walk(t, np.stack([1.1 * t, 0.2 * t], axis=1), np.full(300, np.arctan2(0.2, 1.1)), np.zeros(300),
                np.zeros(300, np.uint8), 30.0)  # fmt: skip
    joints = pose_walk(walk, body, np.random.default_rng(0), style=GaitStyle()).joints_map
    fitted = body_from_joints(joints, height_m=body.height_m)
    for field in dataclasses.fields(ActorBody):
        assert getattr(fitted, field.name) == pytest.approx(getattr(body, field.name), abs=1e-6), field.name


def test_invalid_bodies_are_refused() -> None:
    body = mean_body()
    with pytest.raises(SimError, match=r"thigh_m=-0\.4 must be a positive length"):
        dataclasses.replace(body, thigh_m=-0.4)
    with pytest.raises(SimError, match=r"height_m=172\.0 is not a human stature"):
        dataclasses.replace(body, height_m=172.0)
    with pytest.raises(SimError, match="not a human stature"):
        mean_body(172.0)
    with pytest.raises(SimError, match=r"pass finite \(N, 18, 3\) joints"):
        body_from_joints(np.zeros((4, 17, 3)))
