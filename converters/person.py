"""The person's track in `map`: keypoint frames lifted (`realim.converters.lift.lift_person`), cleaned in time.

Keypoint stamps are mapped into the front camera's clock; each frame's camera pose is the robot pose
interpolated at that corrected stamp (not the latest tf) times the rear camera's static mount. Frames outside
the robot's poses are left out; joints and frames that jump from their running median are dropped, and short
gaps are interpolated and flagged.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from realim.converters.keypoints import COCO, KeypointFrame
from realim.converters.lift import LiftParams, fill_gaps, lift_person, reject_jumps
from realim.converters.timesync import ClockMap
from realim.errors import ConvertError
from realim.format.camera import PinholeCamera
from realim.format.sequence import HumanTrack, RobotTrack
from realim.format.skeleton import ROOT, Joint
from realim.geometry import interpolate_poses
from realim.typing import NDArrayF32, NDArrayF64

__all__ = ["KeypointStats", "person_track"]


@dataclass(frozen=True)
class KeypointStats:
    """What became of the keypoint frames (the report's `keypoints`).

    Attributes:
        messages: keypoint messages (or detector runs).
        with_person: of them, frames with a person followed.
        depth_matched: frames paired with a depth image.
        lifted_frames: frames in the track before gap filling.
        confident_keypoints_without_depth: share of confident keypoints whose window held no depth on the person.
        joints_rejected_in_time: joints dropped for jumping from their running median.
        frames_rejected_in_time: frames dropped for a hip-centre jump.
        keypoints_hidden_by_the_body: keypoints whose depth was another body segment's.
        joints_placed_by_bone_length: joints re-placed along their ray by a bone length.
        interpolated_frames: frames filled across short gaps.
        outside_robot_poses: depth-matched frames outside the robot poses' time span (left out).
    """

    messages: int
    with_person: int
    depth_matched: int
    lifted_frames: int
    confident_keypoints_without_depth: float
    joints_rejected_in_time: int
    frames_rejected_in_time: int
    keypoints_hidden_by_the_body: int
    joints_placed_by_bone_length: int
    interpolated_frames: int
    outside_robot_poses: int


def person_track(
    frames: Sequence[KeypointFrame],
    windows: Sequence[NDArrayF32 | None],
    cameras: Sequence[PinholeCamera],
    clock: ClockMap,
    robot: RobotTrack,
    T_base_optical: NDArrayF64,
    keypoint_rate_hz: float,
    p: LiftParams,
) -> tuple[HumanTrack, KeypointStats]:
    """The person's 3D track in `map` from the keypoint frames.

    Args:
        frames: the keypoint frames, in stamp order (rear camera clock).
        windows: per frame, (17, P) depth around its keypoints, metres; None where no depth was paired.
        cameras: the rear camera models the frames index.
        clock: rear stamps -> front clock.
        robot: the robot's poses in `map`.
        T_base_optical: (4, 4) the rear camera's optical frame -> `base_link`, metres.
        keypoint_rate_hz: the keypoint rate (frame grid of the gap filling), Hz.
        p: lifting settings.

    Raises:
        ConvertError: no keypoint frame, or fewer than 2 frames lifted.
    """
    if not frames:
        msg = "the recording has no keypoint messages; nothing to lift"
        raise ConvertError(msg)
    n = len(frames)
    t = clock.apply(np.array([fr.stamp_ns for fr in frames]) * 1e-9)
    observed = np.array([w is not None for w in windows])
    first = next((w for w in windows if w is not None), np.zeros((COCO, 1), np.float32))
    depth = np.stack([w if w is not None else np.zeros_like(first) for w in windows])
    conf = np.stack([fr.conf for fr in frames]).astype(np.float32)
    T_map_optical = np.einsum("nij,jk->nik", interpolate_poses(t, robot.t, robot.T_map_base), T_base_optical)
    lifted = lift_person(
        np.stack([fr.uv for fr in frames]),
        conf,
        depth,
        observed,
        np.array([fr.camera for fr in frames]),
        cameras,
        T_map_optical,
        p,
    )
    joints = lifted.joints_map
    in_span = (t >= robot.t[0]) & (t <= robot.t[-1])
    kept = observed & in_span & np.isfinite(joints[:, ROOT]).all(axis=1)
    clean, jumped = reject_jumps(joints[kept], p)
    joints_k, conf_k, t_k = clean[~jumped], conf[kept][~jumped], t[kept][~jumped]
    if t_k.size < 2:
        msg = f"the person was lifted in {t_k.size} frame(s) of {n}; a sequence needs at least 2"
        raise ConvertError(msg)
    conf18 = np.concatenate(
        [conf_k, np.minimum(conf_k[:, Joint.LEFT_HIP], conf_k[:, Joint.RIGHT_HIP])[:, None]], axis=1
    )
    t_out, j_out, c_out, filled = fill_gaps(t_k, joints_k, conf18, 1.0 / keypoint_rate_hz, p.max_gap_s)
    known = np.isfinite(j_out).all(axis=-1)
    j_out[~known] = np.nan
    c_out = np.where(known, c_out, 0.0).astype(np.float32)
    stats = KeypointStats(
        messages=n,
        with_person=int(sum(fr.person for fr in frames)),
        depth_matched=int(observed.sum()),
        lifted_frames=int(t_k.size),
        confident_keypoints_without_depth=round(lifted.no_depth_share, 4),
        joints_rejected_in_time=int((np.isfinite(joints[kept]).all(-1) & ~np.isfinite(clean).all(-1)).sum()),
        frames_rejected_in_time=int(jumped.sum()),
        keypoints_hidden_by_the_body=int(lifted.hidden.sum()),
        joints_placed_by_bone_length=int(lifted.moved.sum()),
        interpolated_frames=int(filled.sum()),
        outside_robot_poses=int((observed & ~in_span).sum()),
    )
    human = HumanTrack(t=t_out, joints_map=j_out.astype(np.float32), conf=c_out, interpolated=filled)
    return human, stats
