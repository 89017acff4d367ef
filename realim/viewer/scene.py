"""Geometry of the scene nodes, as plain numpy: skeleton segments, paths, the ground texture, poses, frustums.

Everything here is in `map` (metres) unless a name says otherwise; the viewer hangs every node under one root
node shifted by `-origin`, so the browser works with small coordinates while nodes keep map coordinates.
"""

import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from realim.format.camera import PinholeCamera
from realim.format.maps import OccupancyGrid
from realim.format.skeleton import DRAW_BONES, ROOT
from realim.palette import occupancy_shades
from realim.typing import NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayU8

__all__ = [
    "MAX_TEXTURE_PX",
    "GroundTexture",
    "bone_segments",
    "decimate_path",
    "fill_missing",
    "forecast_segments",
    "frustum_fov_aspect",
    "ground_texture",
    "polyline_segments",
    "pose_arrows",
    "scene_origin",
    "viewpoint",
    "wxyz_position",
]

MAX_TEXTURE_PX: Final = 4096  # WebGL guarantees less, but every desktop GPU and SwiftShader take 4096
_BONE_A: Final = np.array([a for a, _ in DRAW_BONES])
_BONE_B: Final = np.array([b for _, b in DRAW_BONES])


def scene_origin(points_map: NDArrayFloat, fallback_map: NDArrayFloat) -> NDArrayF64:
    """Where the scene is centred: the cloud's centroid on the floor plane (z kept at 0), rounded to 1 cm.

    Args:
        points_map: (P, 3) cloud points in `map`, metres.
        fallback_map: (N, 3) points used when the cloud is empty (e.g. the person's root track).

    Returns:
        (3,) origin in `map`, metres.
    """
    source = points_map if len(points_map) else fallback_map
    centre = np.asarray(source, dtype=np.float64).mean(axis=0) if len(source) else np.zeros(3)
    return np.array([round(float(centre[0]), 2), round(float(centre[1]), 2), 0.0])


def fill_missing(joints_map: NDArrayFloat) -> NDArrayF32:
    """Joints with missing (NaN) ones moved onto the root, so they draw as nothing instead of breaking a buffer.

    Args:
        joints_map: (..., 18, 3) joints in `map`, metres; the root (17) finite.

    Returns:
        (..., 18, 3) float32 joints, finite wherever the root is.
    """
    j = np.asarray(joints_map, dtype=np.float32)
    return np.where(np.isnan(j), j[..., ROOT : ROOT + 1, :], j)


def bone_segments(joints_map: NDArrayFloat) -> NDArrayF32:
    """The drawing skeleton's bones as line segments; bones with a missing end shrink to a point on the root.

    Args:
        joints_map: (..., 18, 3) joints in `map`, metres.

    Returns:
        (..., 19, 2, 3) float32 segment end points (skeleton.DRAW_BONES order).
    """
    j = fill_missing(joints_map)
    return np.stack([j[..., _BONE_A, :], j[..., _BONE_B, :]], axis=-2)


def polyline_segments(points: NDArrayFloat) -> NDArrayF32:
    """Consecutive points joined as segments, (N, 3) -> (N - 1, 2, 3) float32."""
    p = np.asarray(points, dtype=np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


def pose_arrows(poses: NDArrayFloat, *, length_m: float = 0.3, z_m: float = 0.05) -> NDArrayF32:
    """Planar poses drawn as arrows, as the paper's follow-ahead figure draws the robot: a shaft along the heading
    from the position and two barbs at its tip.

    Args:
        poses: (N, 3) (x, y, yaw) in `map`, metres and radians.
        length_m: shaft length.
        z_m: height above the floor.

    Returns:
        (3N, 2, 3) float32 segments, `map`: pose k's shaft, left barb, right barb at rows 3k, 3k + 1, 3k + 2.
    """
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    base = np.column_stack([p[:, 0], p[:, 1], np.full(len(p), z_m)])

    def ahead(yaw: NDArrayF64, dist: float, origin: NDArrayF64) -> NDArrayF64:
        return origin + dist * np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)])

    tip = ahead(p[:, 2], length_m, base)
    barbs = [ahead(p[:, 2] + math.pi + side * math.radians(30.0), 0.35 * length_m, tip) for side in (1.0, -1.0)]
    segments = np.stack([np.stack([base, tip], 1), np.stack([tip, barbs[0]], 1), np.stack([tip, barbs[1]], 1)], 1)
    return segments.reshape(-1, 2, 3).astype(np.float32)


def decimate_path(points: NDArrayFloat, step_m: float) -> NDArrayF32:
    """Keep the first point of every `step_m` of path length (and the last point), so long tracks stay light.

    Args:
        points: (N, 3) path in `map`, metres.
        step_m: spacing of the kept points along the path, metres.

    Returns:
        (M, 3) float32 kept points, M <= N.
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        return p.astype(np.float32)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    _, first = np.unique(np.floor(s / step_m), return_index=True)
    keep = np.union1d(first, [len(p) - 1])
    return p[keep].astype(np.float32)


def forecast_segments(
    start_map: NDArrayFloat, joints_map: NDArrayFloat, skeleton_frames: tuple[int, ...]
) -> NDArrayF32:
    """A forecast (or history) drawn as in the paper's figures: the root's path plus a few whole skeletons.

    Args:
        start_map: (3,) point the path starts from (the last observed root for futures), or NaN for none.
        joints_map: (T, 18, 3) joints in `map`, metres.
        skeleton_frames: frames of `joints_map` drawn as skeletons.

    Returns:
        (S, 2, 3) float32 segments: T - 1 (or T with a start) path segments, then 19 per skeleton.
    """
    j = np.asarray(joints_map, dtype=np.float32)
    start = np.asarray(start_map, dtype=np.float32)
    roots = j[:, ROOT] if np.isnan(start).any() else np.concatenate([start[None], j[:, ROOT]])
    bones = bone_segments(j[list(skeleton_frames)]).reshape(-1, 2, 3)
    return np.concatenate([polyline_segments(roots), bones])


@dataclass(frozen=True)
class GroundTexture:
    """The occupancy map as an image to lay on the floor.

    Attributes:
        image: (h, w, 3) uint8 RGB; pixel (r, c) shows the cells around grid row r * cells_per_px (row 0 =
            smallest y) and column c * cells_per_px; viser draws image row 0 at the node's -y edge.
        center_xy_m: centre of the covered rectangle in `map`, metres.
        size_xy_m: (width along x, height along y) of the covered rectangle, metres.
        cells_per_px: grid cells per texture pixel along each axis (1 unless the map exceeds MAX_TEXTURE_PX).
    """

    image: NDArrayU8
    center_xy_m: tuple[float, float]
    size_xy_m: tuple[float, float]
    cells_per_px: int


def ground_texture(grid: OccupancyGrid, *, max_px: int = MAX_TEXTURE_PX) -> GroundTexture:
    """Shade an occupancy grid into a ground image, block-reducing big maps (the most occupied cell wins).

    Args:
        grid: the global map.
        max_px: longest texture side, pixels.
    """
    h, w = grid.shape
    f = max(1, math.ceil(max(h, w) / max_px))
    data = grid.data
    if f > 1:  # pad with unknown (-1, the lowest value) so the block maximum ignores the padding
        padded = np.pad(data, ((0, -h % f), (0, -w % f)), constant_values=-1)
        data = padded.reshape(padded.shape[0] // f, f, padded.shape[1] // f, f).max(axis=(1, 3))
    shade = occupancy_shades(data)
    res = grid.resolution_m
    size = (data.shape[1] * f * res, data.shape[0] * f * res)
    x0, y0 = grid.origin_xy_m
    return GroundTexture(
        image=np.repeat(shade[..., None], 3, axis=-1),
        center_xy_m=(x0 + size[0] / 2.0, y0 + size[1] / 2.0),
        size_xy_m=size,
        cells_per_px=f,
    )


def wxyz_position(T: NDArrayFloat) -> tuple[NDArrayF64, NDArrayF64]:
    """Rigid transforms as viser node poses.

    Args:
        T: (..., 4, 4) transforms (child -> parent).

    Returns:
        (..., 4) unit quaternions (w, x, y, z) and (..., 3) translations, metres.
    """
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=np.float64)
    flat = T.reshape(-1, 4, 4)
    wxyz = np.asarray(Rotation.from_matrix(flat[:, :3, :3]).as_quat(scalar_first=True), dtype=np.float64)
    return wxyz.reshape((*T.shape[:-2], 4)), np.array(T[..., :3, 3], dtype=np.float64)


def viewpoint(
    target: NDArrayFloat, toward: NDArrayFloat, *, distance_m: float = 4.0, height_m: float = 2.2
) -> NDArrayF64:
    """A camera position that looks at `target` from the side of `toward` (the robot, which leads the person,
    so the view is the robot camera's: rarely blocked), `distance_m` away on the floor and `height_m` above.

    Args:
        target: (3,) the point looked at, metres.
        toward: (3,) a point giving the direction to stand in (only x, y count), metres.

    Returns:
        (3,) camera position, metres; from the south-west when the two points coincide on the floor.
    """
    t = np.asarray(target, dtype=np.float64)
    d = np.asarray(toward, dtype=np.float64)[:2] - t[:2]
    norm = float(np.linalg.norm(d))
    unit = d / norm if norm > 0.1 else np.array([-math.sqrt(0.5), -math.sqrt(0.5)])
    return t + np.array([unit[0] * distance_m, unit[1] * distance_m, height_m])


def frustum_fov_aspect(camera: PinholeCamera) -> tuple[float, float]:
    """Vertical field of view (radians) and aspect (width / height) of a camera, as viser frustums take them."""
    return 2.0 * math.atan2(0.5 * camera.height, camera.fy), camera.width / camera.height
