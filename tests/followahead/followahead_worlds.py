"""Hand-made follow-ahead worlds: floors drawn from rectangles and a person walking a given path."""

import math

import numpy as np

from realim.benchmark.windows import ResampledTrack
from realim.format.maps import FREE, OCCUPIED, OccupancyGrid
from realim.format.skeleton import NUM_JOINTS, Joint
from realim.typing import NDArrayF64

# A standing person in their own frame (x forward, y left, z up), metres: COCO-17 joints, then the hip centre.
_BODY = {
    Joint.NOSE: (0.10, 0.0, 1.62), Joint.LEFT_EYE: (0.08, 0.03, 1.65), Joint.RIGHT_EYE: (0.08, -0.03, 1.65),
    Joint.LEFT_EAR: (0.0, 0.08, 1.62), Joint.RIGHT_EAR: (0.0, -0.08, 1.62),
    Joint.LEFT_SHOULDER: (0.0, 0.19, 1.42), Joint.RIGHT_SHOULDER: (0.0, -0.19, 1.42),
    Joint.LEFT_ELBOW: (0.0, 0.22, 1.12), Joint.RIGHT_ELBOW: (0.0, -0.22, 1.12),
    Joint.LEFT_WRIST: (0.05, 0.22, 0.85), Joint.RIGHT_WRIST: (0.05, -0.22, 0.85),
    Joint.LEFT_HIP: (0.0, 0.11, 0.92), Joint.RIGHT_HIP: (0.0, -0.11, 0.92),
    Joint.LEFT_KNEE: (0.02, 0.11, 0.50), Joint.RIGHT_KNEE: (0.02, -0.11, 0.50),
    Joint.LEFT_ANKLE: (0.0, 0.11, 0.08), Joint.RIGHT_ANKLE: (0.0, -0.11, 0.08),
    Joint.HIP_CENTER: (0.0, 0.0, 0.92),
}  # fmt: skip
BODY = np.array([_BODY[Joint(j)] for j in range(NUM_JOINTS)])


def floor(size_m: tuple[float, float], free_boxes: list[tuple[float, float, float, float]]) -> OccupancyGrid:
    """A 5 cm map, all wall except the given free (x0, y0, x1, y1) rectangles, origin at (0, 0)."""
    res = 0.05
    h, w = round(size_m[1] / res), round(size_m[0] / res)
    data = np.full((h, w), OCCUPIED, dtype=np.int8)
    yc, xc = (np.arange(h) + 0.5) * res, (np.arange(w) + 0.5) * res
    for x0, y0, x1, y1 in free_boxes:
        data[np.ix_((yc > y0) & (yc < y1), (xc > x0) & (xc < x1))] = FREE
    return OccupancyGrid(data=data, resolution_m=res, origin_xy_m=(0.0, 0.0))


def skeleton(root_xy_m: NDArrayF64, yaw_rad: NDArrayF64) -> NDArrayF64:
    """(N, 18, 3) the standing body at each (N, 2) root, facing (N,) yaw, metres in `map`."""
    c, s = np.cos(yaw_rad)[:, None], np.sin(yaw_rad)[:, None]
    x = root_xy_m[:, None, 0] + c * BODY[:, 0] - s * BODY[:, 1]
    y = root_xy_m[:, None, 1] + s * BODY[:, 0] + c * BODY[:, 1]
    return np.stack([x, y, np.broadcast_to(BODY[:, 2], x.shape)], axis=-1)


def walk(waypoints: list[tuple[float, float]], speed_mps: float, rate_hz: float) -> ResampledTrack:
    """A person walking a polyline at constant speed on a protocol grid, facing where they go."""
    pts = np.asarray(waypoints, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(0.0, along[-1], speed_mps / rate_hz)
    xy = np.stack([np.interp(s, along, pts[:, 0]), np.interp(s, along, pts[:, 1])], axis=-1)
    i = np.clip(np.searchsorted(along, s, side="right") - 1, 0, len(seg) - 1)
    d = pts[i + 1] - pts[i]
    yaw = np.arctan2(d[:, 1], d[:, 0])
    n = s.size
    return ResampledTrack(
        t=np.arange(n) / rate_hz,
        joints_map=skeleton(xy, yaw).astype(np.float32),
        valid=np.ones(n, dtype=bool),
        interpolated=np.zeros(n, dtype=bool),
        support_s=np.stack([np.arange(n) / rate_hz] * 2, axis=-1),
    )


def pose_facing(camera_yaw_rad: float, x: float, y: float, look_at: tuple[float, float]) -> NDArrayF64:
    """(3,) a robot pose at (x, y) whose camera (at `camera_yaw_rad` off the heading) looks at a point."""
    yaw = math.atan2(look_at[1] - y, look_at[0] - x) - camera_yaw_rad
    return np.array([x, y, math.atan2(math.sin(yaw), math.cos(yaw))])
