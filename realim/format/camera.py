"""Camera models: pinhole with OpenCV plumb-bob distortion, in the optical frame (z forward, x right, y down)."""

from dataclasses import dataclass
from typing import Any

import numpy as np

from realim.typing import NDArrayBool, NDArrayF64, NDArrayFloat

__all__ = ["MountedCamera", "PinholeCamera"]


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera with optional plumb-bob distortion (k1, k2, p1, p2, k3), as ROS CameraInfo gives it.

    Pixel (u, v) = (0, 0) is the centre of the top-left pixel, as in OpenCV and ROS.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def K(self) -> NDArrayF64:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_rad: float) -> "PinholeCamera":
        """Square-pixel, centred, distortion-free camera with the given horizontal field of view."""
        f = 0.5 * width / np.tan(0.5 * hfov_rad)
        return cls(width=width, height=height, fx=f, fy=f, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0)

    def project(self, points_cam: NDArrayFloat) -> tuple[NDArrayF64, NDArrayBool]:
        """Project optical-frame points to pixels.

        Args:
            points_cam: (..., 3) points in the optical frame, metres.

        Returns:
            (..., 2) pixel coordinates (u, v), and (...,) True where the point is in front of the camera and
            inside the image.
        """
        p = np.asarray(points_cam, dtype=np.float64)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = p[..., 0] / z, p[..., 1] / z
        k1, k2, p1, p2, k3 = self.distortion
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        uv = np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)
        u, v = uv[..., 0], uv[..., 1]
        visible = (z > 1e-6) & (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)
        return uv, np.asarray(visible & np.isfinite(u) & np.isfinite(v))

    def unproject(self, uv: NDArrayFloat) -> NDArrayF64:
        """Viewing rays of pixels: the inverse of `project` up to depth (distortion removed iteratively).

        Args:
            uv: (..., 2) pixel coordinates.

        Returns:
            (..., 3) optical-frame directions (x, y, 1): a point at z-depth z on pixel uv is z times its ray.
        """
        import cv2  # only callers that unproject pay for OpenCV

        uv = np.asarray(uv, dtype=np.float64)
        pts = uv.reshape(-1, 1, 2)
        if any(self.distortion):
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
            xy = cv2.undistortPoints(pts, self.K, np.array(self.distortion), criteria=criteria).reshape(-1, 2)
        else:
            xy = (pts.reshape(-1, 2) - [self.cx, self.cy]) / [self.fx, self.fy]
        return np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1).reshape(*uv.shape[:-1], 3)


@dataclass(frozen=True, eq=False)
class MountedCamera:
    """A camera of the robot as a sequence records it: its model and where it sits on `base_link`.

    Attributes:
        camera: the colour stream's intrinsics (the aligned depth shares them).
        T_base_optical: (4, 4) the optical frame (z forward, x right, y down) -> `base_link`, metres.
    """

    camera: PinholeCamera
    T_base_optical: NDArrayF64

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, MountedCamera)
            and self.camera == other.camera
            and np.array_equal(self.T_base_optical, other.T_base_optical)
        )

    __hash__ = None  # type: ignore[assignment]  # holds an array

    def to_json(self) -> dict[str, Any]:
        """Its `sequence.json` `cameras` entry."""
        c = self.camera
        return {
            "width": c.width,
            "height": c.height,
            "fx": c.fx,
            "fy": c.fy,
            "cx": c.cx,
            "cy": c.cy,
            "distortion": list(c.distortion),
            "T_base_optical": np.asarray(self.T_base_optical, dtype=np.float64).tolist(),
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> "MountedCamera":
        """The record of a `sequence.json` `cameras` entry (the schema has checked its fields)."""
        k1, k2, p1, p2, k3 = (float(v) for v in doc.get("distortion", (0.0,) * 5))
        camera = PinholeCamera(
            width=int(doc["width"]),
            height=int(doc["height"]),
            fx=float(doc["fx"]),
            fy=float(doc["fy"]),
            cx=float(doc["cx"]),
            cy=float(doc["cy"]),
            distortion=(k1, k2, p1, p2, k3),
        )
        return cls(camera=camera, T_base_optical=np.array(doc["T_base_optical"], dtype=np.float64))
