"""Gait statistics of any (N, 18, 3) z-up joint track, computed the same way for real capture and Sim-IM."""

import itertools
from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.errors import SimError
from realim.format.skeleton import ROOT, Joint
from realim.sim.actor import EYE_HEIGHT_PER_STATURE
from realim.typing import NDArrayF64, NDArrayFloat

__all__ = ["GaitStats", "gait_statistics", "steady_walking", "step_events", "torso_facing_rad"]

_SMOOTH_S: Final = 1.0  # window that averages out the within-stride sway of the pelvis
_CROSSING_BAND_M: Final = 0.02  # hysteresis on the ankles' fore-aft separation, against jitter
_DETREND_S: Final = 2.5  # longer than the slowest stride: what the separation keeps over it is no step
_MIN_STEPS: Final = 3


@dataclass(frozen=True)
class GaitStats:
    """Summary of a walking track.

    Attributes:
        speed_mps: mean horizontal speed of the hip centre, stride-averaged, m/s.
        step_frequency_hz: steps per second (two steps per stride).
        hip_height_m: mean height of the hip centre above the floor (z = 0), m.
        height_m: stature the ratios use (given, or estimated from the eye height).
        hip_height_ratio: hip_height_m / height_m.
        pelvis_bob_m: vertical hip-centre excursion within a step, peak-to-peak, median over steps, m.
        arm_swing_m: fore-aft wrist excursion relative to the hip centre in the heading frame, peak-to-peak,
            median over strides and mean of both wrists, m.
        shin_thigh_ratio: knee-ankle over hip-knee length (both legs).
        forearm_upper_arm_ratio: elbow-wrist over shoulder-elbow length (both arms).
        leg_height_ratio: (thigh + shin) / height_m.
        shoulder_hip_width_ratio: shoulder-shoulder over hip-hip distance.
    """

    speed_mps: float
    step_frequency_hz: float
    hip_height_m: float
    height_m: float
    hip_height_ratio: float
    pelvis_bob_m: float
    arm_swing_m: float
    shin_thigh_ratio: float
    forearm_upper_arm_ratio: float
    leg_height_ratio: float
    shoulder_hip_width_ratio: float


def gait_statistics(joints_zup_m: NDArrayFloat, rate_hz: float, *, height_m: float | None = None) -> GaitStats:
    """Gait statistics of a walking track.

    Args:
        joints_zup_m: (N, 18, 3) joints, any z-up frame with the floor at z = 0, metres; one walking bout
            (trim starts and stops with `steady_walking` first).
        rate_hz: sampling rate.
        height_m: stature for the ratios; None estimates it as mean eye height / EYE_HEIGHT_PER_STATURE.

    Returns:
        The statistics.

    Raises:
        SimError: the track is not (N, 18, 3), contains NaN, or has fewer than 3 steps.
    """
    joints = _checked(joints_zup_m)
    root = joints[:, ROOT]
    velocity = _stride_velocity(root[:, :2], rate_hz)
    events = step_events(joints, rate_hz)
    if height_m is None:
        eyes = joints[:, [Joint.LEFT_EYE, Joint.RIGHT_EYE], 2]
        height_m = float(eyes.mean() / EYE_HEIGHT_PER_STATURE)
    lengths = _median_lengths(joints)
    hip_height = float(root[:, 2].mean())
    return GaitStats(
        speed_mps=float(np.linalg.norm(velocity, axis=1).mean()),
        step_frequency_hz=_step_frequency_hz(events, rate_hz),
        hip_height_m=hip_height,
        height_m=height_m,
        hip_height_ratio=hip_height / height_m,
        pelvis_bob_m=_median_peak_to_peak(root[:, 2], events),
        arm_swing_m=_arm_swing(joints, events),
        shin_thigh_ratio=lengths["shin"] / lengths["thigh"],
        forearm_upper_arm_ratio=lengths["forearm"] / lengths["upper_arm"],
        leg_height_ratio=(lengths["thigh"] + lengths["shin"]) / height_m,
        shoulder_hip_width_ratio=lengths["shoulders"] / lengths["hips"],
    )


def steady_walking(joints_zup_m: NDArrayFloat, rate_hz: float, *, speed_fraction: float = 0.9) -> slice:
    """Frames of the steady walking bout: from the first to the last frame whose stride-averaged hip-centre
    speed reaches `speed_fraction` of the track's 90th-percentile speed (drops the start and the stop).

    Args:
        joints_zup_m: (N, 18, 3) joints, z up, metres.
        rate_hz: sampling rate.
        speed_fraction: fraction of the 90th-percentile speed that counts as steady.

    Returns:
        A slice into the frame axis.

    Raises:
        SimError: the track is malformed or never moves.
    """
    joints = _checked(joints_zup_m)
    speed = np.linalg.norm(_stride_velocity(joints[:, ROOT, :2], rate_hz), axis=1)
    steady = np.flatnonzero(speed >= speed_fraction * np.percentile(speed, 90))
    if speed.max() <= 0.0 or steady.size == 0:
        msg = "joint track: the hip centre never moves; pass a walking track"
        raise SimError(msg)
    return slice(int(steady[0]), int(steady[-1]) + 1)


def step_events(joints_zup_m: NDArrayFloat, rate_hz: float) -> NDArrayF64:
    """Fractional frame indices at which the swinging ankle passes the planted one.

    The ankles' separation along the direction of travel (not the facing, so crab walking counts too)
    swings about its running mean once per step: in normal walking the feet pass each other, when
    side-stepping they spread and close. Each crossing of the running mean, with a 2 cm hysteresis band,
    is one step.

    Args:
        joints_zup_m: (N, 18, 3) joints, z up, metres.
        rate_hz: sampling rate.

    Returns:
        (S,) increasing fractional frame indices, one per step.

    Raises:
        SimError: fewer than 3 steps.
    """
    joints = _checked(joints_zup_m)
    velocity = _stride_velocity(joints[:, ROOT, :2], rate_hz)
    direction = velocity / np.maximum(np.linalg.norm(velocity, axis=1, keepdims=True), 1e-9)
    ankles = joints[:, Joint.LEFT_ANKLE, :2] - joints[:, Joint.RIGHT_ANKLE, :2]
    separation = np.sum(ankles * direction, axis=1)
    separation = separation - _running_mean(separation, round(0.5 * _DETREND_S * rate_hz))
    state = np.where(separation > _CROSSING_BAND_M, 1, np.where(separation < -_CROSSING_BAND_M, -1, 0))
    # Hold the last definite side through the band, so jitter around zero does not count as steps.
    last_definite = np.maximum.accumulate(np.where(state != 0, np.arange(state.size), 0))
    held = state[last_definite]
    flips = np.flatnonzero((held[:-1] != 0) & (held[1:] != held[:-1]))
    events = np.array([_zero_crossing(separation, int(last_definite[f]), int(f) + 1) for f in flips])
    if events.size < _MIN_STEPS:
        msg = f"joint track: {events.size} steps found, need at least {_MIN_STEPS}; pass a longer walking track"
        raise SimError(msg)
    return events


def _running_mean(signal: NDArrayF64, half_window: int) -> NDArrayF64:
    """Mean over [i - half_window, i + half_window], of the samples that exist (one-sided at the ends)."""
    total = np.concatenate([[0.0], np.cumsum(signal)])
    idx = np.arange(signal.size)
    lo, hi = np.maximum(idx - half_window, 0), np.minimum(idx + half_window + 1, signal.size)
    return (total[hi] - total[lo]) / (hi - lo)


def _step_frequency_hz(events: NDArrayF64, rate_hz: float) -> float:
    """Steps per second over whole strides: left and right steps may differ in length (crab walking)."""
    n_steps = 2 * ((events.size - 1) // 2)
    return float(n_steps * rate_hz / (events[n_steps] - events[0]))


def _zero_crossing(signal: NDArrayF64, start: int, stop: int) -> float:
    """Fractional index in [start, stop] where `signal` changes sign (linear interpolation)."""
    segment = signal[start : stop + 1]
    k = int(np.flatnonzero(np.sign(segment[:-1]) != np.sign(segment[1:]))[0])
    a, b = segment[k], segment[k + 1]
    return float(start + k + a / (a - b))


def _checked(joints_zup_m: NDArrayFloat) -> NDArrayF64:
    joints = np.asarray(joints_zup_m, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (18, 3):
        msg = f"joint track: shape {joints.shape}, expected (N, 18, 3); pass the 18-joint layout"
        raise SimError(msg)
    if not np.isfinite(joints).all():
        msg = "joint track: contains NaN or inf; fill or cut the gaps before computing gait statistics"
        raise SimError(msg)
    return joints


def _stride_velocity(xy_m: NDArrayF64, rate_hz: float) -> NDArrayF64:
    """(N, 2) velocity from a central difference over about one stride, one-sided at the ends."""
    n = xy_m.shape[0]
    half = max(1, min(round(0.5 * _SMOOTH_S * rate_hz), (n - 1) // 2))
    idx = np.arange(n)
    ahead, behind = np.minimum(idx + half, n - 1), np.maximum(idx - half, 0)
    return (xy_m[ahead] - xy_m[behind]) * rate_hz / (ahead - behind)[:, None]


def torso_facing_rad(joints_zup_m: NDArrayFloat) -> NDArrayF64:
    """Facing of the torso: the horizontal perpendicular to the hip and shoulder lines, to the front.

    Args:
        joints_zup_m: (N, 18, 3) joints, z up.

    Returns:
        (N,) yaw about +z, radians, unwrapped (continuous over frames).
    """
    joints = np.asarray(joints_zup_m, dtype=np.float64)
    left = (joints[:, Joint.LEFT_HIP, :2] - joints[:, Joint.RIGHT_HIP, :2]
            + joints[:, Joint.LEFT_SHOULDER, :2] - joints[:, Joint.RIGHT_SHOULDER, :2])  # fmt: skip
    return np.unwrap(np.arctan2(-left[:, 0], left[:, 1]))


def _heading(joints: NDArrayF64) -> NDArrayF64:
    """(N, 2) unit facing of the torso."""
    yaw = torso_facing_rad(joints)
    return np.stack([np.cos(yaw), np.sin(yaw)], axis=1)


def _median_peak_to_peak(signal: NDArrayF64, events: NDArrayF64) -> float:
    """Median over the intervals between consecutive events of max - min of `signal`."""
    bounds = np.round(events).astype(int)
    return float(np.median([np.ptp(signal[a : b + 1]) for a, b in itertools.pairwise(bounds)]))


def _arm_swing(joints: NDArrayF64, events: NDArrayF64) -> float:
    heading = _heading(joints)
    strides = events[::2]
    if strides.size < 2:
        strides = events[[0, -1]]
    swings = []
    for wrist in (Joint.LEFT_WRIST, Joint.RIGHT_WRIST):
        fore_aft = np.sum((joints[:, wrist, :2] - joints[:, ROOT, :2]) * heading, axis=1)
        swings.append(_median_peak_to_peak(fore_aft, strides))
    return float(np.mean(swings))


def _median_lengths(joints: NDArrayF64) -> dict[str, float]:
    def length(a: list[Joint], b: list[Joint]) -> float:
        return float(np.median(np.linalg.norm(joints[:, a] - joints[:, b], axis=-1)))

    return {
        "thigh": length([Joint.LEFT_HIP, Joint.RIGHT_HIP], [Joint.LEFT_KNEE, Joint.RIGHT_KNEE]),
        "shin": length([Joint.LEFT_KNEE, Joint.RIGHT_KNEE], [Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE]),
        "upper_arm": length([Joint.LEFT_SHOULDER, Joint.RIGHT_SHOULDER], [Joint.LEFT_ELBOW, Joint.RIGHT_ELBOW]),
        "forearm": length([Joint.LEFT_ELBOW, Joint.RIGHT_ELBOW], [Joint.LEFT_WRIST, Joint.RIGHT_WRIST]),
        "shoulders": length([Joint.LEFT_SHOULDER], [Joint.RIGHT_SHOULDER]),
        "hips": length([Joint.LEFT_HIP], [Joint.RIGHT_HIP]),
    }
