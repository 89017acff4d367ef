"""Lifting 2D keypoints to 3D joints with the aligned depth, the camera model and the robot's pose.

Per image and keypoint, the depth is sampled in a small window around the keypoint (never at the (0, 0) of a
dropped keypoint). A first median per window gives each joint a rough depth and the person a reference depth
(the median over shoulders and hips); the final depth is the median of the window's pixels within a band
around that reference, which drops background pixels at silhouette edges and the 0s of depth holes. The
keypoint's viewing ray through the camera model (distortion removed) times that z-depth is the visible
surface; the joint centre lies behind it along the ray by a typical half-depth of the body at that joint.

`lift_person` is the whole lift of one track as a pure function over arrays: keypoints, the depth sampled
around them, the camera models and the camera poses in `map` give the joints in `map`.

In time, each joint is compared with its running median; joints that jump far from it are dropped, and a
frame whose hip centre jumps is dropped whole. Gaps up to a limit are filled by linear interpolation and
flagged.
"""

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.format.camera import PinholeCamera
from realim.format.skeleton import ROOT, Joint, hip_center
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayInt

__all__ = [
    "BONES",
    "COCO",
    "JOINT_SURFACE_DEPTH_M",
    "OCCLUDERS",
    "LiftParams",
    "LiftedPerson",
    "bone_lengths_of",
    "depth_windows",
    "fill_gaps",
    "lift_keypoints",
    "lift_person",
    "refine_with_bones",
    "reject_jumps",
    "running_median",
    "self_occluded",
    "surface_depth",
    "window_pixels",
    "with_root",
]

COCO: Final = 17
# Typical depth of each COCO joint centre behind the body surface a camera sees in front of it, metres:
# anthropometric half-depths at the joint (nose tip and eyes are on the surface; hip joints sit deep in the
# pelvis; limbs at their half thickness).
JOINT_SURFACE_DEPTH_M: Final = np.array(
    [0.02, 0.0, 0.0, 0.02, 0.02, 0.07, 0.07, 0.045, 0.045, 0.035, 0.035, 0.09, 0.09, 0.07, 0.07, 0.05, 0.05]
)
_TORSO: Final = (Joint.LEFT_SHOULDER, Joint.RIGHT_SHOULDER, Joint.LEFT_HIP, Joint.RIGHT_HIP)
J = Joint  # short for the tables below
# Body segments that hide other joints, with a typical half-width, metres.
OCCLUDERS: Final[tuple[tuple[tuple[int, int], float], ...]] = (
    ((J.LEFT_HIP, J.LEFT_SHOULDER), 0.1),
    ((J.RIGHT_HIP, J.RIGHT_SHOULDER), 0.1),
    ((J.LEFT_HIP, J.RIGHT_HIP), 0.1),
    ((J.LEFT_SHOULDER, J.RIGHT_SHOULDER), 0.08),
    ((J.LEFT_HIP, J.LEFT_KNEE), 0.07),
    ((J.RIGHT_HIP, J.RIGHT_KNEE), 0.07),
    ((J.LEFT_KNEE, J.LEFT_ANKLE), 0.05),
    ((J.RIGHT_KNEE, J.RIGHT_ANKLE), 0.05),
    ((J.LEFT_SHOULDER, J.LEFT_ELBOW), 0.05),
    ((J.RIGHT_SHOULDER, J.RIGHT_ELBOW), 0.05),
    ((J.LEFT_ELBOW, J.LEFT_WRIST), 0.04),
    ((J.RIGHT_ELBOW, J.RIGHT_WRIST), 0.04),
)
# Bones whose lengths hold an occluded joint in place, pelvis outward; the face is one rigid piece.
BONES: Final[tuple[tuple[int, int], ...]] = (
    (J.LEFT_HIP, J.RIGHT_HIP),
    (J.LEFT_SHOULDER, J.RIGHT_SHOULDER),
    (J.LEFT_HIP, J.LEFT_SHOULDER),
    (J.RIGHT_HIP, J.RIGHT_SHOULDER),
    (J.LEFT_HIP, J.LEFT_KNEE),
    (J.RIGHT_HIP, J.RIGHT_KNEE),
    (J.LEFT_KNEE, J.LEFT_ANKLE),
    (J.RIGHT_KNEE, J.RIGHT_ANKLE),
    (J.LEFT_SHOULDER, J.LEFT_ELBOW),
    (J.RIGHT_SHOULDER, J.RIGHT_ELBOW),
    (J.LEFT_ELBOW, J.LEFT_WRIST),
    (J.RIGHT_ELBOW, J.RIGHT_WRIST),
    (J.NOSE, J.LEFT_EYE),
    (J.NOSE, J.RIGHT_EYE),
    (J.LEFT_EYE, J.LEFT_EAR),
    (J.RIGHT_EYE, J.RIGHT_EAR),
)


@dataclass(frozen=True)
class LiftParams:
    """Settings of the lift.

    Attributes:
        min_conf: keypoints below this confidence are ignored (ultralytics zeroes them below 0.5).
        window_frac: half-size of the depth window as a fraction of the image width (2-3 px at 1280).
        band_m: depth band around the person's reference depth that counts as the person.
        max_depth_m: farther depth is not trusted.
        jump_m: a joint farther than this from its running median is dropped.
        root_jump_m: a frame whose hip centre is farther than this from its running median is dropped.
        median_frames: length of the running median, frames (odd).
        max_gap_s: gaps up to this long are interpolated (and flagged); longer ones stay gaps.
        bone_tolerance: relative error of a lifted bone length beyond which a joint is re-placed.
    """

    min_conf: float = 0.5
    window_frac: float = 0.002
    band_m: float = 0.4
    max_depth_m: float = 6.0
    jump_m: float = 0.3
    root_jump_m: float = 0.3
    median_frames: int = 7
    max_gap_s: float = 0.4
    bone_tolerance: float = 0.2


def window_pixels(
    uv: NDArrayFloat, valid: NDArrayBool, radius_px: int, shape: tuple[int, int]
) -> tuple[NDArrayInt, NDArrayInt, NDArrayBool]:
    """Pixels of square windows around keypoints.

    Args:
        uv: (K, 2) keypoints, pixels.
        valid: (K,) which keypoints to sample (the others' pixels are all outside).
        radius_px: half-size of the window.
        shape: (H, W) of the image.

    Returns:
        (K * P,) rows, columns (clipped into the image) and True where the pixel is inside and sampled;
        P = (2r + 1)^2, keypoint-major.
    """
    h, w = shape
    off = np.arange(-radius_px, radius_px + 1)
    cu = np.rint(np.asarray(uv)[:, 0]).astype(np.int64)[:, None, None] + off[None, None, :]
    cv = np.rint(np.asarray(uv)[:, 1]).astype(np.int64)[:, None, None] + off[None, :, None]
    cu, cv = np.broadcast_arrays(cu, cv)
    inside = (cu >= 0) & (cu < w) & (cv >= 0) & (cv < h) & np.asarray(valid)[:, None, None]
    return np.clip(cv, 0, h - 1).ravel(), np.clip(cu, 0, w - 1).ravel(), inside.ravel()


def depth_windows(depth_m: NDArrayF32, uv: NDArrayFloat, valid: NDArrayBool, radius_px: int) -> NDArrayF32:
    """Depth pixels around keypoints.

    Args:
        depth_m: (H, W) depth, metres, 0 invalid.
        uv: (K, 2) keypoints, pixels.
        valid: (K,) which keypoints to sample (others get all-zero windows).
        radius_px: half-size of the square window.

    Returns:
        (K, (2r + 1)^2) depths, metres, 0 where invalid or off the image.
    """
    rows, cols, inside = window_pixels(uv, valid, radius_px, depth_m.shape)
    return np.where(inside, depth_m[rows, cols], 0.0).reshape(len(uv), -1).astype(np.float32)


def _nanmedian(values: NDArrayFloat, axis: int) -> NDArrayF64:
    """np.nanmedian without the warning for all-NaN slices (a window with no valid pixel is expected)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.asarray(np.nanmedian(values, axis=axis), dtype=np.float64)


def surface_depth(windows: NDArrayF32, p: LiftParams = LiftParams()) -> NDArrayF64:
    """Robust z-depth of the body surface at each keypoint.

    Args:
        windows: (F, 17, P) depth windows, metres (0 invalid).
        p: settings.

    Returns:
        (F, 17) z-depth, metres; NaN where no pixel of the window lies on the person.
    """
    valid = (windows > 0) & (windows <= p.max_depth_m)
    rough = _nanmedian(np.where(valid, windows, np.nan), axis=-1)
    ref = _nanmedian(rough[:, list(_TORSO)], axis=1)
    ref = np.where(np.isfinite(ref), ref, _nanmedian(rough, axis=1))
    band = valid & (np.abs(windows - ref[:, None, None]) <= p.band_m)
    return _nanmedian(np.where(band, windows, np.nan), axis=-1)


def self_occluded(uv: NDArrayFloat, z_m: NDArrayFloat, conf: NDArrayFloat, focal_px: float) -> NDArrayBool:
    """Keypoints whose measured depth is that of another body segment lying over them in the image.

    A keypoint is taken as hidden by a segment (limb, torso side, pelvis, shoulders) when it lies within the
    segment's image width, its depth matches the segment's there, and it is less confident than both of the
    segment's ends; its depth then belongs to the occluder and is dropped.

    Args:
        uv: (F, 17, 2) keypoints, pixels.
        z_m: (F, 17) surface depths, metres (NaN unknown).
        conf: (F, 17) confidences.
        focal_px: focal length, pixels (segment widths in the image).

    Returns:
        (F, 17) True where the keypoint is hidden by another segment of the body.
    """
    out = np.zeros(z_m.shape, dtype=bool)
    for (a, b), radius in OCCLUDERS:
        seg = uv[:, b] - uv[:, a]  # (F, 2)
        rel = uv - uv[:, a, None]  # (F, 17, 2)
        frac = np.clip((rel * seg[:, None]).sum(-1) / np.maximum((seg * seg).sum(-1), 1e-9)[:, None], 0.0, 1.0)
        gap = np.linalg.norm(rel - frac[..., None] * seg[:, None], axis=-1)
        z_seg = z_m[:, a, None] + frac * (z_m[:, b] - z_m[:, a])[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            hit = (gap < radius * focal_px / z_seg) & (np.abs(z_m - z_seg) < 0.15)
        hit &= conf < np.minimum(conf[:, a], conf[:, b])[:, None]
        hit[:, [a, b]] = False
        out |= hit
    return out


def lift_keypoints(uv: NDArrayFloat, z_surface_m: NDArrayFloat, camera: PinholeCamera) -> tuple[NDArrayF64, NDArrayF64]:
    """3D joints in the optical frame from keypoints and the surface depth there.

    Args:
        uv: (F, 17, 2) keypoints, pixels.
        z_surface_m: (F, 17) surface z-depth, metres (NaN unknown).
        camera: the camera model the keypoints are in (distortion included).

    Returns:
        (F, 17, 3) joint centres in the optical frame, metres (NaN where the depth is unknown), and
        (F, 17, 3) unit viewing rays through the keypoints.
    """
    rays = camera.unproject(np.asarray(uv, dtype=np.float64))
    unit = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    z = np.asarray(z_surface_m, dtype=np.float64)[..., None]
    return rays * z + unit * JOINT_SURFACE_DEPTH_M[None, :, None], unit


def bone_lengths_of(
    joints: NDArrayF64, conf: NDArrayFloat, *, min_conf: float = 0.75, min_samples: int = 10
) -> NDArrayF64:
    """The person's length of each bone of `BONES`: the median over frames where both ends are confident.

    Args:
        joints: (F, 17, 3) lifted joints, metres.
        conf: (F, 17) keypoint confidences.
        min_conf: both ends at least this confident.
        min_samples: fewer frames than this leave the bone's length NaN (not used).

    Returns:
        (B,) lengths, metres.
    """
    out = np.full(len(BONES), np.nan)
    for k, (a, b) in enumerate(BONES):
        d = np.linalg.norm(joints[:, a] - joints[:, b], axis=-1)
        good = (conf[:, a] >= min_conf) & (conf[:, b] >= min_conf) & np.isfinite(d)
        if good.sum() >= min_samples:
            out[k] = float(np.median(d[good]))
    return out


def running_median(values: NDArrayF64, frames: int) -> NDArrayF64:
    """Median over a centred window of consecutive frames, ignoring NaN (NaN where the window has none).

    Args:
        values: (F, ...) samples on consecutive frames.
        frames: window length (odd).

    Returns:
        (F, ...) running medians.
    """
    if values.shape[0] == 0:
        return values.astype(np.float64, copy=True)
    half = frames // 2
    padded = np.pad(values, [(half, half)] + [(0, 0)] * (values.ndim - 1), constant_values=np.nan)
    windows = np.lib.stride_tricks.sliding_window_view(padded, frames, axis=0)
    return _nanmedian(windows, axis=-1)


def refine_with_bones(
    joints: NDArrayF64,
    rays: NDArrayF64,
    conf: NDArrayFloat,
    lengths: NDArrayF64,
    p: "LiftParams",
    min_depth_m: NDArrayF64 | None = None,
) -> tuple[NDArrayF64, NDArrayBool]:
    """Re-place joints whose depth disagrees with the person's bone lengths (occluded, or without depth).

    Bones are visited from the pelvis outward. Where a bone's lifted length is off by more than
    `bone_tolerance` (or one end has no depth), the end to move is the one not already moved, else the less
    confident. It goes to one of the two points of its own viewing ray at the bone's length from the other
    end: one not in front of the depth measured there or of `min_depth_m` (what the camera sees at a hidden
    joint lies in front of it), and of those the one nearer the joint's running median over the neighbouring
    frames (from confident keypoints), else the one nearer the measured depth, else the farther.

    Args:
        joints: (F, 17, 3) lifted joints in the optical frame on consecutive frames, metres (NaN: no depth).
        rays: (F, 17, 3) unit viewing rays of the keypoints.
        conf: (F, 17) keypoint confidences (below `p.min_conf`: no keypoint, never moved).
        lengths: (B,) bone lengths of `BONES` (NaN: bone not used).
        p: settings.
        min_depth_m: (F, 17) z-depth a joint cannot be in front of (the surface hiding it), NaN for none.

    Returns:
        The joints and (F, 17) True where a joint was moved.
    """
    out = joints.copy()
    moved = np.zeros(conf.shape, dtype=bool)
    have = conf >= p.min_conf
    rows = np.arange(out.shape[0])
    reference = running_median(np.where((conf >= 0.75)[..., None], joints, np.nan), p.median_frames)
    for (a, b), length in zip(BONES, lengths, strict=True):
        if not np.isfinite(length):
            continue
        d = np.linalg.norm(out[:, a] - out[:, b], axis=-1)
        off = ~(np.abs(d - length) <= p.bone_tolerance * length)
        move_b = moved[:, a] | (~moved[:, b] & (conf[:, b] <= conf[:, a]))
        anchor, mover = np.where(move_b, a, b), np.where(move_b, b, a)
        anchor_pt = out[rows, anchor]
        todo = off & have[:, a] & have[:, b] & np.isfinite(anchor_pt).all(axis=1) & ~moved[rows, mover]
        if not todo.any():
            continue
        u, q = rays[rows, mover][todo], anchor_pt[todo]
        along = (u * q).sum(axis=1)
        root = np.sqrt(np.maximum(along**2 - (q * q).sum(axis=1) + length**2, 0.0))
        cand = np.stack([along - root, along + root], axis=1)  # near, far ray parameters
        measured = np.linalg.norm(out[rows, mover][todo], axis=1)
        if min_depth_m is not None:  # a z-depth bound is a bound on the ray parameter s = z / u_z
            bound = min_depth_m[rows, mover][todo] / u[:, 2]
            measured = np.where(np.isfinite(measured), measured, bound)
        ref = reference[rows, mover][todo]
        ref_s = (u * ref).sum(axis=1)  # the reference's place along the ray
        behind = ~(cand < measured[:, None] - 0.05)  # NaN measured: both allowed
        score = np.where(
            np.isfinite(ref_s)[:, None],
            np.abs(cand - ref_s[:, None]),
            np.where(np.isfinite(measured)[:, None], np.abs(cand - measured[:, None]), -cand),
        )
        score = np.where(behind, score, np.inf)
        pick = np.where(np.isfinite(score).any(axis=1), np.argmin(score, axis=1), 1)
        s = cand[np.arange(cand.shape[0]), pick]
        out[rows[todo], mover[todo]] = u * s[:, None]
        moved[rows[todo], mover[todo]] = True
    return out, moved


def with_root(joints17: NDArrayFloat) -> NDArrayF64:
    """(F, 17, 3) COCO joints -> (F, 18, 3) with the hip centre (NaN unless both hips are known)."""
    j = np.asarray(joints17, dtype=np.float64)
    return np.concatenate([j, hip_center(j)[:, None, :]], axis=1)


def reject_jumps(joints: NDArrayF64, p: LiftParams = LiftParams()) -> tuple[NDArrayF64, NDArrayBool]:
    """Drop joints (and frames) that jump away from their running median over consecutive frames.

    Args:
        joints: (F, 18, 3) joints in `map`, metres, on consecutive frames of one track; NaN missing.
        p: thresholds and window.

    Returns:
        The joints with outliers set to NaN, and (F,) True where the whole frame was dropped (root jump).
    """
    med = running_median(joints, p.median_frames)
    dist = np.linalg.norm(joints - med, axis=-1)
    out = joints.copy()
    out[dist > p.jump_m] = np.nan
    frame_out = dist[:, ROOT] > p.root_jump_m
    out[frame_out] = np.nan
    return out, frame_out


def fill_gaps(
    t: NDArrayF64, joints: NDArrayF64, conf: NDArrayF32, period_s: float, max_gap_s: float
) -> tuple[NDArrayF64, NDArrayF64, NDArrayF32, NDArrayBool]:
    """Interpolate short gaps of a track on its frame grid.

    Frames are missing where `t` steps by more than 1.5 periods. Gaps up to `max_gap_s` get frames every
    period, joints linear between the two frames around the gap (joints known at both ends), confidence the
    smaller of the two; longer gaps are left out.

    Args:
        t: (F,) frame times, seconds, increasing.
        joints: (F, 18, 3) joints, NaN missing.
        conf: (F, 18) confidences.
        period_s: the track's frame period.
        max_gap_s: longest gap filled.

    Returns:
        Times, joints, confidences and the (N,) flags of filled frames.
    """
    steps = np.diff(t)
    n_new = np.where(
        (steps > 1.5 * period_s) & (steps <= max_gap_s + 0.5 * period_s),
        np.rint(steps / period_s).astype(np.int64) - 1,
        0,
    )
    if not n_new.any():
        return t, joints, conf, np.zeros(t.size, dtype=bool)
    gap = np.repeat(np.arange(steps.size), n_new)
    k = np.concatenate([np.arange(1, m + 1) for m in n_new if m])
    w = k / (n_new[gap] + 1)
    new_t = t[gap] + w * steps[gap]
    a, b = joints[gap], joints[gap + 1]
    new_j = a + w[:, None, None] * (b - a)
    new_c = np.minimum(conf[gap], conf[gap + 1])
    new_c = np.where(np.isfinite(new_j).all(axis=-1), new_c, 0.0).astype(np.float32)
    order = np.argsort(np.concatenate([t, new_t]), kind="stable")
    flags = np.concatenate([np.zeros(t.size, dtype=bool), np.ones(new_t.size, dtype=bool)])
    return (
        np.concatenate([t, new_t])[order],
        np.concatenate([joints, new_j])[order],
        np.concatenate([conf, new_c])[order],
        flags[order],
    )


@dataclass(frozen=True)
class LiftedPerson:
    """The joints of a track of keypoint frames, before any cleaning in time.

    Attributes:
        joints_map: (F, 18, 3) joint centres in `map`, metres, the hip centre appended; NaN where unknown.
        hidden: (F, 17) keypoints hidden by another body segment (their depth was dropped).
        moved: (F, 17) joints re-placed along their ray by a bone length.
        no_depth_share: share of confident keypoints of observed frames whose window held no depth on the person.
    """

    joints_map: NDArrayF64
    hidden: NDArrayBool
    moved: NDArrayBool
    no_depth_share: float


def lift_person(
    uv: NDArrayFloat,
    conf: NDArrayF32,
    windows: NDArrayF32,
    observed: NDArrayBool,
    camera_index: NDArrayInt,
    cameras: Sequence[PinholeCamera],
    T_map_optical: NDArrayF64,
    p: LiftParams = LiftParams(),
) -> LiftedPerson:
    """Lift one person's keypoint frames to 3D joints in `map` (see the module docstring).

    Depth per keypoint from its window (`surface_depth`), keypoints hidden by the body dropped
    (`self_occluded`), rays through each frame's camera model times depth plus the joint's surface depth
    (`lift_keypoints`), joints that disagree with the person's bone lengths re-placed (`refine_with_bones`),
    then each frame's camera pose takes the joints into `map` and the hip centre is added.

    Args:
        uv: (F, 17, 2) keypoints, pixels, on consecutive frames of one person.
        conf: (F, 17) keypoint confidences (below `p.min_conf`: no keypoint).
        windows: (F, 17, P) depth around each keypoint, metres, 0 invalid (`depth_windows`); any values where
            the frame is not observed.
        observed: (F,) frames that have depth.
        camera_index: (F,) index into `cameras` of each frame's camera model.
        cameras: the camera models (intrinsics and distortion).
        T_map_optical: (F, 4, 4) each frame's camera pose: optical frame -> `map`, metres.
        p: settings.

    Returns:
        The joints in `map` and what the lift did to them.
    """
    uv = np.asarray(uv, dtype=np.float64)
    z = surface_depth(windows, p)
    confident = (conf >= p.min_conf) & observed[:, None]
    no_depth = float((confident & ~np.isfinite(z)).sum() / max(int(confident.sum()), 1))
    z[~confident] = np.nan
    joints_cam, rays = np.full((*z.shape, 3), np.nan), np.full((*z.shape, 3), np.nan)
    hidden = np.zeros(z.shape, dtype=bool)
    for c, cam in enumerate(cameras):
        sel = camera_index == c
        hidden[sel] = self_occluded(uv[sel], z[sel], conf[sel], 0.5 * (cam.fx + cam.fy))
    occluder_m = np.where(hidden, z, np.nan)  # a hidden joint lies behind what covers it
    z[hidden] = np.nan
    for c, cam in enumerate(cameras):
        sel = camera_index == c
        joints_cam[sel], rays[sel] = lift_keypoints(uv[sel], z[sel], cam)
    lengths = bone_lengths_of(joints_cam, conf)
    have = np.where(observed[:, None], conf, 0.0)
    joints_cam, moved = refine_with_bones(joints_cam, rays, have, lengths, p, occluder_m)
    joints_map = np.einsum("nij,nkj->nki", T_map_optical[:, :3, :3], joints_cam) + T_map_optical[:, None, :3, 3]
    return LiftedPerson(with_root(joints_map), hidden, moved, no_depth)
