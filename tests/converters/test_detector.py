"""The pluggable detector: a convert run that takes keypoints from a detector on rear colour images."""

import json
from pathlib import Path

import numpy as np
import pytest
from raw_recordings import SEQ, recording, rig_of

from realim.converters.convert import ConvertOptions, convert_recording, find_recording
from realim.converters.detector import load_detector
from realim.errors import ConvertError
from realim.format.validate import validate_path


class CentreDetector:
    """Finds one 'person' in the middle of every image (a stand-in for YOLOv8-pose)."""

    name = "centre"

    def __init__(self) -> None:
        self.calls = 0
        self.shapes: set[tuple[int, ...]] = set()

    def detect(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.calls += 1
        self.shapes.add(rgb.shape)
        h, w = rgb.shape[:2]
        kp = np.zeros((1, 17, 3), np.float32)
        kp[0, :, 0] = np.linspace(0.3 * w, 0.7 * w, 17)
        kp[0, :, 1] = 0.5 * h
        kp[0, :, 2] = 0.9
        return kp, np.array([0.9], np.float32)


def test_keypoints_from_a_detector_on_colour_images(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    rec = recording(tmp_path_factory, "formats")
    bags, db = find_recording(rec)
    rig = rig_of("formats")
    detector = CentreDetector()
    out = convert_recording(bags, db, tmp_path / SEQ, ConvertOptions(rig=rig, detector=detector))
    assert validate_path(out) == []
    colour_frames = json.loads((out / "sequence.json").read_text())["report"]["topics"]
    colour = colour_frames[rig.rear.color.recorded_topic]["messages"]
    assert detector.calls == pytest.approx(colour / 2, abs=1)  # at the keypoint rate, 15 of 30 Hz
    assert detector.shapes == {(rig.rear.height, rig.rear.width, 3)}


def test_yolov8_needs_ultralytics_and_local_weights(tmp_path: Path) -> None:
    with pytest.raises(ConvertError, match="unknown detector 'openpose'; realim knows: yolov8"):
        load_detector("openpose", None)
    with pytest.raises(ConvertError, match="needs --detector-weights PATH"):
        load_detector("yolov8", None)
    weights = tmp_path / "yolov8n-pose.pt"
    weights.write_bytes(b"not really")
    try:
        import ultralytics  # noqa: F401
    except ImportError:
        with pytest.raises(ConvertError, match="needs the ultralytics package, which is not installed"):
            load_detector("yolov8", weights)
