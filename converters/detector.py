"""Person keypoint detectors for rear colour images, behind one small interface.

A recording normally carries the 2D keypoints on a topic (the robot ran YOLOv8-pose live). When it does not,
`realim convert --detector yolov8 --detector-weights yolov8n-pose.pt` runs a detector on the rear colour
images at the keypoint rate. YOLOv8-pose runs through ultralytics when that package is importable and the
weights file is local (nothing is downloaded); otherwise the conversion stops with one line saying so.
"""

from pathlib import Path
from typing import Final, Protocol

import numpy as np

from realim.errors import ConvertError
from realim.typing import NDArrayF32, NDArrayU8

__all__ = ["CONF_CUTOFF", "KeypointDetector", "YoloV8Pose", "load_detector"]

CONF_CUTOFF: Final = 0.5


class KeypointDetector(Protocol):
    """Anything that finds people's COCO-17 keypoints in an RGB image."""

    name: str

    def detect(self, rgb: NDArrayU8) -> tuple[NDArrayF32, NDArrayF32]:
        """People in one image.

        Args:
            rgb: (H, W, 3) uint8 RGB image.

        Returns:
            (P, 17, 3) float32 u, v (source pixels) and confidence per keypoint, (0, 0) where the confidence is
            below 0.5 as ultralytics writes them; and (P,) float32 person scores.
        """
        ...


class YoloV8Pose:
    """YOLOv8-pose through ultralytics, on CPU, from a local weights file."""

    name = "yolov8"

    def __init__(self, weights: Path) -> None:
        """Load the model.

        Raises:
            ConvertError: ultralytics is not importable, or the weights file is missing.
        """
        try:
            from ultralytics import YOLO  # optional: not a dependency of realim
        except ImportError as err:
            msg = (
                "the yolov8 detector needs the ultralytics package, which is not installed; install it, or "
                "convert a recording that carries a 2D keypoint topic"
            )
            raise ConvertError(msg) from err
        if not Path(weights).is_file():
            msg = f"{weights}: YOLOv8-pose weights file is missing; pass --detector-weights PATH to a local .pt"
            raise ConvertError(msg)
        self.model = YOLO(str(weights))

    def detect(self, rgb: NDArrayU8) -> tuple[NDArrayF32, NDArrayF32]:
        """People in one image (see `KeypointDetector.detect`)."""
        result = self.model(np.ascontiguousarray(rgb[..., ::-1]), verbose=False, device="cpu")[0]
        if result.keypoints is None or result.boxes is None or len(result.boxes) == 0:
            return np.zeros((0, 17, 3), np.float32), np.zeros(0, np.float32)
        xy = result.keypoints.xy.cpu().numpy().astype(np.float32)
        conf = result.keypoints.conf.cpu().numpy().astype(np.float32)
        return np.concatenate([xy, conf[..., None]], axis=-1), result.boxes.conf.cpu().numpy().astype(np.float32)


def load_detector(name: str, weights: Path | None) -> KeypointDetector:
    """A detector by name.

    Raises:
        ConvertError: unknown name, or the detector cannot load (see `YoloV8Pose`).
    """
    if name != YoloV8Pose.name:
        msg = f"unknown detector '{name}'; realim knows: {YoloV8Pose.name}"
        raise ConvertError(msg)
    if weights is None:
        msg = "the yolov8 detector needs --detector-weights PATH to a local YOLOv8-pose .pt file"
        raise ConvertError(msg)
    return YoloV8Pose(weights)
