"""The cameras a converted sequence records: the rear as camera_info and /tf_static give it, the front as rtabmap's."""

from collections.abc import Sequence

from realim.format.camera import MountedCamera, PinholeCamera
from realim.format.keyframes import Camera
from realim.raw.rtabmap.codecs import Calibration
from realim.typing import NDArrayF64

__all__ = ["mounted_from_calibration", "recorded_cameras"]


def mounted_from_calibration(cal: Calibration) -> MountedCamera | None:
    """A keyframe's rtabmap camera model as the sequence records it (plumb-bob or no distortion only; else None)."""
    if cal.width <= 0 or cal.D.size not in {0, 5}:
        return None
    K = cal.K
    k1, k2, p1, p2, k3 = (float(v) for v in cal.D) if cal.D.size else (0.0,) * 5
    camera = PinholeCamera(
        width=cal.width,
        height=cal.height,
        fx=float(K[0, 0]),
        fy=float(K[1, 1]),
        cx=float(K[0, 2]),
        cy=float(K[1, 2]),
        distortion=(k1, k2, p1, p2, k3),
    )
    return MountedCamera(camera=camera, T_base_optical=cal.T_base_optical)


def recorded_cameras(
    front: MountedCamera | None, rear_models: Sequence[PinholeCamera], T_base_rear: NDArrayF64
) -> dict[str, MountedCamera]:
    """The cameras by role (`Camera` values, as `SequenceMeta.cameras` keys them), where known.

    Args:
        front: the front camera from rtabmap's calibration, or None.
        rear_models: the rear camera models seen on camera_info (the last is recorded), possibly none.
        T_base_rear: (4, 4) the rear optical frame -> `base_link` from /tf_static, metres.
    """
    cameras = {Camera.FRONT.value: front} if front is not None else {}
    if rear_models:
        cameras[Camera.REAR.value] = MountedCamera(camera=rear_models[-1], T_base_optical=T_base_rear)
    return cameras
