"""The partial depth PNG decode (ISA-L inflate up to the last row a keypoint needs) equals OpenCV's whole decode
on full-resolution rear depth: rendered by the simulator, written by libpng as compressed_depth_image_transport
writes it (Up filter, run-length zlib) and by the simulator's ISA-L writer; and a frame with nothing to sample is
not decoded at all."""

import cv2
import numpy as np
import pytest

from realim.converters.depthimage import png16_pixels, sample_depth
from realim.errors import ConvertError
from realim.geometry import se3
from realim.raw.rig import Mount, load_rig
from realim.raw.rosmsgs import RosVersion
from realim.raw.rtabmap.codecs import encode_png16
from realim.sim.actor import mean_body
from realim.sim.building import default_building
from realim.sim.depthpng import encode_depth_png
from realim.sim.rosout import COMPRESSED_DEPTH_HEADER, DEPTH_FORMAT, MessageFactory
from realim.sim.sensors import SceneRenderer, body_capsules, camera_rays


@pytest.fixture(scope="module")
def rear_depth() -> list[np.ndarray]:
    """Three 1280 x 720 rear depth frames (mm, holes and noise as the sensor model makes them), a person in each."""
    building = default_building("hb")
    renderer = SceneRenderer(building)
    rays = camera_rays(load_rig().rear.camera, block=2)
    frames = []
    for k, place in enumerate(building.places[:3]):
        x, y = place.xy_m
        best = None
        for yaw_deg in range(0, 360, 45):  # look where the room is deepest, and put the person there
            T = se3(np.eye(3), np.array([x, y, 0.0])) @ Mount((0, 0, 1.0), yaw_deg, 5, 90).T_base_optical
            z = renderer.render(rays, T, None, np.random.default_rng(k), depth_max_m=6.0).depth_true_m
            score = float(np.median(np.where(np.isfinite(z), z, 0.0)))
            best = (score, yaw_deg, T) if best is None or score > best[0] else best
        assert best is not None and best[0] > 2.0
        depth_m, yaw_deg, T_map_optical = best
        ahead_m = 0.75 * depth_m  # in front of the wall
        joints = np.zeros((18, 3))
        joints[:, :2] = [x + ahead_m * np.cos(np.radians(yaw_deg)), y + ahead_m * np.sin(np.radians(yaw_deg))]
        joints[:, 2] = np.linspace(0.1, 1.7, 18)
        frame = renderer.render(
            rays, T_map_optical, body_capsules(joints, mean_body()), np.random.default_rng(k), depth_max_m=6.0
        )
        frames.append(frame.depth_mm)
    return frames


@pytest.mark.parametrize("writer", ["libpng", "isal"])
def test_partial_decode_equals_opencv_on_rendered_rear_depth(rear_depth: list[np.ndarray], writer: str) -> None:
    rng = np.random.default_rng(7)
    for depth in rear_depth:
        assert depth.shape == (720, 1280) and 0.3 < (depth > 0).mean() < 1.0  # holes and out-of-range pixels
        png = encode_png16(depth, level=1, fast=True) if writer == "libpng" else encode_depth_png(depth)
        whole = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
        assert whole is not None and np.array_equal(whole, depth)
        for last_row in (0, 1, 359, 719):  # inflating stops after the last row asked for
            rows = np.concatenate([[last_row], rng.integers(0, last_row + 1, 500)])
            cols = rng.integers(0, 1280, rows.size)
            picked = png16_pixels(png, rows, cols)
            assert picked is not None and np.array_equal(picked, whole[rows, cols])
        every = np.mgrid[0:720, 0:1280].reshape(2, -1)
        picked = png16_pixels(png, every[0], every[1])
        assert picked is not None and np.array_equal(picked.reshape(720, 1280), whole)


def test_a_frame_without_confident_keypoints_on_the_image_is_not_decoded() -> None:
    f = MessageFactory(RosVersion.ROS1)
    broken = f.compressed_image(
        f.header(0, "cam"), DEPTH_FORMAT, COMPRESSED_DEPTH_HEADER + b"\x89PNG\r\n\x1a\n" + b"x" * 64
    )
    uv = np.array([[100.0, 50.0]] + [[-40.0, 10.0]] * 16)  # one keypoint on the image, the others off it
    confident = np.zeros(17, dtype=bool)
    confident[1:] = True  # confident only off the image: nothing to sample, so the PNG is never decoded
    got = sample_depth(broken, "sensor_msgs/msg/CompressedImage", uv, confident, 2, (720, 1280))
    assert got.shape == (17, 25) and not got.any()
    confident[0] = True  # now a pixel is needed: the broken PNG is found
    with pytest.raises(ConvertError, match="does not decode"):
        sample_depth(broken, "sensor_msgs/msg/CompressedImage", uv, confident, 2, (720, 1280))
