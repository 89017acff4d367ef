"""The rear camera's view of the person: projection from the robot's pose, and walls occluding.

The camera is the rig's rear camera (intrinsics, distortion and mount on `base_link`); the base stands on the
floor (z = 0 in `map`). Walls are the occupied cells of the sequence's 2D map, taken as full height: a point is
occluded when the straight line from the optical centre to it, in the floor plane, crosses an occupied cell
(unknown cells do not occlude).
"""

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Final

import numpy as np

from realim.format.camera import MountedCamera
from realim.format.maps import OccupancyGrid
from realim.geometry import planar_pose
from realim.typing import NDArrayBool, NDArrayF64, NDArrayFloat

__all__ = ["ViewModel"]

# The plumb-bob polynomial folds points far outside the field of view back into the image; a point counts as
# imaged only if its distortion-free projection also lies within this share of the image beyond each edge.
_FOLD_MARGIN: Final = 0.25
_STOP_SHORT_M: Final = 0.1  # the sight line ends this far before the point: a hand touching a wall stays seen
_SAMPLES_PER_BLOCK: Final = 1 << 20  # sight-line samples looked up at once (memory)
_COARSE_M: Final = 0.1  # cell of the planner's pooled map


@dataclass(frozen=True)
class ViewModel:
    """The rear camera of a robot in a mapped building.

    Attributes:
        camera: the rear camera: intrinsics and `T_base_optical`.
        grid: the building's occupancy map (walls occlude).
    """

    camera: MountedCamera
    grid: OccupancyGrid

    def T_map_optical(self, poses: NDArrayFloat) -> NDArrayF64:
        """(N, 4, 4) optical frame -> `map` for (N, 3) robot poses (x, y, yaw) on the floor."""
        p = np.asarray(poses, dtype=np.float64)
        return planar_pose(p[:, 0], p[:, 1], p[:, 2]) @ self.camera.T_base_optical

    def to_optical(self, poses: NDArrayFloat, points_map: NDArrayFloat) -> NDArrayF64:
        """Points of each frame in that frame's optical frame.

        Args:
            poses: (N, 3) robot poses (x, y, yaw) in `map`, metres and radians.
            points_map: (N, K, 3) points in `map`, metres.

        Returns:
            (N, K, 3) points in the optical frame (z forward, x right, y down), metres.
        """
        T = self.T_map_optical(poses)
        rel = np.asarray(points_map, dtype=np.float64) - T[:, None, :3, 3]
        return np.einsum("nji,nkj->nki", T[:, :3, :3], rel)

    def project(self, poses: NDArrayFloat, points_map: NDArrayFloat) -> tuple[NDArrayF64, NDArrayBool]:
        """Pixels of points, and whether each is imaged (in front and inside the image).

        Args:
            poses: (N, 3) robot poses in `map`.
            points_map: (N, K, 3) points in `map`, metres; NaN points are never imaged.

        Returns:
            (N, K, 2) pixel coordinates (u, v) with distortion, and (N, K) True where imaged.
        """
        cam = self.to_optical(poses, points_map)
        uv, inside = self.camera.camera.project(cam)
        return uv, inside & self._unfolded(cam)

    def _unfolded(self, cam: NDArrayF64) -> NDArrayBool:
        c = self.camera.camera
        with np.errstate(divide="ignore", invalid="ignore"):
            u = c.fx * cam[..., 0] / cam[..., 2] + c.cx
            v = c.fy * cam[..., 1] / cam[..., 2] + c.cy
        mu, mv = _FOLD_MARGIN * c.width, _FOLD_MARGIN * c.height
        return np.asarray((u > -mu) & (u < c.width + mu) & (v > -mv) & (v < c.height + mv))

    def line_of_sight(self, poses: NDArrayFloat, points_map: NDArrayFloat) -> NDArrayBool:
        """(N, K) True where no occupied cell lies between the optical centre and the point (floor plane).

        Args:
            poses: (N, 3) robot poses in `map`.
            points_map: (N, K, 3) points in `map`, metres; NaN points count as occluded.
        """
        centre = self.T_map_optical(poses)[:, None, :2, 3]
        pts = np.asarray(points_map, dtype=np.float64)[..., :2]
        starts = np.broadcast_to(centre, pts.shape).reshape(-1, 2)
        return self.clear_between(starts, pts.reshape(-1, 2)).reshape(pts.shape[:2])

    def clear_between(self, from_xy_m: NDArrayFloat, to_xy_m: NDArrayFloat, *, coarse: bool = False) -> NDArrayBool:
        """(M,) True where no occupied cell lies on the segment from each point to its partner.

        Exact (`coarse=False`): the segment is sampled every half map cell, so a wall one cell thick is never
        stepped over. Coarse (the planner's, five times fewer samples): the map is max-pooled to cells of
        `_COARSE_M` (a coarse cell is occupied where any of its cells is) and sampled every coarse cell; walls
        grow by up to a coarse cell, and a line may slip through a diagonal wall's corner. Either way the segment
        ends `_STOP_SHORT_M` before its far end (a hand touching a wall stays seen).

        Args:
            from_xy_m: (M, 2) start points in `map`, metres (the camera).
            to_xy_m: (M, 2) end points in `map`, metres (the person); NaN ends count as blocked.
            coarse: use the pooled map.
        """
        a, b = np.asarray(from_xy_m, dtype=np.float64), np.asarray(to_xy_m, dtype=np.float64)
        finite = np.asarray(np.isfinite(a).all(-1) & np.isfinite(b).all(-1))
        a, b = np.where(finite[:, None], a, 0.0), np.where(finite[:, None], b, 0.0)
        flat, shape, cell = self._pooled if coarse else (self._occupied_flat, self.grid.shape, self.grid.resolution_m)
        step = cell if coarse else 0.5 * cell
        d = b - a
        length = np.linalg.norm(d, axis=-1)
        reach = np.maximum(length - _STOP_SHORT_M, 0.0)
        unit = d / np.maximum(length, 1e-9)[:, None]
        n = max(1, math.ceil(float(reach.max(initial=0.0)) / step) + 1)
        out = np.zeros(a.shape[0], dtype=bool)
        chunk = max(1, _SAMPLES_PER_BLOCK // n)
        s = np.linspace(0.0, 1.0, n)  # fractions of each line's own reach
        x0, y0 = self.grid.origin_xy_m
        for lo in range(0, a.shape[0], chunk):
            sl = slice(lo, lo + chunk)
            along = reach[sl, None] * s
            col = np.floor((a[sl, 0, None] + unit[sl, 0, None] * along - x0) / cell).astype(np.int64)
            row = np.floor((a[sl, 1, None] + unit[sl, 1, None] * along - y0) / cell).astype(np.int64)
            ok = (row >= 0) & (row < shape[0]) & (col >= 0) & (col < shape[1])
            hit = flat[np.where(ok, row * shape[1] + col, 0)] & ok
            out[sl] = ~hit.any(-1)
        return out & finite

    @cached_property
    def _occupied_flat(self) -> NDArrayBool:
        return np.asarray(self.grid.occupied.ravel())

    @cached_property
    def _pooled(self) -> tuple[NDArrayBool, tuple[int, int], float]:
        """The occupancy max-pooled to about `_COARSE_M` cells: (flat cells, (rows, cols), cell edge in metres)."""
        f = max(1, round(_COARSE_M / self.grid.resolution_m))
        occ = self.grid.occupied
        h, w = -(-occ.shape[0] // f) * f, -(-occ.shape[1] // f) * f
        padded = np.zeros((h, w), dtype=bool)
        padded[: occ.shape[0], : occ.shape[1]] = occ
        pooled = padded.reshape(h // f, f, w // f, f).any(axis=(1, 3))
        return pooled.ravel(), (h // f, w // f), f * self.grid.resolution_m

    def visible(self, poses: NDArrayFloat, points_map: NDArrayFloat) -> NDArrayBool:
        """(N, K) True where a point is imaged and not occluded."""
        _, imaged = self.project(poses, points_map)
        return imaged & self.line_of_sight(poses, points_map)

    @cached_property
    def mount_xy_m(self) -> NDArrayF64:
        """(2,) the optical centre on the floor plane of `base_link`, metres."""
        return np.asarray(self.camera.T_base_optical[:2, 3], dtype=np.float64)

    @cached_property
    def axis_yaw_rad(self) -> float:
        """Direction of the optical axis in the floor plane, relative to the base's heading (pi: backward)."""
        z = self.camera.T_base_optical[:3, 2]
        return math.atan2(float(z[1]), float(z[0]))

    @cached_property
    def half_fov_rad(self) -> float:
        """Half the field of view across the floor plane at the camera's height (the narrower side)."""
        c = self.camera.T_base_optical[:3, 3]
        angles = np.linspace(0.0, 0.5 * math.pi, 901)
        both = np.concatenate([angles, -angles])
        yaw = self.axis_yaw_rad + both
        pts = np.stack([c[0] + np.cos(yaw), c[1] + np.sin(yaw), np.full(yaw.shape, c[2])], axis=-1)
        _, seen = self.project(np.zeros((1, 3)), pts[None])
        reach = [angles[max(int(np.argmin(side)) - 1, 0)] if not side.all() else angles[-1]
                 for side in (seen[0, : angles.size], seen[0, angles.size :])]  # fmt: skip
        return float(min(reach))

    def fit_distance_m(self, height_m: float) -> float:
        """The least distance along the axis at which an upright person of `height_m` is imaged head to foot.

        Searched every centimetre up to 10 m; 10 m if they never fit.
        """
        c = self.camera.T_base_optical[:3, 3]
        ux, uy = math.cos(self.axis_yaw_rad), math.sin(self.axis_yaw_rad)
        d = np.arange(0.3, 10.0, 0.01)
        x, y = c[0] + d * ux, c[1] + d * uy
        feet = np.stack([x, y, np.full(d.shape, 0.02)], axis=-1)
        head = np.stack([x, y, np.full(d.shape, height_m)], axis=-1)
        _, seen = self.project(np.zeros((1, 3)), np.concatenate([feet, head])[None])
        fits = seen[0, : d.size] & seen[0, d.size :]
        return float(d[np.argmax(fits)]) if fits.any() else 10.0
