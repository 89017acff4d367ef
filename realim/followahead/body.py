"""The person as the rear camera images them: a body model of capsules around the skeleton, and the paper's
per-frame view figures (Table III): Area, detection (for Tracking time) and Distance.

The body is 13 capsules (a segment and a radius) around the skeleton's bones: head, neck, torso, upper and lower
arms and legs, feet; radii are typical adult half-widths. A capsule is drawn where both its ends are in front of
the camera and the sight line to its middle is clear of walls; its image is the 2D capsule around the projected
segment with the radius scaled by the focal length over depth. Area is the share of image pixels inside any drawn
capsule, counted on a raster every `raster_px` pixels.
"""

from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.followahead.view import ViewModel
from realim.format.skeleton import NUM_JOINTS, ROOT, Joint
from realim.typing import NDArrayBool, NDArrayF64, NDArrayFloat, NDArrayInt

__all__ = ["CAPSULES", "BodyParams", "FrameFigures", "body_points", "view_figures"]

# Extra points after the 18 joints: neck (mid-shoulders), head centre, head top, the feet on the floor.
NECK: Final = NUM_JOINTS
HEAD: Final = NUM_JOINTS + 1
HEAD_TOP: Final = NUM_JOINTS + 2
LEFT_FOOT: Final = NUM_JOINTS + 3
RIGHT_FOOT: Final = NUM_JOINTS + 4
J = Joint
# (end a, end b, radius in metres) over the 18 joints and the extra points
CAPSULES: Final[tuple[tuple[int, int, float], ...]] = (
    (HEAD, HEAD_TOP, 0.10),
    (NECK, HEAD, 0.06),
    (NECK, ROOT, 0.15),
    (J.LEFT_SHOULDER, J.LEFT_ELBOW, 0.05),
    (J.RIGHT_SHOULDER, J.RIGHT_ELBOW, 0.05),
    (J.LEFT_ELBOW, J.LEFT_WRIST, 0.04),
    (J.RIGHT_ELBOW, J.RIGHT_WRIST, 0.04),
    (J.LEFT_HIP, J.LEFT_KNEE, 0.08),
    (J.RIGHT_HIP, J.RIGHT_KNEE, 0.08),
    (J.LEFT_KNEE, J.LEFT_ANKLE, 0.06),
    (J.RIGHT_KNEE, J.RIGHT_ANKLE, 0.06),
    (J.LEFT_ANKLE, LEFT_FOOT, 0.05),
    (J.RIGHT_ANKLE, RIGHT_FOOT, 0.05),
)
_A: Final = np.array([c[0] for c in CAPSULES])
_B: Final = np.array([c[1] for c in CAPSULES])
_RADIUS_M: Final = np.array([c[2] for c in CAPSULES])
_HEAD_TOP_M: Final = 0.1  # head top above the head centre (mean of nose, eyes, ears)
_MIN_DEPTH_M: Final = 0.05


@dataclass(frozen=True)
class BodyParams:
    """How the person is detected and measured in the image.

    Attributes:
        min_keypoints: detected when at least this many of the 17 COCO keypoints are imaged and not occluded
            (more than half, as a keypoint detector's person confidence asks).
        raster_px: step of the raster Area and the box are counted on, pixels.
    """

    min_keypoints: int = 9
    raster_px: int = 8


@dataclass(frozen=True)
class FrameFigures:
    """The view figures of each frame.

    Attributes:
        area: (N,) share of the image's pixels the visible body covers, 0..1.
        keypoints: (N,) COCO keypoints imaged and not occluded, 0..17.
        detected: (N,) True where the person counts as detected.
        distance: (N,) the body box's centre to the image centre over the image width; NaN where not detected.
    """

    area: NDArrayF64
    keypoints: NDArrayInt
    detected: NDArrayBool
    distance: NDArrayF64


def body_points(joints_map: NDArrayFloat) -> NDArrayF64:
    """The skeleton with the body model's extra points (neck, head centre, head top, feet on the floor).

    Args:
        joints_map: (N, 18, 3) joints in `map`, metres (NaN where missing).

    Returns:
        (N, 23, 3) points in `map`, metres.
    """
    j = np.asarray(joints_map, dtype=np.float64)
    neck = 0.5 * (j[:, J.LEFT_SHOULDER] + j[:, J.RIGHT_SHOULDER])
    face = j[:, : J.LEFT_SHOULDER]
    known = np.isfinite(face).all(-1, keepdims=True)
    count = known.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):  # frames with no face joint at all: NaN, as they should be
        head = np.where(known, face, 0.0).sum(1) / count
    top = head + np.array([0.0, 0.0, _HEAD_TOP_M])
    feet = j[:, [J.LEFT_ANKLE, J.RIGHT_ANKLE]].copy()
    feet[..., 2] = 0.02
    return np.concatenate([j, neck[:, None], head[:, None], top[:, None], feet], axis=1)


def view_figures(poses: NDArrayFloat, joints_map: NDArrayFloat, view: ViewModel, params: BodyParams) -> FrameFigures:
    """Area, detection and Distance of each frame (the paper's Table III figures, before averaging).

    Args:
        poses: (N, 3) robot poses (x, y, yaw) in `map`, metres and radians.
        joints_map: (N, 18, 3) the person's joints in `map`, metres.
        view: the rear camera in the building.
        params: detection rule and raster.
    """
    pts = body_points(joints_map)
    keypoints = view.visible(poses, pts[:, :ROOT]).sum(-1)
    cam = view.to_optical(poses, pts)
    uv, _ = view.camera.camera.project(cam)
    mid = 0.5 * (pts[:, _A] + pts[:, _B])
    depth = cam[..., 2]
    drawn = (depth[:, _A] > _MIN_DEPTH_M) & (depth[:, _B] > _MIN_DEPTH_M) & view.line_of_sight(poses, mid)
    drawn &= np.isfinite(uv[:, _A]).all(-1) & np.isfinite(uv[:, _B]).all(-1)
    c = view.camera.camera
    focal = 0.5 * (c.fx + c.fy)
    radius_px = focal * _RADIUS_M / np.where(drawn, 0.5 * (depth[:, _A] + depth[:, _B]), 1.0)
    n = pts.shape[0]
    area, distance = np.zeros(n), np.full(n, np.nan)
    detected = keypoints >= params.min_keypoints
    for i in np.flatnonzero(drawn.any(-1)):
        sel = drawn[i]
        covered, box = _raster(uv[i, _A[sel]], uv[i, _B[sel]], radius_px[i, sel], c.width, c.height, params.raster_px)
        area[i] = covered
        if detected[i] and box is not None:
            centre = 0.5 * (box[:2] + box[2:])
            distance[i] = np.hypot(*(centre - [(c.width - 1) / 2, (c.height - 1) / 2])) / c.width
    detected &= area > 0
    distance[~detected] = np.nan
    return FrameFigures(area=area, keypoints=keypoints, detected=detected, distance=distance)


def _raster(
    a: NDArrayF64, b: NDArrayF64, r: NDArrayF64, width: int, height: int, step: int
) -> tuple[float, NDArrayF64 | None]:
    """Share of a width x height image inside a union of 2D capsules, and the covered pixels' box.

    Args:
        a: (B, 2) segment starts, pixels.
        b: (B, 2) segment ends, pixels.
        r: (B,) radii, pixels.

    Returns:
        The covered share (0..1), and (4,) u_min, v_min, u_max, v_max of the covered raster points (None if none).
    """
    lo = np.maximum(np.minimum(a, b) - r[:, None], 0.0).min(0)
    hi = np.minimum(np.maximum(a, b) + r[:, None], [width, height]).max(0)
    if (hi <= lo).any():
        return 0.0, None
    # raster points at pixel steps from the image corner, so boxes of different frames share one lattice
    us = np.arange(np.floor(lo[0] / step), np.ceil(hi[0] / step)) * step + 0.5 * step - 0.5
    vs = np.arange(np.floor(lo[1] / step), np.ceil(hi[1] / step)) * step + 0.5 * step - 0.5
    us, vs = us[(us >= -0.5) & (us < width - 0.5)], vs[(vs >= -0.5) & (vs < height - 0.5)]
    pu, pv = (g.reshape(-1, 1) for g in np.meshgrid(us, vs, indexing="ij"))
    abu, abv = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    ru, rv = pu - a[:, 0], pv - a[:, 1]  # (P, B): raster point relative to each segment's start
    t = np.clip((ru * abu + rv * abv) / np.maximum(abu * abu + abv * abv, 1e-12), 0.0, 1.0)
    inside = ((ru - t * abu) ** 2 + (rv - t * abv) ** 2 <= r * r).any(-1)
    if not inside.any():
        return 0.0, None
    qu, qv = pu[inside, 0], pv[inside, 0]
    covered = inside.sum() * step * step / (width * height)
    return float(min(covered, 1.0)), np.array([qu.min(), qv.min(), qu.max(), qv.max()])
