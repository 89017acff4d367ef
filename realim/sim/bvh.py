"""BVH motion capture: parser, forward kinematics, mapping onto the 18-joint skeleton, retargeting onto a Walk."""

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum, unique
from pathlib import Path
from typing import Final

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.spatial.transform import Rotation

from realim.errors import FormatError, SimError
from realim.format.skeleton import NUM_JOINTS, ROOT, Joint, hip_center
from realim.geometry import rot_z
from realim.sim.actor import FACE_JOINTS, FACE_TEMPLATE, MEAN_PROPORTIONS, ActorBody
from realim.sim.gait_stats import steady_walking, step_events, torso_facing_rad
from realim.sim.walker import Walk
from realim.typing import NDArrayF64

__all__ = [
    "BANDAI_JOINT_MAP",
    "BvhClip",
    "BvhJoint",
    "BvhJointMap",
    "Motion",
    "PositionMode",
    "forward_kinematics",
    "load_motion",
    "parse_bvh",
    "read_bvh",
    "resolve_position_mode",
    "retarget_walk",
    "skeleton_from_bvh",
]

_ROTATION_CHANNELS: Final = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
_POSITION_CHANNELS: Final = {"Xposition": 0, "Yposition": 1, "Zposition": 2}


@unique
class PositionMode(Enum):
    """How a joint's position channels combine with its OFFSET."""

    ADD = "add"  # translation = OFFSET + position channels (the BVH textbook reading)
    REPLACE = "replace"  # translation = position channels (Bandai Namco and other 6-channel exports)
    AUTO = "auto"  # REPLACE when every joint has 6 channels, else ADD


@dataclass(frozen=True)
class BvhJoint:
    """One node of a BVH hierarchy.

    Attributes:
        name: joint name; an End Site is named `<parent>_end`.
        parent: index of the parent joint, -1 for the root.
        offset: (3,) OFFSET in the parent's frame, file units.
        channels: channel names in file order, e.g. ("Xposition", ..., "Zrotation", "Xrotation", "Yrotation").
        first_channel: column of the first channel in the motion table.
        end_site: True for an End Site (a leaf without channels).
    """

    name: str
    parent: int
    offset: NDArrayF64
    channels: tuple[str, ...]
    first_channel: int
    end_site: bool


@dataclass(frozen=True)
class BvhClip:
    """A parsed BVH file.

    Attributes:
        joints: the hierarchy, parents before children.
        motion: (T, C) channel values per frame, file units and degrees.
        frame_time_s: seconds per frame.
        source: where the clip came from (for messages).
    """

    joints: tuple[BvhJoint, ...]
    motion: NDArrayF64
    frame_time_s: float
    source: str

    def __post_init__(self) -> None:
        n_channels = sum(len(j.channels) for j in self.joints)
        if self.motion.ndim != 2 or self.motion.shape[1] != n_channels:
            msg = (f"{self.source}: motion has shape {self.motion.shape}, the hierarchy declares {n_channels} "
                   "channels; re-export the file")  # fmt: skip
            raise FormatError(msg)
        if not self.frame_time_s > 0.0:
            msg = f"{self.source}: Frame Time {self.frame_time_s} is not positive; fix the MOTION header"
            raise FormatError(msg)

    def index(self, name: str) -> int:
        """Index of the joint called `name`.

        Raises:
            FormatError: no joint of that name.
        """
        for i, joint in enumerate(self.joints):
            if joint.name == name:
                return i
        msg = f"{self.source}: no joint {name!r}; pass a joint map that matches this skeleton"
        raise FormatError(msg)


def parse_bvh(text: str, *, source: str = "<bvh>") -> BvhClip:
    """Parse the HIERARCHY and MOTION sections of a BVH file.

    Args:
        text: the whole file.
        source: name used in error messages.

    Returns:
        The clip, with every channel kept in its declared order.

    Raises:
        FormatError: the text is not a well-formed BVH file.
    """
    tokens = text.split()
    joints: list[BvhJoint] = []
    stack: list[int] = []
    n_channels = 0
    pos = 0
    try:
        if tokens[0] != "HIERARCHY":
            msg = f"{source}: does not start with HIERARCHY; is it a BVH file?"
            raise FormatError(msg)
        pos = 1
        while tokens[pos] != "MOTION":
            word = tokens[pos]
            if word in ("ROOT", "JOINT", "End"):
                name = tokens[pos + 1] if word != "End" else f"{joints[stack[-1]].name}_end"
                if tokens[pos + 2] != "{" or tokens[pos + 3] != "OFFSET":
                    msg = f"{source}: joint {name!r} lacks '{{ OFFSET'; the hierarchy is malformed"
                    raise FormatError(msg)
                offset = np.array([float(v) for v in tokens[pos + 4 : pos + 7]])
                pos += 7
                channels: tuple[str, ...] = ()
                if tokens[pos] == "CHANNELS":
                    count = int(tokens[pos + 1])
                    channels = tuple(tokens[pos + 2 : pos + 2 + count])
                    unknown = set(channels) - set(_ROTATION_CHANNELS) - set(_POSITION_CHANNELS)
                    if unknown:
                        msg = f"{source}: joint {name!r} has unknown channels {sorted(unknown)}"
                        raise FormatError(msg)
                    pos += 2 + count
                parent = stack[-1] if stack else -1
                joints.append(BvhJoint(name, parent, offset, channels, n_channels, word == "End"))
                n_channels += len(channels)
                stack.append(len(joints) - 1)
            elif word == "}":
                stack.pop()
                pos += 1
            else:
                msg = f"{source}: unexpected {word!r} in HIERARCHY; the hierarchy is malformed"
                raise FormatError(msg)
        if stack:
            msg = f"{source}: HIERARCHY has unbalanced braces; the file is truncated or malformed"
            raise FormatError(msg)
        if tokens[pos + 1] != "Frames:" or tokens[pos + 3 : pos + 5] != ["Frame", "Time:"]:
            msg = f"{source}: MOTION lacks 'Frames:' and 'Frame Time:'; the header is malformed"
            raise FormatError(msg)
        n_frames = int(tokens[pos + 2])
        frame_time_s = float(tokens[pos + 5])
        values = np.array(tokens[pos + 6 :], dtype=np.float64)
    except (IndexError, ValueError) as err:
        msg = f"{source}: cannot parse BVH ({err}); the file is truncated or malformed"
        raise FormatError(msg) from err
    if values.size != n_frames * n_channels:
        msg = (f"{source}: MOTION has {values.size} values, expected {n_frames} frames x {n_channels} channels; "
               "the file is truncated")  # fmt: skip
        raise FormatError(msg)
    return BvhClip(tuple(joints), values.reshape(n_frames, n_channels), frame_time_s, source)


def read_bvh(path: Path | str) -> BvhClip:
    """Read and parse a BVH file.

    Raises:
        FormatError: the file is missing or malformed.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        msg = f"{path}: cannot read ({err.strerror}); check the path"
        raise FormatError(msg) from err
    return parse_bvh(text, source=str(path))


def resolve_position_mode(clip: BvhClip, mode: PositionMode) -> PositionMode:
    """The concrete mode (ADD or REPLACE) for `clip`: AUTO is REPLACE when every joint has 6 channels."""
    if mode is not PositionMode.AUTO:
        return mode
    six = all(len(joint.channels) == 6 for joint in clip.joints if not joint.end_site)
    return PositionMode.REPLACE if six else PositionMode.ADD


def forward_kinematics(clip: BvhClip, *, mode: PositionMode = PositionMode.AUTO) -> tuple[NDArrayF64, NDArrayF64]:
    """Global joint positions and orientations of every frame.

    Rotation channels compose in their declared order as intrinsic rotations (BVH: the local rotation for
    "Zrotation Xrotation Yrotation" is Rz @ Rx @ Ry).

    Args:
        clip: the parsed BVH.
        mode: how position channels combine with OFFSET.

    Returns:
        positions (T, J, 3) in the file's world frame and units; rotations (T, J, 3, 3) of each joint's frame
        in the world frame.
    """
    mode = resolve_position_mode(clip, mode)
    n_frames, n_joints = clip.motion.shape[0], len(clip.joints)
    positions = np.zeros((n_frames, n_joints, 3))
    rotations = np.zeros((n_frames, n_joints, 3, 3))
    for j, joint in enumerate(clip.joints):
        local_R, local_t = _local_transform(clip, joint, mode)
        if joint.parent < 0:
            rotations[:, j], positions[:, j] = local_R, local_t
        else:
            parent_R = rotations[:, joint.parent]
            rotations[:, j] = parent_R @ local_R
            positions[:, j] = positions[:, joint.parent] + np.einsum("tij,tj->ti", parent_R, local_t)
    return positions, rotations


def _local_transform(clip: BvhClip, joint: BvhJoint, mode: PositionMode) -> tuple[NDArrayF64, NDArrayF64]:
    """(T, 3, 3) local rotation and (T, 3) local translation of one joint."""
    n_frames = clip.motion.shape[0]
    columns = clip.motion[:, joint.first_channel : joint.first_channel + len(joint.channels)]
    translation = np.broadcast_to(joint.offset, (n_frames, 3)).copy()
    position_axes = [(k, _POSITION_CHANNELS[c]) for k, c in enumerate(joint.channels) if c in _POSITION_CHANNELS]
    if position_axes and mode is PositionMode.REPLACE:
        translation[:] = 0.0
    for k, axis in position_axes:
        translation[:, axis] += columns[:, k]
    rotation_cols = [k for k, c in enumerate(joint.channels) if c in _ROTATION_CHANNELS]
    if not rotation_cols:
        return np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy(), translation
    order = "".join(_ROTATION_CHANNELS[joint.channels[k]] for k in rotation_cols)
    R = Rotation.from_euler(order, columns[:, rotation_cols], degrees=True).as_matrix()
    return R, translation


@dataclass(frozen=True)
class BvhJointMap:
    """Which BVH joints stand for the 18-joint skeleton.

    Attributes:
        body: (skeleton joint, BVH joint name) for shoulders, elbows, wrists, hips, knees and ankles.
        head: BVH joint whose frame carries the face (nose, eyes, ears are placed rigidly in it).
        neck: BVH joint below `head`; the head-to-neck direction picks the head frame's up axis.
    """

    body: tuple[tuple[Joint, str], ...]
    head: str
    neck: str


BANDAI_JOINT_MAP: Final = BvhJointMap(
    body=(
        (Joint.LEFT_SHOULDER, "UpperArm_L"), (Joint.RIGHT_SHOULDER, "UpperArm_R"),
        (Joint.LEFT_ELBOW, "LowerArm_L"), (Joint.RIGHT_ELBOW, "LowerArm_R"),
        (Joint.LEFT_WRIST, "Hand_L"), (Joint.RIGHT_WRIST, "Hand_R"),
        (Joint.LEFT_HIP, "UpperLeg_L"), (Joint.RIGHT_HIP, "UpperLeg_R"),
        (Joint.LEFT_KNEE, "LowerLeg_L"), (Joint.RIGHT_KNEE, "LowerLeg_R"),
        (Joint.LEFT_ANKLE, "Foot_L"), (Joint.RIGHT_ANKLE, "Foot_R"),
    ),
    head="Head",
    neck="Neck",
)  # fmt: skip

# BVH is y up; Sim-IM is z up. A cyclic permutation of the axes (a proper rotation): x_zup = z, y = x, z = y.
_ZUP_FROM_YUP: Final = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_SIGNED_AXES: Final = np.concatenate([np.eye(3), -np.eye(3)])


@dataclass(frozen=True)
class Motion:
    """A motion-capture clip on the 18-joint skeleton.

    Attributes:
        joints_zup_m: (T, 18, 3) joints, z up, floor at z = 0, metres; the frame's x/y axes are the capture's.
        rate_hz: frames per second.
        source: where the clip came from.
    """

    joints_zup_m: NDArrayF64
    rate_hz: float
    source: str

    def __post_init__(self) -> None:
        if self.joints_zup_m.ndim != 3 or self.joints_zup_m.shape[1:] != (NUM_JOINTS, 3):
            msg = f"{self.source}: joints have shape {self.joints_zup_m.shape}, expected (T, 18, 3)"
            raise FormatError(msg)
        if not self.rate_hz > 0.0:
            msg = f"{self.source}: rate_hz={self.rate_hz!r} must be positive"
            raise FormatError(msg)


def load_motion(
    path: Path | str,
    *,
    joint_map: BvhJointMap = BANDAI_JOINT_MAP,
    unit_m: float = 0.01,
    mode: PositionMode = PositionMode.AUTO,
) -> Motion:
    """Read a y-up BVH file onto the 18-joint skeleton.

    Args:
        path: the .bvh file.
        joint_map: which BVH joints stand for the skeleton's joints.
        unit_m: metres per file unit (0.01 for centimetres).
        mode: how position channels combine with OFFSET.

    Returns:
        The clip in metres, z up, hip centre as joint 17.

    Raises:
        FormatError: the file is malformed or lacks a mapped joint.
    """
    clip = read_bvh(path)
    positions, rotations = forward_kinematics(clip, mode=mode)
    return Motion(skeleton_from_bvh(clip, positions, rotations, joint_map, unit_m), 1.0 / clip.frame_time_s,
                  clip.source)  # fmt: skip


def skeleton_from_bvh(
    clip: BvhClip, positions: NDArrayF64, rotations: NDArrayF64, joint_map: BvhJointMap, unit_m: float
) -> NDArrayF64:
    """Map forward-kinematics output onto the 18-joint skeleton.

    The face is approximated rigidly in the head joint's frame: its up axis is the head joint's local axis
    closest to the neck-to-head direction, its forward axis the one closest to the body's facing; nose, eyes
    and ears sit at FACE_TEMPLATE times a head breadth scaled from the leg length (de Leva proportions).

    Args:
        clip: the parsed BVH (for joint names).
        positions: (T, J, 3) from `forward_kinematics`, file units, y up.
        rotations: (T, J, 3, 3) from `forward_kinematics`.
        joint_map: which BVH joints stand for the skeleton's joints.
        unit_m: metres per file unit.

    Returns:
        (T, 18, 3) joints, z up, metres.

    Raises:
        FormatError: a mapped joint is missing.
    """
    positions = positions @ _ZUP_FROM_YUP.T * unit_m
    rotations = _ZUP_FROM_YUP @ rotations
    joints = np.full((positions.shape[0], NUM_JOINTS, 3), np.nan)
    for joint, name in joint_map.body:
        joints[:, joint] = positions[:, clip.index(name)]
    joints[:, ROOT] = hip_center(joints)
    head, neck = clip.index(joint_map.head), clip.index(joint_map.neck)
    head_R = rotations[:, head]  # columns: the head joint's local axes in the z-up world
    up = _closest_axis(head_R, positions[:, head] - positions[:, neck])
    left_hips = joints[:, Joint.LEFT_HIP] - joints[:, Joint.RIGHT_HIP]
    facing = np.stack([left_hips[:, 1], -left_hips[:, 0], np.zeros(len(joints))], axis=1)
    forward = _closest_axis(head_R, facing, exclude=up)
    face_R = np.stack([head_R @ forward, head_R @ np.cross(up, forward), head_R @ up], axis=-1)
    head_breadth_m = (_leg_length_m(joints) * MEAN_PROPORTIONS["head_breadth_m"]
                      / (MEAN_PROPORTIONS["thigh_m"] + MEAN_PROPORTIONS["shin_m"]))  # fmt: skip
    face = positions[:, head, None] + np.einsum("tij,fj->tfi", face_R, FACE_TEMPLATE * head_breadth_m)
    joints[:, list(FACE_JOINTS)] = face
    return joints


def _leg_length_m(joints: NDArrayF64) -> float:
    """Median thigh + shin of the left leg of a (T, 18, 3) track, metres."""
    thigh = np.linalg.norm(joints[:, Joint.LEFT_HIP] - joints[:, Joint.LEFT_KNEE], axis=-1)
    return float(np.median(thigh + np.linalg.norm(joints[:, Joint.LEFT_KNEE] - joints[:, Joint.LEFT_ANKLE], axis=-1)))


def _closest_axis(R: NDArrayF64, direction: NDArrayF64, exclude: NDArrayF64 | None = None) -> NDArrayF64:
    """The signed local axis (3,) of frames R (T, 3, 3) best aligned, on average, with world `direction` (T, 3)."""
    unit = direction / np.linalg.norm(direction, axis=-1, keepdims=True)
    score = np.einsum("tij,ti,aj->a", R, unit, _SIGNED_AXES)
    if exclude is not None:
        score[np.abs(_SIGNED_AXES @ exclude) > 0.5] = -np.inf
    return _SIGNED_AXES[int(np.argmax(score))]


def retarget_walk(walk: Walk, body: ActorBody, clips: Sequence[Motion]) -> NDArrayF64:
    """Play real walking clips along a Walk, on the actor's body.

    Each clip's steady walking is cut to whole strides and expressed in its pelvis heading frame (the
    stride-averaged hip-centre path and torso facing), scaled by the actor's leg length over the clip's,
    and the clips are looped in order. Playback is time-warped by distance walked (walk speed / clip speed),
    the pose placed on the walk's pelvis path and torso yaw, turned at the head by the head yaw, and
    rebuilt with the actor's exact segment lengths (a rigid torso and head fitted to the clip's).

    Approximate: feet slide where the walk's speed or curvature differs from the clips' (tight turns,
    sudden stops: a pause freezes the pose mid-stride); straight clips give no crab style (a sideways walk
    plays forward steps sideways).

    Args:
        walk: the path, torso and head yaw to follow.
        body: the actor.
        clips: one or more walking clips (`load_motion`), each with at least two strides of steady walking.

    Returns:
        (N, 18, 3) joints in `map`, z up, floor at z = 0, metres.

    Raises:
        SimError: no clips, or a clip without enough steady walking.
    """
    if not clips:
        msg = "retarget_walk: no clips; pass at least one walking Motion (--motion DIR with .bvh files)"
        raise SimError(msg)
    segments = [_stride_segment(clip, body) for clip in clips]
    poses = np.concatenate([pose for pose, _ in segments])
    steps = np.concatenate([step for _, step in segments])
    distance = np.concatenate([[0.0], np.cumsum(steps)])  # at each library frame, and at the wrap-around
    walked = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(walk.root_xy_m, axis=0), axis=1))])
    position = np.interp(walked % distance[-1], distance, np.arange(distance.size))
    lower = np.floor(position).astype(int)
    frac = (position - lower)[:, None, None]
    local = (1.0 - frac) * poses[lower % len(poses)] + frac * poses[(lower + 1) % len(poses)]
    local = _with_body(local, body, walk.head_yaw_rad)
    joints_map = np.einsum("nij,nkj->nki", rot_z(walk.torso_yaw_rad), local)
    joints_map[:, :, :2] += walk.root_xy_m[:, None]
    joints_map[:, ROOT] = hip_center(joints_map)  # exactly, after the rounding of the placement
    return joints_map


def _stride_segment(clip: Motion, body: ActorBody) -> tuple[NDArrayF64, NDArrayF64]:
    """A clip's steady walking cut to an even number of steps: (F, 18, 3) poses in the pelvis heading frame,
    scaled to the actor and standing on the floor, and (F,) the heading frame's travel from each frame to
    the next, metres."""
    joints = clip.joints_zup_m
    try:
        steady = steady_walking(joints, clip.rate_hz)
        events = steady.start + step_events(joints[steady], clip.rate_hz)
    except SimError as err:
        msg = f"{clip.source}: too little steady walking to retarget ({err}); pass a longer walking clip"
        raise SimError(msg) from err
    n_steps = 2 * ((events.size - 1) // 2)  # whole strides, so that the loop joins like phases
    first, last = round(events[0]), round(events[n_steps])
    stride = round(2.0 * (last - first) / n_steps)  # frames; averaging over it removes the sway
    path_xy = uniform_filter1d(joints[:, ROOT, :2], stride, axis=0, mode="nearest")
    yaw = uniform_filter1d(torso_facing_rad(joints), stride, mode="nearest")
    origin = np.zeros((len(joints), 1, 3))
    origin[:, 0, :2] = path_xy
    local = np.einsum("nji,nkj->nki", rot_z(yaw), joints - origin)  # R^T (p - origin): into the heading frame
    scale = body.leg_m / _leg_length_m(joints)
    ankle_m = np.percentile(joints[steady][:, [Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE], 2], 5)
    local = local[first:last] * scale
    local[:, :, 2] += body.ankle_height_m - scale * ankle_m
    travel = scale * np.linalg.norm(np.diff(path_xy[first : last + 1], axis=0), axis=1)
    return local, travel


def _with_body(reference: NDArrayF64, body: ActorBody, head_yaw_rad: NDArrayF64) -> NDArrayF64:
    """(N, 18, 3) joints with the actor's exact lengths, following the directions of `reference` (N, 18, 3).

    Torso (hips, shoulders) and face are rigid templates fitted to the reference (Kabsch); limbs keep the
    reference's bone directions; the face turns by `head_yaw_rad` (N,) about the vertical.
    """
    torso = np.array([[0.0, 0.5 * body.pelvis_width_m, 0.0], [0.0, -0.5 * body.pelvis_width_m, 0.0],
                      [0.0, 0.5 * body.shoulder_width_m, body.torso_m],
                      [0.0, -0.5 * body.shoulder_width_m, body.torso_m]])  # fmt: skip
    torso_joints = [Joint.LEFT_HIP, Joint.RIGHT_HIP, Joint.LEFT_SHOULDER, Joint.RIGHT_SHOULDER]
    joints = np.empty_like(reference)
    R_torso = _kabsch(torso, reference[:, torso_joints])
    joints[:, torso_joints] = reference[:, ROOT, None] + np.einsum("nij,kj->nki", R_torso, torso)
    joints[:, ROOT] = hip_center(joints)
    for root, mid, tip, first_m, second_m in (
        (Joint.LEFT_HIP, Joint.LEFT_KNEE, Joint.LEFT_ANKLE, body.thigh_m, body.shin_m),
        (Joint.RIGHT_HIP, Joint.RIGHT_KNEE, Joint.RIGHT_ANKLE, body.thigh_m, body.shin_m),
        (Joint.LEFT_SHOULDER, Joint.LEFT_ELBOW, Joint.LEFT_WRIST, body.upper_arm_m, body.forearm_m),
        (Joint.RIGHT_SHOULDER, Joint.RIGHT_ELBOW, Joint.RIGHT_WRIST, body.upper_arm_m, body.forearm_m),
    ):
        joints[:, mid] = joints[:, root] + first_m * _unit(reference[:, mid] - reference[:, root])
        joints[:, tip] = joints[:, mid] + second_m * _unit(reference[:, tip] - reference[:, mid])
    face = body.face_offsets_m() - body.face_offsets_m().mean(axis=0)
    R_face = rot_z(head_yaw_rad) @ _kabsch(face, reference[:, list(FACE_JOINTS)])
    # The face centre keeps the reference's direction from the shoulder centre at the actor's distance.
    shoulders = [Joint.LEFT_SHOULDER, Joint.RIGHT_SHOULDER]
    neck_m = np.linalg.norm(body.face_offsets_m().mean(axis=0) + np.array([0.0, 0.0, body.neck_m]))
    centre = joints[:, shoulders].mean(axis=1) + neck_m * _unit(
        reference[:, list(FACE_JOINTS)].mean(axis=1) - reference[:, shoulders].mean(axis=1)
    )
    joints[:, list(FACE_JOINTS)] = centre[:, None] + np.einsum("nij,kj->nki", R_face, face)
    return joints


def _kabsch(template: NDArrayF64, points: NDArrayF64) -> NDArrayF64:
    """(N, 3, 3) rotations best mapping the centred template (K, 3) onto each frame's centred points (N, K, 3)."""
    H = np.einsum("ki,nkj->nij", template - template.mean(axis=0), points - points.mean(axis=1, keepdims=True))
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.zeros_like(H)
    D[:, 0, 0], D[:, 1, 1], D[:, 2, 2] = 1.0, 1.0, d
    return np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)


def _unit(v: NDArrayF64) -> NDArrayF64:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
