"""Procedural gait: a Walk (pelvis path, torso and head yaw) -> 18 joints in `map` with planted feet.

Pipeline (each step vectorised over frames except the footstep planner, which loops over steps):
1. cadence from speed (walk-ratio relation fitted to motion capture and published data) -> gait phase;
2. footsteps planned along the path, each footprint beside the pelvis's future position, offset along the
   TORSO's lateral axis (so crab walking side-steps); standing still plants both feet, turning on the spot
   or drifting re-places them with small steps;
3. ankles: fixed while flat on the floor, a lift-and-land arc from one footprint to the next otherwise;
4. pelvis: planned position + lateral sway, height with a bob, lowered wherever a leg could not reach;
5. a rigid torso (hips and shoulders) turned by the torso yaw and leaned with speed, knees from analytic
   two-bone IK (exact thigh and shin lengths), counter-swinging arms, and a rigid head turned by head yaw.
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from realim.errors import SimError
from realim.format.skeleton import NUM_JOINTS, ROOT, Joint
from realim.geometry import rot_z, wrap_angle
from realim.sim.actor import FACE_JOINTS, ActorBody
from realim.sim.walker import Walk
from realim.typing import NDArrayBool, NDArrayF64, NDArrayInt

__all__ = [
    "ARM_ABDUCTION_RAD",
    "ARM_LAG_RAD",
    "ARM_SWING_RAD_PER_MPS",
    "BOB_PER_STEP_LENGTH",
    "ELBOW_FLEX_PER_SWING",
    "ELBOW_FLEX_RAD",
    "LEAN_RAD_PER_MPS",
    "LEG_EXTENSION_STANDING",
    "LEG_EXTENSION_WALKING",
    "MAX_ARM_SWING_RAD",
    "MAX_REACH",
    "MAX_STEP_FORWARD_PER_LEG",
    "MAX_STEP_SIDEWAYS_PER_LEG",
    "MIN_FLAT_S",
    "MIN_STEP_WIDTH_PER_STATURE",
    "MOVING_STEPS",
    "NORMAL_SPEED_MPS",
    "REPLACE_DISTANCE_M",
    "REPLACE_YAW_RAD",
    "SMALL_STEP_S",
    "STANCE_LOOKAHEAD_STEPS",
    "STAND_SPEED_MPS",
    "STEP_FREQUENCY_RANGE_HZ",
    "STEP_WIDTH_PER_STATURE",
    "SWAY_M",
    "TURN_PER_STEP_RAD",
    "TURN_RATE_RAD_S",
    "WALK_RATIO_PER_STATURE_S",
    "GaitResult",
    "GaitStyle",
    "pose_walk",
    "sample_gait_style",
    "step_frequency_hz",
]

# Walk ratio (step length / step frequency) per metre of stature, seconds: f = sqrt(v / (ratio * stature)).
# Bandai Namco capture, 4 straight takes: 0.223-0.234 (mean 0.229); Sekiya & Nagasaki (1998) report a walk
# ratio of about 0.0064 m/(steps/min) for adults, i.e. 0.38 m s, or 0.229 s per metre at 1.68 m.
WALK_RATIO_PER_STATURE_S: Final = 0.229
STEP_FREQUENCY_RANGE_HZ: Final = (0.8, 2.8)
MAX_STEP_FORWARD_PER_LEG: Final = 0.95  # longer steps raise the cadence instead
MAX_STEP_SIDEWAYS_PER_LEG: Final = 0.35
STAND_SPEED_MPS: Final = 0.1  # below this the walker stands (unless turning)
TURN_RATE_RAD_S: Final = 0.3  # turning on the spot faster than this keeps stepping
TURN_PER_STEP_RAD: Final = 0.5
STEP_WIDTH_PER_STATURE: Final = 0.06  # ankle-to-ankle lateral distance (capture: 0.057)
MIN_STEP_WIDTH_PER_STATURE: Final = 0.03  # a foot never crosses closer than this to the other
STANCE_LOOKAHEAD_STEPS: Final = 0.3  # the pelvis passes over a footprint 30 % of a step after landing
MOVING_STEPS: Final = 1.3  # heel-off to landing lasts 1.3 step periods (heel-off 30 % before opposite contact)
MIN_FLAT_S: Final = 0.1
SMALL_STEP_S: Final = 0.6  # duration of a re-placing step when standing
REPLACE_DISTANCE_M: Final = 0.12  # standing feet this far from where they belong are re-placed
REPLACE_YAW_RAD: Final = 0.35
# Hip-ankle distance over thigh + shin at midstance: knee flexed ~20 deg walking, ~9 deg standing.
LEG_EXTENSION_WALKING: Final = 0.985
LEG_EXTENSION_STANDING: Final = 0.997
MAX_REACH: Final = 0.999  # never straighten a leg fully: the knee direction stays defined
BOB_PER_STEP_LENGTH: Final = 0.06  # pelvis bob, peak-to-peak, per metre of step length
SWAY_M: Final = 0.02  # lateral pelvis sway amplitude at normal speed
LEAN_RAD_PER_MPS: Final = np.deg2rad(2.5)
ARM_SWING_RAD_PER_MPS: Final = np.deg2rad(19.5)
MAX_ARM_SWING_RAD: Final = np.deg2rad(40.0)
ELBOW_FLEX_RAD: Final = np.deg2rad(12.0)
ELBOW_FLEX_PER_SWING: Final = 1.0  # extra elbow flexion per radian of forward arm swing
ARM_ABDUCTION_RAD: Final = np.deg2rad(4.0)
ARM_LAG_RAD: Final = 0.15  # arms trail the legs slightly
NORMAL_SPEED_MPS: Final = 1.2
_LEFT, _RIGHT = 0, 1
_SIDE_SIGN: Final = np.array([1.0, -1.0])  # +y of the torso frame is the actor's left


@dataclass(frozen=True)
class GaitStyle:
    """Per-actor variation of the gait (1.0 / 0.0 is the mean walker).

    Attributes:
        cadence_scale: multiplies the step frequency at a given speed.
        arm_swing_scale: multiplies the arm swing amplitude.
        bob_scale: multiplies the vertical pelvis bob.
        lean_rad: extra forward lean of the torso.
        step_width_scale: multiplies the step width.
        first_foot: the foot that steps first when both feet are equally placed (0 left, 1 right).
    """

    cadence_scale: float = 1.0
    arm_swing_scale: float = 1.0
    bob_scale: float = 1.0
    lean_rad: float = 0.0
    step_width_scale: float = 1.0
    first_foot: int = _LEFT

    def __post_init__(self) -> None:
        for name in ("cadence_scale", "arm_swing_scale", "bob_scale", "step_width_scale"):
            if not 0.2 <= getattr(self, name) <= 5.0:
                msg = f"GaitStyle: {name}={getattr(self, name)!r} is outside 0.2-5.0; pass a factor near 1"
                raise SimError(msg)
        if abs(self.lean_rad) > 0.5:
            msg = f"GaitStyle: lean_rad={self.lean_rad!r} is not a lean; pass radians within +-0.5"
            raise SimError(msg)
        if self.first_foot not in (_LEFT, _RIGHT):
            msg = f"GaitStyle: first_foot={self.first_foot!r}; pass 0 (left) or 1 (right)"
            raise SimError(msg)


def sample_gait_style(rng: np.random.Generator) -> GaitStyle:
    """A random walker's style: cadence +-4 %, arm swing +-20 %, bob +-15 %, lean +-2 deg, step width +-15 % (sd)."""
    return GaitStyle(
        cadence_scale=float(np.clip(rng.normal(1.0, 0.04), 0.9, 1.1)),
        arm_swing_scale=float(np.clip(rng.normal(1.0, 0.2), 0.6, 1.4)),
        bob_scale=float(np.clip(rng.normal(1.0, 0.15), 0.7, 1.3)),
        lean_rad=float(np.clip(rng.normal(0.0, np.deg2rad(2.0)), -0.07, 0.07)),
        step_width_scale=float(np.clip(rng.normal(1.0, 0.15), 0.7, 1.3)),
        first_foot=int(rng.integers(2)),
    )


@dataclass(frozen=True)
class GaitResult:
    """Posed walk.

    Attributes:
        joints_map: (N, 18, 3) joints in `map`, z up, floor at z = 0, metres.
        stance: (N, 2) True where the (left, right) foot is flat and still on the floor.
        footfall_t_s: (K,) landing times of the steps, seconds (the last may lie past the walk's end).
        footfall_side: (K,) 0 left, 1 right.
        footfall_xy_m: (K, 2) ankle position of each footprint in `map`, metres.
    """

    joints_map: NDArrayF64
    stance: NDArrayBool
    footfall_t_s: NDArrayF64
    footfall_side: NDArrayInt
    footfall_xy_m: NDArrayF64

    def __post_init__(self) -> None:
        n = self.joints_map.shape[0]
        k = self.footfall_t_s.shape[0]
        if (self.joints_map.shape != (n, NUM_JOINTS, 3) or self.stance.shape != (n, 2)
                or self.footfall_side.shape != (k,) or self.footfall_xy_m.shape != (k, 2)):  # fmt: skip
            msg = "GaitResult: joints (N, 18, 3), stance (N, 2), footfalls (K,), (K,), (K, 2) disagree in shape"
            raise SimError(msg)


@dataclass(frozen=True)
class _Footsteps:
    """Planned steps sorted by landing time; `start_xy_m` (2, 2) are the feet's positions at the start."""

    side: NDArrayInt
    lift_t_s: NDArrayF64
    land_t_s: NDArrayF64
    xy_m: NDArrayF64
    start_xy_m: NDArrayF64


def step_frequency_hz(speed_mps: NDArrayF64, height_m: float, cadence_scale: float = 1.0) -> NDArrayF64:
    """Preferred step frequency at a walking speed (constant walk ratio): f = sqrt(v / (0.229 s * stature)).

    Args:
        speed_mps: (...) walking speeds, m/s.
        height_m: stature, metres.
        cadence_scale: per-actor factor.

    Returns:
        (...) steps per second, within STEP_FREQUENCY_RANGE_HZ.
    """
    f = cadence_scale * np.sqrt(np.maximum(speed_mps, 0.0) / (WALK_RATIO_PER_STATURE_S * height_m))
    return np.clip(f, *STEP_FREQUENCY_RANGE_HZ)


def pose_walk(walk: Walk, body: ActorBody, rng: np.random.Generator, *, style: GaitStyle | None = None) -> GaitResult:
    """Pose the 18-joint skeleton along a walk.

    The walk's style codes are not read: crab walking follows from the torso yaw differing from the direction
    of travel, varying speed from the speed.

    Args:
        walk: root path, torso yaw and head yaw over time.
        body: the actor's segment lengths.
        rng: randomness for the style (when `style` is None) and the footprints' lateral jitter.
        style: the walker's style; None samples one from `rng`.

    Returns:
        Joints in `map`, stance flags and the footprints.

    Raises:
        SimError: the walk's arrays are inconsistent or too short.
    """
    _check_walk(walk)
    style = sample_gait_style(rng) if style is None else style
    t = walk.t_s - walk.t_s[0]
    yaw = np.unwrap(walk.torso_yaw_rad)
    velocity = np.gradient(walk.root_xy_m, t, axis=0)
    speed = uniform_filter1d(np.linalg.norm(velocity, axis=1), max(1, round(0.5 * walk.rate_hz)), mode="nearest")
    drive = _step_drive(t, speed, velocity, yaw, body, style)
    steps = _plan_footsteps(t, walk.root_xy_m, yaw, drive, body, style, rng)
    ankles, stance = _ankle_tracks(t, steps, body)
    psi = _gait_angle(t, steps)
    vigour = np.clip(speed / NORMAL_SPEED_MPS, 0.0, 1.5)  # how much of the swinging a speed brings
    step_m = speed / np.maximum(drive, STEP_FREQUENCY_RANGE_HZ[0])

    R_yaw = rot_z(yaw)
    lean = LEAN_RAD_PER_MPS * speed + style.lean_rad
    R_torso = R_yaw @ _rot_y(lean)
    lateral = R_yaw[:, :, 1]
    sway = np.minimum(vigour, 1.0) * SWAY_M * np.sin(psi)
    centre = np.zeros((t.size, 3))
    centre[:, :2] = walk.root_xy_m + sway[:, None] * lateral[:, :2]
    hips = centre[:, None] + _SIDE_SIGN[None, :, None] * 0.5 * body.pelvis_width_m * lateral[:, None]
    bob = style.bob_scale * BOB_PER_STEP_LENGTH * np.minimum(step_m, 1.0) * np.minimum(vigour, 1.0)
    extension = LEG_EXTENSION_STANDING + (LEG_EXTENSION_WALKING - LEG_EXTENSION_STANDING) * np.minimum(vigour, 1.0)
    nominal_z = body.ankle_height_m + extension * body.leg_m - 0.5 * bob * (1.0 + np.cos(2.0 * psi - 0.3))
    centre[:, 2] = _reachable_height(nominal_z, hips[:, :, :2], ankles, body, walk.rate_hz)
    hips[:, :, 2] = centre[:, None, 2]

    joints = np.empty((t.size, NUM_JOINTS, 3))
    joints[:, [Joint.LEFT_HIP, Joint.RIGHT_HIP]] = hips
    joints[:, ROOT] = 0.5 * (hips[:, 0] + hips[:, 1])
    ankles = _within_reach(hips, ankles, body.leg_m * MAX_REACH)
    joints[:, [Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE]] = ankles
    joints[:, [Joint.LEFT_KNEE, Joint.RIGHT_KNEE]] = _two_bone_ik(hips, ankles, R_torso[:, None, :, 0], body)
    shoulder_offset = np.stack([np.zeros(2), 0.5 * _SIDE_SIGN * body.shoulder_width_m, np.full(2, body.torso_m)],
                               axis=1)  # fmt: skip
    shoulders = joints[:, ROOT, None] + np.einsum("nij,sj->nsi", R_torso, shoulder_offset)
    joints[:, [Joint.LEFT_SHOULDER, Joint.RIGHT_SHOULDER]] = shoulders
    swing = style.arm_swing_scale * np.minimum(ARM_SWING_RAD_PER_MPS * speed, MAX_ARM_SWING_RAD)
    elbows, wrists = _arms(shoulders, R_yaw, swing, psi - ARM_LAG_RAD, body)
    joints[:, [Joint.LEFT_ELBOW, Joint.RIGHT_ELBOW]] = elbows
    joints[:, [Joint.LEFT_WRIST, Joint.RIGHT_WRIST]] = wrists
    pivot = shoulders.mean(axis=1) + R_torso[:, :, 2] * body.neck_m
    R_head = rot_z(yaw + walk.head_yaw_rad)
    joints[:, list(FACE_JOINTS)] = pivot[:, None] + np.einsum("nij,fj->nfi", R_head, body.face_offsets_m())
    return GaitResult(joints, stance, steps.land_t_s + walk.t_s[0], steps.side, steps.xy_m)


def _check_walk(walk: Walk) -> None:
    n = walk.t_s.shape[0]
    shapes_ok = (walk.t_s.shape == (n,) and walk.root_xy_m.shape == (n, 2) and walk.torso_yaw_rad.shape == (n,)
                 and walk.head_yaw_rad.shape == (n,))  # fmt: skip
    if not shapes_ok or n < 2:
        msg = (f"Walk: t_s {walk.t_s.shape}, root_xy_m {walk.root_xy_m.shape}, torso_yaw_rad "
               f"{walk.torso_yaw_rad.shape}, head_yaw_rad {walk.head_yaw_rad.shape}; need N >= 2 frames, "
               "(N,), (N, 2), (N,), (N,)")  # fmt: skip
        raise SimError(msg)
    arrays = (walk.t_s, walk.root_xy_m, walk.torso_yaw_rad, walk.head_yaw_rad)
    if not all(np.isfinite(a).all() for a in arrays) or not (np.diff(walk.t_s) > 0).all():
        msg = "Walk: arrays contain NaN/inf or t_s is not increasing; fix the walker's output"
        raise SimError(msg)


def _rot_y(angle_rad: NDArrayF64) -> NDArrayF64:
    """(N, 3, 3) rotations about +y (positive tips +z towards +x: a forward lean)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.zeros((*angle_rad.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 1, 1], R[..., 2, 0], R[..., 2, 2] = c, s, 1.0, -s, c
    return R


def _step_drive(
    t: NDArrayF64, speed: NDArrayF64, velocity: NDArrayF64, yaw: NDArrayF64, body: ActorBody, style: GaitStyle
) -> NDArrayF64:
    """(N,) step frequency the walker wants, steps/s; 0 where it stands still."""
    f_walk = step_frequency_hz(speed, body.height_m, style.cadence_scale)
    # The longest comfortable step depends on the direction of travel relative to the facing (an ellipse).
    off_axis = np.arctan2(velocity[:, 1], velocity[:, 0]) - yaw
    forward_m, side_m = MAX_STEP_FORWARD_PER_LEG * body.leg_m, MAX_STEP_SIDEWAYS_PER_LEG * body.leg_m
    max_step_m = 1.0 / np.hypot(np.cos(off_axis) / forward_m, np.sin(off_axis) / side_m)
    f_move = np.maximum(f_walk, speed / max_step_m)
    yaw_rate = np.abs(np.gradient(yaw, t))
    f_turn = yaw_rate / TURN_PER_STEP_RAD
    drive = np.where(speed > STAND_SPEED_MPS, f_move, 0.0)
    drive = np.maximum(drive, np.where(yaw_rate > TURN_RATE_RAD_S, f_turn, 0.0))
    return np.where(drive > 0.0, np.clip(drive, *STEP_FREQUENCY_RANGE_HZ), 0.0)


def _plan_footsteps(
    t: NDArrayF64,
    root_xy_m: NDArrayF64,
    yaw: NDArrayF64,
    drive: NDArrayF64,
    body: ActorBody,
    style: GaitStyle,
    rng: np.random.Generator,
) -> _Footsteps:
    """Footsteps along the walk, one loop iteration per step (a few hundred for minutes of walking)."""
    half_width = 0.5 * STEP_WIDTH_PER_STATURE * style.step_width_scale * body.height_m
    min_width = MIN_STEP_WIDTH_PER_STATURE * body.height_m
    phase = np.concatenate([[0.0], np.cumsum(0.5 * (drive[1:] + drive[:-1]) * np.diff(t))])
    velocity_start = (root_xy_m[1] - root_xy_m[0]) / (t[1] - t[0])
    velocity_end = (root_xy_m[-1] - root_xy_m[-2]) / (t[-1] - t[-2])

    def ideal(tq: NDArrayF64 | float) -> tuple[NDArrayF64, NDArrayF64]:
        """Where the (left, right) ankles belong at times tq: (..., 2, 2) positions and (...) yaw."""
        tq = np.asarray(tq, dtype=np.float64)
        yq = np.interp(tq, t, yaw)
        xy = np.stack([np.interp(tq, t, root_xy_m[:, 0]), np.interp(tq, t, root_xy_m[:, 1])], axis=-1)
        # Steps straddle the walk's ends: extrapolate the path at constant velocity there.
        xy = xy + np.minimum(tq - t[0], 0.0)[..., None] * velocity_start
        xy = xy + np.maximum(tq - t[-1], 0.0)[..., None] * velocity_end
        lateral = np.stack([-np.sin(yq), np.cos(yq)], axis=-1)
        return xy[..., None, :] + (_SIDE_SIGN * half_width)[:, None] * lateral[..., None, :], yq

    # At the start the feet stand side by side, or, if the walk starts in motion, mid-stride: the other foot
    # has just landed and `first_foot` is about to land next.
    first = style.first_foot
    last_land = np.full(2, t[0])
    previous_side: int | None = None
    if drive[0] > 0.0:
        last_land[first] -= 1.0 / drive[0]
        previous_side = 1 - first
    lookahead = STANCE_LOOKAHEAD_STEPS / drive[0] if drive[0] > 0.0 else 0.0
    start = [ideal(last_land[side] + lookahead) for side in (_LEFT, _RIGHT)]
    start_xy = np.stack([start[side][0][side] for side in (_LEFT, _RIGHT)])
    start_xy[first] = _uncrossed(start_xy[first], start_xy[1 - first], first, float(start[first][1]), min_width)
    feet_xy, feet_yaw = start_xy.copy(), np.array([float(start[side][1]) for side in (_LEFT, _RIGHT)])
    sides: list[int] = []
    lifts: list[float] = []
    lands: list[float] = []
    prints: list[NDArrayF64] = []
    anticipation = max(1, round(0.5 / (t[1] - t[0])))
    t_prev = t[0]
    while last_land.min() < t[-1]:  # until neither foot can move within the walk any more
        i = int(np.searchsorted(t, t_prev, side="right")) - 1
        earliest_lift = -np.inf
        if drive[i] <= 0.0:  # standing: wait for motion, a turn, or feet drifted out of place
            trigger = _next_trigger(t, drive, i, feet_xy, feet_yaw, ideal)
            if trigger is None:
                break
            t_prev = earliest_lift = t[trigger]
            i = trigger
            previous_side = None
        if drive[i] > 0.0:
            # The step's rhythm anticipates the next half second, so starts and speed-ups step briskly.
            period = 1.0 / drive[i : i + anticipation].max()
            # Finish a step within 1.5 periods even if the walker stops half-way through it.
            t_land = min(_time_at_phase(t, phase, drive[-1], np.interp(t_prev, t, phase) + 1.0), t_prev + 1.5 * period)
            target, target_yaw = ideal(t_land + STANCE_LOOKAHEAD_STEPS * period)
        else:
            period, t_land = SMALL_STEP_S / MOVING_STEPS, t_prev + SMALL_STEP_S
            target, target_yaw = ideal(min(t_land, t[-1]))
        if previous_side is not None:
            side = 1 - previous_side
        else:  # a step out of standing: the foot further from where it belongs
            error = np.linalg.norm(target - feet_xy, axis=1)
            side = first if np.isclose(error[0], error[1]) else int(np.argmax(error))
        jitter = rng.normal(0.0, 0.01) * np.array([-np.sin(target_yaw), np.cos(target_yaw)])
        xy = _uncrossed(target[side] + jitter, feet_xy[1 - side], side, float(target_yaw), min_width)
        # Heel-off keeps the rhythm of the previous step, even when this one is stretched by a stop.
        lift = max(t_prev - (MOVING_STEPS - 1.0) * period, last_land[side] + MIN_FLAT_S, earliest_lift)
        sides.append(side)
        lifts.append(min(lift, t_land - 0.5 * MIN_FLAT_S))
        lands.append(t_land)
        prints.append(xy)
        feet_xy[side], feet_yaw[side], last_land[side] = xy, target_yaw, t_land
        t_prev, previous_side = t_land, side if drive[i] > 0.0 else None
    return _Footsteps(np.array(sides, dtype=np.int64), np.array(lifts), np.array(lands),
                      np.array(prints).reshape(-1, 2), start_xy)  # fmt: skip


def _uncrossed(xy: NDArrayF64, other_xy: NDArrayF64, side: int, yaw_rad: float, min_width_m: float) -> NDArrayF64:
    """Footprint `xy` (2,) moved along the torso's lateral axis to lie >= min_width_m on its own side of the other."""
    lateral = np.array([-np.sin(yaw_rad), np.cos(yaw_rad)])
    gap = _SIDE_SIGN[side] * (xy - other_xy) @ lateral
    return xy + _SIDE_SIGN[side] * max(0.0, min_width_m - gap) * lateral


def _time_at_phase(t: NDArrayF64, phase: NDArrayF64, final_rate: float, target: float) -> float:
    """First time the (non-decreasing) phase reaches `target`, continuing at `final_rate` after the end."""
    k = int(np.searchsorted(phase, target, side="left"))
    if k >= phase.size:
        return float(t[-1] + (target - phase[-1]) / final_rate) if final_rate > 0.0 else np.inf
    if k == 0:
        return float(t[0])
    a, b = phase[k - 1], phase[k]
    return float(t[k - 1] + (t[k] - t[k - 1]) * (target - a) / (b - a))


def _next_trigger(
    t: NDArrayF64,
    drive: NDArrayF64,
    i: int,
    feet_xy: NDArrayF64,
    feet_yaw: NDArrayF64,
    ideal: Callable[[NDArrayF64], tuple[NDArrayF64, NDArrayF64]],
) -> int | None:
    """First frame after i where a standing walker must step: it moves or turns, or a foot is out of place."""
    chunk = max(1, round(2.0 / (t[1] - t[0])))  # scan 2 s at a time: pauses are usually short
    for start in range(i, t.size, chunk):
        frames = np.arange(start, min(start + chunk, t.size))
        xy, yq = ideal(t[frames])
        misplaced = (np.linalg.norm(xy - feet_xy, axis=-1).max(axis=1) > REPLACE_DISTANCE_M) | (
            np.abs(wrap_angle(yq[:, None] - feet_yaw)).max(axis=1) > REPLACE_YAW_RAD
        )
        hits = np.flatnonzero((drive[frames] > 0.0) | misplaced)
        if hits.size:
            return int(frames[hits[0]])
    return None


def _ankle_tracks(t: NDArrayF64, steps: _Footsteps, body: ActorBody) -> tuple[NDArrayF64, NDArrayBool]:
    """(N, 2, 3) ankle positions and (N, 2) stance flags: still while flat, an arc between footprints."""
    ankles = np.empty((t.size, 2, 3))
    stance = np.empty((t.size, 2), dtype=bool)
    for side in (_LEFT, _RIGHT):
        mine = steps.side == side
        land, lift, target = steps.land_t_s[mine], steps.lift_t_s[mine], steps.xy_m[mine]
        origin = np.concatenate([steps.start_xy_m[side][None], target])
        landed = np.searchsorted(land, t, side="right")  # steps of this foot completed by each frame
        nxt = np.minimum(landed, land.size - 1)
        moving = (landed < land.size) & (t >= lift[nxt]) if land.size else np.zeros(t.size, dtype=bool)
        u = np.clip((t - lift[nxt]) / (land[nxt] - lift[nxt]), 0.0, 1.0) if land.size else np.zeros(t.size)
        u = np.where(moving, u, 0.0)
        a, b = origin[landed], origin[np.minimum(landed + 1, origin.shape[0] - 1)]
        travel = np.linalg.norm(b - a, axis=1)
        ease = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)  # minimum-jerk profile
        ankles[:, side, :2] = a + ease[:, None] * (b - a)
        clearance = np.minimum(0.02 + 0.1 * travel, 0.25 * body.leg_m) * (travel > 1e-6)
        # Capture shape: heel rise into a peak at 37 % of the movement, back near the floor by 75 %.
        ankles[:, side, 2] = body.ankle_height_m + clearance * np.sin(np.pi * np.minimum(u / 0.75, 1.0)) ** 2
        stance[:, side] = ~moving
    return ankles, stance


def _gait_angle(t: NDArrayF64, steps: _Footsteps) -> NDArrayF64:
    """(N,) stride angle: 0 (mod 2 pi) at left footfalls, pi at right ones, linear in between.

    A repeated foot (re-placing steps when standing) advances a full turn, so the angle stays continuous.
    """
    if steps.side.size == 0:
        return np.zeros(t.size)
    advance = np.where(np.diff(steps.side) != 0, np.pi, 2.0 * np.pi)
    angles = np.pi * steps.side[0] + np.concatenate([[0.0], np.cumsum(advance)])
    first_period = steps.land_t_s[0] - steps.lift_t_s[0]
    # A virtual footfall one step before the first keeps the arms moving from the start.
    times = np.concatenate([[steps.land_t_s[0] - first_period / MOVING_STEPS], steps.land_t_s])
    return np.interp(t, times, np.concatenate([[angles[0] - np.pi], angles]))


def _reachable_height(
    nominal_z: NDArrayF64, hips_xy: NDArrayF64, ankles: NDArrayF64, body: ActorBody, rate_hz: float
) -> NDArrayF64:
    """(N,) pelvis height: nominal, lowered (smoothly, never less than needed) so both legs reach."""
    reach = MAX_REACH * body.leg_m
    horizontal = np.linalg.norm(hips_xy - ankles[:, :, :2], axis=-1)
    highest = ankles[:, :, 2] + np.sqrt(np.maximum(reach**2 - horizontal**2, 0.0))
    lowering = np.maximum(nominal_z - highest.min(axis=1), 0.0)
    # A moving mean of a moving max over the same window is >= the original everywhere: smooth and safe.
    size = 2 * max(1, round(0.1 * rate_hz)) + 1
    return nominal_z - uniform_filter1d(maximum_filter1d(lowering, size, mode="nearest"), size, mode="nearest")


def _within_reach(hips: NDArrayF64, ankles: NDArrayF64, reach_m: float) -> NDArrayF64:
    """Ankles pulled towards the hip where a target is out of reach (only when the pelvis cannot go lower)."""
    offset = ankles - hips
    distance = np.linalg.norm(offset, axis=-1, keepdims=True)
    return hips + offset * np.minimum(1.0, reach_m / distance)


def _two_bone_ik(hips: NDArrayF64, ankles: NDArrayF64, pole: NDArrayF64, body: ActorBody) -> NDArrayF64:
    """(N, 2, 3) knees: exactly thigh from the hip and shin from the ankle, bending towards `pole` (N, 1, 3)."""
    thigh, shin = body.thigh_m, body.shin_m
    offset = ankles - hips
    distance = np.clip(np.linalg.norm(offset, axis=-1, keepdims=True), abs(thigh - shin) + 1e-6, thigh + shin)
    axis = offset / np.linalg.norm(offset, axis=-1, keepdims=True)
    along = (thigh**2 - shin**2 + distance**2) / (2.0 * distance)
    across = np.sqrt(np.maximum(thigh**2 - along**2, 0.0))
    bend = pole - np.sum(pole * axis, axis=-1, keepdims=True) * axis
    bend = bend / np.linalg.norm(bend, axis=-1, keepdims=True)
    return hips + along * axis + across * bend


def _arms(
    shoulders: NDArrayF64, R_yaw: NDArrayF64, swing: NDArrayF64, angle: NDArrayF64, body: ActorBody
) -> tuple[NDArrayF64, NDArrayF64]:
    """(N, 2, 3) elbows and wrists: arms hang and swing in the sagittal plane, opposite to the same-side leg."""
    # Left arm forward (positive) when the right leg is forward, i.e. at right footfalls (angle = pi).
    forward_rad = -swing[:, None] * np.cos(angle)[:, None] * _SIDE_SIGN[None, :]
    flex = ELBOW_FLEX_RAD + ELBOW_FLEX_PER_SWING * np.maximum(forward_rad, 0.0)

    def direction(pitch: NDArrayF64) -> NDArrayF64:
        """(N, 2, 3) unit vectors in map: down, tipped forward by `pitch`, abducted outward."""
        local = np.stack([np.sin(pitch) * np.cos(ARM_ABDUCTION_RAD),
                          np.broadcast_to(_SIDE_SIGN * np.sin(ARM_ABDUCTION_RAD), pitch.shape),
                          -np.cos(pitch) * np.cos(ARM_ABDUCTION_RAD)], axis=-1)  # fmt: skip
        return np.einsum("nij,nsj->nsi", R_yaw, local)

    elbows = shoulders + body.upper_arm_m * direction(forward_rad)
    wrists = elbows + body.forearm_m * direction(forward_rad + flex)
    return elbows, wrists
