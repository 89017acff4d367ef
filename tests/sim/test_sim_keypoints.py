import numpy as np
import pytest

from realim.errors import SimError
from realim.format.camera import PinholeCamera
from realim.sim.keypoints import NOISE_FREE, KeypointModel, detect_person

CAM = PinholeCamera(320, 180, 227.5, 227.5, 159.5, 89.5)


def person(z: float = 2.5) -> np.ndarray:
    joints = np.zeros((17, 3))
    joints[:, 0] = np.linspace(-0.3, 0.3, 17)
    joints[:, 1] = np.linspace(-0.6, 0.6, 17)
    joints[:, 2] = z
    return joints


def test_exact_keypoints_are_the_projections() -> None:
    joints = person()
    depth = np.full((180, 320), 2.45, dtype=np.float32)  # the body's surface just in front
    det = detect_person(joints, CAM, depth, np.random.default_rng(0), NOISE_FREE)
    uv, _ = CAM.project(joints)
    assert det is not None and np.allclose(det.keypoints[:, :2], uv, atol=1e-4)
    assert (det.keypoints[:, 2] >= 0.7).all() and det.box[0] <= uv[:, 0].min() and det.box[2] >= uv[:, 0].max()


def test_occluded_keypoints_have_low_confidence_and_zero_below_half() -> None:
    joints = person()
    depth = np.full((180, 320), 2.45, dtype=np.float32)
    depth[:, 160:] = 1.0  # something close covers the right half of the image
    det = detect_person(joints, CAM, depth, np.random.default_rng(0), KeypointModel(pixel_sd_frac=0.0, miss_rate=0.0))
    assert det is not None
    uv, _ = CAM.project(joints)
    hidden = uv[:, 0] >= 159.5
    assert (det.keypoints[hidden, 2] <= 0.75).all() and (det.keypoints[~hidden, 2] >= 0.7).all()
    low = det.keypoints[:, 2] < 0.5
    assert low.any() and (det.keypoints[low, :2] == 0).all()  # ultralytics writes (0, 0) below 0.5


def test_misses_and_people_out_of_view() -> None:
    depth = np.full((180, 320), 2.45, dtype=np.float32)
    assert detect_person(person(), CAM, depth, np.random.default_rng(0), KeypointModel(miss_rate=1.0)) is None
    assert detect_person(person(-2.0), CAM, depth, np.random.default_rng(0), NOISE_FREE) is None  # behind
    noisy = detect_person(
        person(), CAM, depth, np.random.default_rng(0), KeypointModel(pixel_sd_frac=0.02, miss_rate=0.0)
    )
    assert noisy is not None  # miss_rate 0: always detected
    uv, _ = CAM.project(person())
    err = np.linalg.norm(noisy.keypoints[:, :2] - uv, axis=1)
    box = np.sqrt(np.prod(uv.max(axis=0) - uv.min(axis=0)))
    assert 0.005 * box < np.median(err) < 0.05 * box  # noise scales with the person's size in the image
    with pytest.raises(SimError, match="must lie in"):
        KeypointModel(miss_rate=1.5)
