"""Gait statistics: against an analytic walker whose every statistic is known, crab walking, errors."""

import numpy as np
import pytest
from shared_data import MOCAP as CAPTURE

from realim.errors import SimError
from realim.format.skeleton import ROOT, Joint
from realim.sim.actor import EYE_HEIGHT_PER_STATURE
from realim.sim.gait_stats import gait_statistics, steady_walking, step_events, torso_facing_rad

RATE = 30.0
THIGH, SHIN, UPPER_ARM, FOREARM, HIPS, SHOULDERS = 0.42, 0.44, 0.30, 0.27, 0.24, 0.36


def pendulum_walker(
    *,
    speed: float = 1.2,
    step_hz: float = 1.8,
    bob: float = 0.04,
    leg_swing_rad: float = 0.35,
    arm_swing_rad: float = 0.3,
    facing_offset_rad: float = 0.0,
    duration_s: float = 10.0,
    eye_z: float = 1.6,
    speed_profile: np.ndarray | None = None,
) -> np.ndarray:
    """(N, 18, 3) analytic walker heading along +x at 30 deg: straight pendulum legs swinging along the
    direction of travel (the ankles pass each other once per step), pendulum arms along the facing, a
    sinusoidal bob once per step, rigid hips, shoulders and face."""
    t = np.arange(round(duration_s * RATE)) / RATE
    heading = np.deg2rad(30.0)
    travel = np.array([np.cos(heading), np.sin(heading), 0.0])
    facing_yaw = heading + facing_offset_rad
    forward = np.array([np.cos(facing_yaw), np.sin(facing_yaw), 0.0])
    left = np.array([-np.sin(facing_yaw), np.cos(facing_yaw), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    distance = speed * t if speed_profile is None else np.cumsum(speed_profile) / RATE
    hip_z = 0.9 + 0.5 * bob * np.sin(2.0 * np.pi * step_hz * t)
    root = distance[:, None] * travel + hip_z[:, None] * up
    swing = np.sin(np.pi * step_hz * t)
    joints = np.zeros((t.size, 18, 3))
    for side, sign in ((0, 1.0), (1, -1.0)):
        hip = root + sign * 0.5 * HIPS * left
        leg = np.sin(sign * leg_swing_rad * swing)[:, None] * travel - np.cos(leg_swing_rad * swing)[:, None] * up
        joints[:, Joint.LEFT_HIP + side] = hip
        joints[:, Joint.LEFT_KNEE + side] = hip + THIGH * leg
        joints[:, Joint.LEFT_ANKLE + side] = hip + (THIGH + SHIN) * leg
        shoulder = root + sign * 0.5 * SHOULDERS * left + 0.5 * up
        arm = np.sin(-sign * arm_swing_rad * swing)[:, None] * forward - np.cos(arm_swing_rad * swing)[:, None] * up
        joints[:, Joint.LEFT_SHOULDER + side] = shoulder
        joints[:, Joint.LEFT_ELBOW + side] = shoulder + UPPER_ARM * arm
        joints[:, Joint.LEFT_WRIST + side] = shoulder + (UPPER_ARM + FOREARM) * arm
        joints[:, Joint.LEFT_EYE + side] = root + (eye_z - 0.9) * up + 0.08 * forward + sign * 0.03 * left
        joints[:, Joint.LEFT_EAR + side] = root + (eye_z - 0.92) * up + sign * 0.07 * left
    joints[:, Joint.NOSE] = root + (eye_z - 0.93) * up + 0.1 * forward
    joints[:, ROOT] = 0.5 * (joints[:, Joint.LEFT_HIP] + joints[:, Joint.RIGHT_HIP])
    return joints


def test_every_statistic_of_an_analytic_walker() -> None:
    stats = gait_statistics(pendulum_walker(), RATE)
    leg = THIGH + SHIN
    assert stats.speed_mps == pytest.approx(1.2, rel=1e-6)
    assert stats.step_frequency_hz == pytest.approx(1.8, rel=0.01)
    assert stats.hip_height_m == pytest.approx(0.9, abs=1e-3)
    assert stats.height_m == pytest.approx(1.6 / EYE_HEIGHT_PER_STATURE, rel=1e-3)
    assert stats.hip_height_ratio == pytest.approx(0.9 / stats.height_m, rel=1e-3)
    assert stats.pelvis_bob_m == pytest.approx(0.04, rel=0.03)  # 30 Hz samples miss the very peaks
    # Wrist fore-aft relative to the pelvis: (upper arm + forearm) sin(+-0.3 rad), peak to peak.
    assert stats.arm_swing_m == pytest.approx(2.0 * (UPPER_ARM + FOREARM) * np.sin(0.3), rel=0.03)
    assert stats.shin_thigh_ratio == pytest.approx(SHIN / THIGH)
    assert stats.forearm_upper_arm_ratio == pytest.approx(FOREARM / UPPER_ARM)
    assert stats.leg_height_ratio == pytest.approx(leg / stats.height_m)
    assert stats.shoulder_hip_width_ratio == pytest.approx(SHOULDERS / HIPS)


def test_given_height_replaces_the_eye_estimate() -> None:
    stats = gait_statistics(pendulum_walker(), RATE, height_m=1.8)
    assert stats.height_m == 1.8
    assert stats.hip_height_ratio == pytest.approx(0.9 / 1.8, abs=1e-3)


@pytest.mark.parametrize("step_hz", [1.2, 1.8, 2.4])
def test_step_events_fall_where_the_ankles_pass(step_hz: float) -> None:
    events = step_events(pendulum_walker(step_hz=step_hz), RATE)
    # The ankles pass each other at t = k / step_hz (sin(pi f t) = 0). Within 1.25 s of the ends the running
    # mean the separation is measured against is one-sided, which may shift an event by a fraction of a frame.
    expected = np.arange(0, np.ceil(10.0 * step_hz)) / step_hz * RATE
    inner = (events > 1.25 * RATE) & (events < 8.75 * RATE)
    np.testing.assert_allclose(events[inner], expected[(expected > 1.25 * RATE) & (expected < 8.75 * RATE)],
                               atol=0.05)  # fmt: skip
    assert np.abs(events[~inner] - expected[np.abs(events[~inner, None] - expected).argmin(axis=1)]).max() < 1.5


def test_crab_walking_steps_are_counted_along_the_travel_direction() -> None:
    stats = gait_statistics(pendulum_walker(facing_offset_rad=np.deg2rad(80.0), step_hz=2.2), RATE)
    assert stats.step_frequency_hz == pytest.approx(2.2, rel=0.01)


def test_torso_facing_follows_the_hip_and_shoulder_lines() -> None:
    joints = pendulum_walker(facing_offset_rad=np.deg2rad(-50.0))
    np.testing.assert_allclose(torso_facing_rad(joints), np.deg2rad(30.0 - 50.0), atol=1e-9)


def test_steady_walking_drops_the_start_and_the_stop() -> None:
    n = 300
    profile = np.minimum.reduce([np.full(n, 1.2), np.arange(n) / 60.0 * 1.2, (n - 1 - np.arange(n)) / 60.0 * 1.2])
    bout = steady_walking(pendulum_walker(speed_profile=profile), RATE)
    # Speed reaches 90 % of cruise 1.8 s into a 2 s ramp; the 1 s stride window smears it by +-0.5 s.
    assert 35 <= bout.start <= 70
    assert n - 70 <= bout.stop <= n - 35


def test_malformed_tracks_are_refused() -> None:
    with pytest.raises(SimError, match=r"expected \(N, 18, 3\)"):
        gait_statistics(np.zeros((10, 17, 3)), RATE)
    joints = pendulum_walker()
    joints[5, 3] = np.nan
    with pytest.raises(SimError, match="NaN"):
        gait_statistics(joints, RATE)
    with pytest.raises(SimError, match="steps found, need at least 3"):
        gait_statistics(pendulum_walker(duration_s=1.0), RATE)
    with pytest.raises(SimError, match="never moves"):
        steady_walking(pendulum_walker(speed_profile=np.zeros(300)), RATE)


@pytest.mark.shared_data(CAPTURE)
def test_real_capture_statistics_are_those_of_normal_walking() -> None:
    from realim.sim.bvh import load_motion

    motion = load_motion(CAPTURE / "dataset-2_walk_normal_001.bvh")
    stats = gait_statistics(motion.joints_zup_m[steady_walking(motion.joints_zup_m, motion.rate_hz)], 30.0)
    # Published norms for adults at their preferred speed: 1.1-1.4 m/s, 1.7-2.0 steps/s.
    assert 1.1 <= stats.speed_mps <= 1.35
    assert 1.7 <= stats.step_frequency_hz <= 2.0
    assert 0.02 <= stats.pelvis_bob_m <= 0.06
    assert 0.5 <= stats.hip_height_ratio <= 0.6
