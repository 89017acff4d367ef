"""Procedural gait: invariants on many kinds of walk, feet, legs, arms, head, speed, and the real capture."""

from collections.abc import Callable

import numpy as np
import pytest
from shared_data import MOCAP as CAPTURE
from shared_data import require_shared

from realim.errors import SimError
from realim.format.skeleton import RIGID_BONES, ROOT, Joint, bone_lengths
from realim.sim.actor import ActorBody, body_from_joints, mean_body, sample_actor
from realim.sim.gait import (
    LEAN_RAD_PER_MPS,
    MAX_REACH,
    WALK_RATIO_PER_STATURE_S,
    GaitResult,
    GaitStyle,
    pose_walk,
    step_frequency_hz,
)
from realim.sim.gait_stats import GaitStats, gait_statistics, steady_walking
from realim.sim.walker import Walk

RATE = 30.0
BODY = mean_body(1.75)
ANKLES = (Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE)


def walk_from(xy: np.ndarray, yaw: np.ndarray, head_yaw: np.ndarray | None = None) -> Walk:
    n = len(xy)
    return Walk(np.arange(n) / RATE, np.asarray(xy, dtype=float), np.asarray(yaw, dtype=float),
                np.zeros(n) if head_yaw is None else head_yaw, np.zeros(n, np.uint8), RATE)  # fmt: skip


def driven(speed: np.ndarray, turn_rate: np.ndarray | None = None, facing_offset_rad: float = 0.0) -> Walk:
    """A walk from a speed profile (m/s) and a turn rate of the direction of travel (rad/s), per frame."""
    speed = np.asarray(speed, dtype=float)
    heading = np.cumsum(np.zeros_like(speed) if turn_rate is None else turn_rate) / RATE
    xy = np.cumsum(speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1), axis=0) / RATE
    return walk_from(xy, heading + facing_offset_rad)


def smooth(profile: np.ndarray, seconds: float) -> np.ndarray:
    width = round(seconds * RATE)
    padded = np.concatenate([np.full(width, profile[0]), profile, np.full(width, profile[-1])])
    return np.convolve(padded, np.ones(width) / width, mode="same")[width:-width]


def straight(speed: float, seconds: float = 20.0) -> Walk:
    return driven(np.full(round(seconds * RATE), speed))


def pause() -> Walk:
    speed = np.full(600, 1.2)
    speed[200:350] = 0.0
    return driven(smooth(speed, 1.5))


def u_turn() -> Walk:
    speed, turn = np.full(600, 1.0), np.zeros(600)
    speed[190:300], turn[200:290] = 0.35, np.pi / 3.0  # 180 deg in 3 s on a 0.33 m radius
    return driven(smooth(speed, 0.5), turn)


def spin() -> Walk:
    yaw = np.concatenate([np.zeros(100), np.linspace(0.0, np.pi, 200), np.full(300, np.pi)])
    return walk_from(np.zeros((600, 2)), yaw)


SCENARIOS: dict[str, Callable[[], Walk]] = {
    "straight": lambda: straight(1.3),
    "fast": lambda: straight(2.2),
    "circle": lambda: driven(np.full(600, 1.0), np.full(600, 0.5)),  # radius 2 m
    "accelerating": lambda: driven(np.linspace(0.3, 1.8, 600)),
    "pause": pause,
    "crab": lambda: driven(np.full(600, 0.8), facing_offset_rad=np.deg2rad(80.0)),
    "u_turn": u_turn,
    "spin": spin,
    "stand": lambda: walk_from(np.zeros((300, 2)), np.full(300, 0.4)),
}


def pose(walk: Walk, body: ActorBody = BODY, seed: int = 0) -> GaitResult:
    return pose_walk(walk, body, np.random.default_rng(seed), style=GaitStyle())


def stance_runs(flags: np.ndarray) -> list[np.ndarray]:
    """Frame indices of each run of consecutive True values."""
    idx = np.flatnonzero(flags)
    return [run for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if run.size]


def torso_axes(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) forward and lateral (left) unit axes of the torso from the hip line."""
    lateral = joints[:, Joint.LEFT_HIP, :2] - joints[:, Joint.RIGHT_HIP, :2]
    lateral /= np.linalg.norm(lateral, axis=1, keepdims=True)
    return np.stack([lateral[:, 1], -lateral[:, 0]], axis=1), lateral


@pytest.mark.parametrize("name", SCENARIOS)
def test_invariants_hold_on_every_kind_of_walk(name: str) -> None:
    walk = SCENARIOS[name]()
    result = pose(walk)
    joints = result.joints_map
    assert joints.shape == (walk.t_s.size, 18, 3) and np.isfinite(joints).all()
    np.testing.assert_array_equal(joints[:, ROOT], 0.5 * (joints[:, Joint.LEFT_HIP] + joints[:, Joint.RIGHT_HIP]))
    lengths = bone_lengths(joints)
    assert np.ptp(lengths, axis=0).max() < 1e-3, "a rigid bone changes length"
    limbs = {(Joint.LEFT_HIP, Joint.LEFT_KNEE): BODY.thigh_m, (Joint.RIGHT_KNEE, Joint.RIGHT_ANKLE): BODY.shin_m,
             (Joint.LEFT_SHOULDER, Joint.LEFT_ELBOW): BODY.upper_arm_m,
             (Joint.RIGHT_ELBOW, Joint.RIGHT_WRIST): BODY.forearm_m,
             (Joint.LEFT_HIP, Joint.RIGHT_HIP): BODY.pelvis_width_m,
             (Joint.LEFT_SHOULDER, Joint.RIGHT_SHOULDER): BODY.shoulder_width_m}  # fmt: skip
    for bone, length in limbs.items():
        np.testing.assert_allclose(lengths[:, RIGID_BONES.index(bone)], length, atol=1e-9)
    # Knees bend forward (never backwards), and legs are never fully straight.
    forward, _ = torso_axes(joints)
    for hip, knee, ankle in ((11, 13, 15), (12, 14, 16)):
        bulge = joints[:, knee, :2] - 0.5 * (joints[:, hip, :2] + joints[:, ankle, :2])
        assert (np.sum(bulge * forward, axis=1) > -1e-9).all()
        reach = np.linalg.norm(joints[:, ankle] - joints[:, hip], axis=1)
        assert reach.max() <= MAX_REACH * BODY.leg_m + 1e-9
    assert joints[:, ANKLES, 2].min() >= BODY.ankle_height_m - 1e-9  # feet never sink into the floor
    for side, ankle in enumerate(ANKLES):
        for run in stance_runs(result.stance[:, side]):
            planted = joints[run, ankle]
            assert np.linalg.norm(planted[:, :2] - planted[0, :2], axis=1).max() < 0.01, "a stance foot slides"
            assert np.abs(planted[:, 2] - BODY.ankle_height_m).max() < 0.03


@pytest.mark.parametrize("name", ["straight", "circle", "crab", "u_turn", "pause"])
def test_swing_feet_lift_and_land_on_the_next_footprint(name: str) -> None:
    walk = SCENARIOS[name]()
    result = pose(walk)
    joints = result.joints_map
    for side, ankle in enumerate(ANKLES):
        mine = np.flatnonzero(result.footfall_side == side)
        for k, step in enumerate(mine):
            frame = int(np.ceil(result.footfall_t_s[step] * RATE - 1e-9))
            if frame >= walk.t_s.size:
                continue
            assert result.stance[frame, side]
            np.testing.assert_allclose(joints[frame, ankle, :2], result.footfall_xy_m[step], atol=1e-3)
            previous = result.footfall_xy_m[mine[k - 1]] if k else None
            if previous is not None and np.linalg.norm(result.footfall_xy_m[step] - previous) > 0.3:
                start = round(result.footfall_t_s[mine[k - 1]] * RATE) + 1
                assert joints[start:frame, ankle, 2].max() > BODY.ankle_height_m + 0.05  # lifted in between


def test_cadence_follows_speed_by_the_walk_ratio() -> None:
    frequencies = []
    for speed in (0.8, 1.2, 1.6):
        stats = gait_statistics(pose(straight(speed)).joints_map[60:-60], RATE)
        assert stats.step_frequency_hz == pytest.approx(step_frequency_hz(np.array(speed), BODY.height_m), rel=0.03)
        frequencies.append(stats.step_frequency_hz)
    assert frequencies[0] < frequencies[1] < frequencies[2]


def test_step_frequency_relation() -> None:
    speed = np.array([0.6, 1.0, 1.4])
    f = step_frequency_hz(speed, 1.7)
    # Walk ratio: step length / frequency = 0.229 s per metre of stature, and step length * f = speed.
    np.testing.assert_allclose((speed / f) / f, WALK_RATIO_PER_STATURE_S * 1.7)
    assert step_frequency_hz(np.array(0.0), 1.7) == 0.8  # clipped to the slowest stepping
    assert step_frequency_hz(np.array(1.0), 1.7, cadence_scale=1.1) == pytest.approx(1.1 * f[1])


def test_crab_walking_side_steps_along_the_torso_axis() -> None:
    walk = SCENARIOS["crab"]()
    joints = pose(walk).joints_map
    forward, lateral = torso_axes(joints)
    np.testing.assert_allclose(np.arctan2(forward[:, 1], forward[:, 0]), walk.torso_yaw_rad, atol=1e-9)
    apart = joints[:, Joint.LEFT_ANKLE, :2] - joints[:, Joint.RIGHT_ANKLE, :2]
    sideways, fore_aft = np.sum(apart * lateral, axis=1), np.sum(apart * forward, axis=1)
    assert np.abs(sideways).mean() > 3.0 * np.abs(fore_aft).mean()
    assert sideways.min() > 0.0, "the feet cross"
    stats = gait_statistics(joints[60:-60], RATE)
    assert stats.speed_mps == pytest.approx(0.8, rel=0.02)
    # Normal walking, by contrast, separates the feet fore and aft.
    normal = pose(straight(0.8)).joints_map
    forward, lateral = torso_axes(normal)
    apart = normal[:, Joint.LEFT_ANKLE, :2] - normal[:, Joint.RIGHT_ANKLE, :2]
    assert np.abs(np.sum(apart * forward, axis=1)).mean() > 2.0 * np.abs(np.sum(apart * lateral, axis=1)).mean()


def test_standing_still_plants_both_feet_and_holds_the_pose() -> None:
    result = pose(SCENARIOS["stand"]())
    assert result.footfall_t_s.size == 0 and result.stance.all()
    np.testing.assert_allclose(result.joints_map, result.joints_map[:1].repeat(300, axis=0), atol=1e-12)


def test_a_pause_stops_the_feet_beside_the_pelvis_and_walking_resumes() -> None:
    walk = SCENARIOS["pause"]()
    result = pose(walk)
    at_rest = np.flatnonzero(np.linalg.norm(np.diff(walk.root_xy_m, axis=0), axis=1) == 0.0)
    assert at_rest.size > 3 * RATE
    stopped = slice(at_rest[0] + round(1.5 * RATE), at_rest[-1])  # once the last steps have settled
    assert result.stance[stopped].all()
    ankles = result.joints_map[stopped][:, ANKLES]
    np.testing.assert_allclose(ankles, ankles[:1].repeat(ankles.shape[0], axis=0), atol=1e-12)
    assert np.linalg.norm(ankles[0, :, :2] - walk.root_xy_m[stopped][0], axis=1).max() < 0.25
    assert (result.footfall_t_s > 12.0).sum() >= 6


def test_turning_on_the_spot_replaces_the_feet_with_small_steps() -> None:
    walk = SCENARIOS["spin"]()
    result = pose(walk)
    assert result.footfall_t_s.size >= 4
    assert np.linalg.norm(result.footfall_xy_m, axis=1).max() < 0.2  # all beside the (fixed) pelvis
    final = result.joints_map[-1]
    apart = final[Joint.LEFT_ANKLE, :2] - final[Joint.RIGHT_ANKLE, :2]
    left_of_final_yaw = np.array([-np.sin(np.pi), np.cos(np.pi)])
    assert np.degrees(np.arccos(apart @ left_of_final_yaw / np.linalg.norm(apart))) < 20.0


def test_u_turn_ends_walking_the_other_way() -> None:
    result = pose(SCENARIOS["u_turn"]())
    left = result.footfall_xy_m[result.footfall_side == 0]
    first, last = left[2] - left[1], left[-1] - left[-2]
    assert first @ last / (np.linalg.norm(first) * np.linalg.norm(last)) < -0.95


def test_arms_counter_swing_the_legs_and_grow_with_speed() -> None:
    joints = pose(straight(1.3)).joints_map[60:-60]
    forward, _ = torso_axes(joints)

    def fore_aft(joint: int) -> np.ndarray:
        return np.sum((joints[:, joint, :2] - joints[:, ROOT, :2]) * forward, axis=1)

    left_wrist = fore_aft(Joint.LEFT_WRIST)
    assert np.corrcoef(left_wrist, fore_aft(Joint.RIGHT_ANKLE))[0, 1] > 0.7
    assert np.corrcoef(left_wrist, fore_aft(Joint.LEFT_ANKLE))[0, 1] < -0.7
    upper = joints[:, Joint.LEFT_ELBOW] - joints[:, Joint.LEFT_SHOULDER]
    lower = joints[:, Joint.LEFT_WRIST] - joints[:, Joint.LEFT_ELBOW]
    elbow = np.degrees(np.arccos(np.sum(upper * lower, axis=1) / np.linalg.norm(upper, axis=1)
                                 / np.linalg.norm(lower, axis=1)))  # fmt: skip
    swing = np.sum(upper[:, :2] * forward, axis=1)
    assert elbow[swing > 0.5 * swing.max()].mean() > elbow[swing < 0.5 * swing.min()].mean() + 5.0
    amplitudes = [gait_statistics(pose(straight(v)).joints_map[60:-60], RATE).arm_swing_m for v in (0.6, 1.0, 1.5)]
    assert amplitudes[0] < amplitudes[1] < amplitudes[2]


def test_head_turns_rigidly_by_the_head_yaw() -> None:
    t = np.arange(300) / RATE
    head_yaw = 0.6 * np.sin(t)
    walk = walk_from(np.stack([1.1 * t, np.zeros_like(t)], axis=1), np.full(300, 0.2), head_yaw)
    joints = pose(walk).joints_map
    look = joints[:, Joint.NOSE, :2] - 0.5 * (joints[:, Joint.LEFT_EAR, :2] + joints[:, Joint.RIGHT_EAR, :2])
    np.testing.assert_allclose(np.arctan2(look[:, 1], look[:, 0]), 0.2 + head_yaw, atol=1e-9)
    shoulders_z = joints[:, [Joint.LEFT_SHOULDER, Joint.RIGHT_SHOULDER], 2].max(axis=1)
    assert (joints[:, [Joint.LEFT_EYE, Joint.RIGHT_EYE], 2].min(axis=1) > shoulders_z + 0.15).all()


def test_torso_leans_forward_with_speed() -> None:
    for speed in (0.8, 1.6):
        joints = pose(straight(speed)).joints_map[60:-60]
        trunk = 0.5 * (joints[:, Joint.LEFT_SHOULDER] + joints[:, Joint.RIGHT_SHOULDER]) - joints[:, ROOT]
        np.testing.assert_allclose(np.arctan2(trunk[:, 0], trunk[:, 2]), LEAN_RAD_PER_MPS * speed, atol=0.01)


def test_pelvis_bobs_and_sways_towards_the_stance_foot() -> None:
    walk = straight(1.2)
    result = pose(walk)
    stats = gait_statistics(result.joints_map[60:-60], RATE)
    assert 0.015 <= stats.pelvis_bob_m <= 0.06
    sway = result.joints_map[:, ROOT, 1] - walk.root_xy_m[:, 1]  # left is +y when walking along +x
    assert 0.02 <= np.ptp(sway[60:-60]) <= 0.06
    only_left = result.stance[:, 0] & ~result.stance[:, 1]
    only_right = result.stance[:, 1] & ~result.stance[:, 0]
    assert sway[only_left].mean() > 0.005 and sway[only_right].mean() < -0.005


def test_pelvis_is_lowered_where_long_steps_need_it() -> None:
    slow, fast = (gait_statistics(pose(straight(v)).joints_map[60:-60], RATE) for v in (1.0, 2.2))
    assert fast.hip_height_m < slow.hip_height_m - 0.01
    assert slow.hip_height_m < BODY.ankle_height_m + BODY.leg_m


def test_same_seed_same_gait_and_styles_differ_between_seeds() -> None:
    walk = SCENARIOS["circle"]()
    body = sample_actor(np.random.default_rng(1))
    a, b = (pose_walk(walk, body, np.random.default_rng(7)).joints_map for _ in range(2))
    np.testing.assert_array_equal(a, b)
    assert np.abs(pose_walk(walk, body, np.random.default_rng(8)).joints_map - a).max() > 0.01


def test_malformed_walks_and_styles_are_refused() -> None:
    walk = straight(1.0, seconds=2.0)
    with pytest.raises(SimError, match=r"need N >= 2 frames"):
        pose(Walk(walk.t_s, walk.root_xy_m[:-1], walk.torso_yaw_rad, walk.head_yaw_rad, walk.style, RATE))
    with pytest.raises(SimError, match="NaN/inf"):
        pose(Walk(walk.t_s, walk.root_xy_m * np.nan, walk.torso_yaw_rad, walk.head_yaw_rad, walk.style, RATE))
    with pytest.raises(SimError, match=r"cadence_scale=9\.0 is outside"):
        GaitStyle(cadence_scale=9.0)


# Comparison with real optical capture (Bandai Namco, dataset-2 "walk_normal", 3 takes); docs/sim/gait.md has
# the table. Each take is compared with the gait of a body fitted to it, walked straight at the take's speed.
TOLERANCE = {"step_frequency_hz": 0.10, "hip_height_ratio": 0.05, "arm_swing_m": 0.30}
BOB_FACTOR = 1.5  # see docs/sim/gait.md: takes spread +-15 %, published excursions span a factor ~2
RATIO_TOLERANCE = 0.10


@pytest.fixture(scope="module")
def capture() -> list[tuple[GaitStats, GaitStats]]:
    require_shared(CAPTURE)
    from realim.sim.bvh import load_motion

    pairs = []
    for path in sorted(CAPTURE.glob("dataset-2_walk_normal_*.bvh")):
        motion = load_motion(path)
        joints = motion.joints_zup_m[steady_walking(motion.joints_zup_m, motion.rate_hz)]
        real = gait_statistics(joints, motion.rate_hz)
        simulated = pose(straight(real.speed_mps), body=body_from_joints(joints)).joints_map[60:-60]
        pairs.append((real, gait_statistics(simulated, RATE)))
    assert len(pairs) == 3
    return pairs


def test_gait_matches_real_capture_at_the_same_speed(capture: list[tuple[GaitStats, GaitStats]]) -> None:
    for real, sim in capture:
        assert sim.speed_mps == pytest.approx(real.speed_mps, rel=0.01)
        for name, tolerance in TOLERANCE.items():
            assert getattr(sim, name) == pytest.approx(getattr(real, name), rel=tolerance), name
        assert 1.0 / BOB_FACTOR <= sim.pelvis_bob_m / real.pelvis_bob_m <= BOB_FACTOR


def test_default_actor_proportions_match_real_capture(capture: list[tuple[GaitStats, GaitStats]]) -> None:
    default = gait_statistics(pose(straight(1.2, 10.0), body=mean_body()).joints_map[60:-60], RATE,
                              height_m=mean_body().height_m)  # fmt: skip
    for name in ("shin_thigh_ratio", "forearm_upper_arm_ratio", "leg_height_ratio", "shoulder_hip_width_ratio"):
        real = np.mean([getattr(r, name) for r, _ in capture])
        assert getattr(default, name) == pytest.approx(real, rel=RATIO_TOLERANCE), name
