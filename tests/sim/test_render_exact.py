"""The renderer's fast paths give the same pixels as their plain forms, on the default rig's rear camera.

The person is depth-tested for all capsules, each only on the tiles its bound keeps, before it is shaded once
per pixel; the rays are rotated plane by plane and the building's colours gathered with the misses clipped to
black; the sensor depth model runs in place; JPEGs are encoded from OpenCV's channel swap; depth PNGs are
deflated by ISA-L: each is checked here against the straightforward computation it replaced (painting capsules
in order over their whole boxes, einsum, a masked gather, the model's plain expressions, a reversed copy,
OpenCV's PNG decoder), at the rig's full 1280 x 720.
"""

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from realim.geometry import se3
from realim.raw.rig import Mount, load_rig
from realim.raw.rtabmap.codecs import encode_image
from realim.sim.actor import mean_body
from realim.sim.building import default_building
from realim.sim.depthpng import encode_depth_png
from realim.sim.sensors import (
    _NOISE_BANK,
    Capsules,
    SceneRenderer,
    _capsule_boxes,
    _capsule_hits,
    body_capsules,
    camera_rays,
)
from realim.typing import NDArrayF32, NDArrayF64, NDArrayU8

NDArrayU16 = npt.NDArray[np.uint16]

REAR = load_rig().rear.camera
DEPTH_MAX_M = 6.0


@pytest.fixture(scope="module")
def renderer() -> SceneRenderer:
    return SceneRenderer(default_building("ha"), clothes_seed=3)


def _pose_and_person(seed: int) -> tuple[NDArrayF64, Capsules]:
    """A camera in the first place of building ha and a person 2-3 m ahead, limbs at random angles."""
    place = default_building("ha").places[0].xy_m
    T_map_optical = se3(np.eye(3), np.array([place[0], place[1], 0.0])) @ Mount((0, 0, 1.0), 0, 5, 90).T_base_optical
    rng = np.random.default_rng(seed)
    joints = np.zeros((18, 3))
    joints[:, 0] = place[0] + rng.uniform(2.0, 3.0) + rng.normal(0, 0.08, 18)
    joints[:, 1] = place[1] + rng.normal(0, 0.2, 18)
    joints[:, 2] = np.linspace(0.1, 1.7, 18) + rng.normal(0, 0.05, 18)
    return T_map_optical, body_capsules(joints, mean_body())


def _paint_in_order(capsules: Capsules, depth: NDArrayF32, rgb: NDArrayU8, part_rgb: NDArrayF32) -> None:
    """The plain painter: each capsule shaded (row form) where it is nearer than what is drawn, in order."""
    rays = camera_rays(REAR)
    for c, box in enumerate(_capsule_boxes(REAR, capsules)):
        a, b, r = capsules.a[c], capsules.b[c], float(capsules.radius_m[c])
        if box is None:
            continue
        r0, r1, c0, c1 = box
        x, y = rays.full[r0:r1, c0:c1, 0], rays.full[r0:r1, c0:c1, 1]
        t = _capsule_hits(x, y, a, b, r)
        region = depth[r0:r1, c0:c1]
        nearer = t < region
        tn = t[nearer]
        region[nearer] = tn
        p = np.stack([x[nearer] * tn, y[nearer] * tn, tn], axis=1).astype(np.float64)
        axis = b - a
        s = np.clip(((p - a) * axis).sum(axis=1) / max(float(axis @ axis), 1e-12), 0.0, 1.0)
        normal = p - (a + s[:, None] * axis)
        cos = np.abs((normal * p).sum(axis=1)) / (r * np.sqrt((p * p).sum(axis=1)))
        rgb[r0:r1, c0:c1][nearer] = np.clip(part_rgb[capsules.part[c]] * (0.45 + 0.55 * cos)[:, None], 0, 255)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 6, 7])
def test_the_person_drawn_once_equals_painting_capsules_in_order(renderer: SceneRenderer, seed: int) -> None:
    T_map_optical, capsules = _pose_and_person(seed)
    rays = camera_rays(REAR, block=2)
    plain = renderer.render(rays, T_map_optical, None, np.random.default_rng(seed), depth_max_m=6.0)
    drawn = renderer.render(rays, T_map_optical, capsules, np.random.default_rng(seed), depth_max_m=6.0)
    depth, rgb = plain.depth_true_m.copy(), plain.rgb.copy()
    _paint_in_order(capsules.transformed(np.linalg.inv(T_map_optical)), depth, rgb, renderer.part_rgb)
    person = drawn.depth_true_m < plain.depth_true_m
    assert person.sum() > 20_000  # the person covers a good part of the image
    assert np.array_equal(drawn.depth_true_m, depth) and np.array_equal(drawn.rgb, rgb)


def test_rays_rotated_plane_by_plane_and_colours_gathered_equal_the_plain_forms(renderer: SceneRenderer) -> None:
    import open3d as o3d

    T_map_optical, _ = _pose_and_person(4)
    dirs = camera_rays(REAR, block=2).coarse
    t_fast, rgb_fast = renderer._static(T_map_optical, dirs)
    R, origin = T_map_optical[:3, :3].astype(np.float32), T_map_optical[:3, 3].astype(np.float32)
    rays = np.empty((dirs.shape[0] * dirs.shape[1], 6), dtype=np.float32)
    rays[:, :3] = origin
    np.einsum("ij,kj->ik", dirs.reshape(-1, 3), R, out=rays[:, 3:])
    hit = renderer.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
    t_plain = hit["t_hit"].numpy()
    face = hit["primitive_ids"].numpy().astype(np.int64)
    face[~np.isfinite(t_plain)] = len(renderer.face_rgb) - 1  # the black entry
    assert 0.5 < np.isfinite(t_plain).mean() < 1.0  # walls and floor; no ceiling
    assert np.array_equal(t_fast, t_plain.reshape(dirs.shape[:2]), equal_nan=True)
    assert np.array_equal(rgb_fast, renderer.face_rgb[face].reshape(*dirs.shape[:2], 3))


def _plain_sensor_depth(renderer: SceneRenderer, z_m: NDArrayF32, rng: np.random.Generator) -> NDArrayU16:
    """The sensor depth model as plain whole-array expressions (the form the in-place one replaced)."""
    h, w = z_m.shape
    oy, ox = rng.integers(0, _NOISE_BANK - h + 1), rng.integers(0, _NOISE_BANK - w + 1)
    noise = renderer.noise
    finite = np.isfinite(z_m)
    z = np.where(finite, z_m, 0.0).astype(np.float32)
    noisy = z + noise.sd_per_m2 * z * z * renderer.normal_bank[oy : oy + h, ox : ox + w]
    jump = np.zeros((h, w), dtype=bool)
    rel = np.abs(np.diff(z, axis=1)) > noise.edge_jump * np.maximum(z[:, 1:], z[:, :-1])
    jump[:, 1:] |= rel
    jump[:, :-1] |= rel
    rel = np.abs(np.diff(z, axis=0)) > noise.edge_jump * np.maximum(z[1:], z[:-1])
    jump[1:] |= rel
    jump[:-1] |= rel
    hole = jump & (renderer.uniform_bank[oy : oy + h, ox : ox + w] < noise.edge_hole_prob)
    valid = finite & ~hole & (noisy >= noise.min_m) & (z <= DEPTH_MAX_M)
    return np.where(valid, np.rint(noisy * 1000.0), 0).astype(np.uint16)


@pytest.mark.parametrize("seed", [8, 9])
def test_sensor_depth_in_place_equals_the_plain_model(renderer: SceneRenderer, seed: int) -> None:
    T_map_optical, capsules = _pose_and_person(seed)
    frame = renderer.render(camera_rays(REAR, 2), T_map_optical, capsules, np.random.default_rng(seed),
                            depth_max_m=DEPTH_MAX_M)  # fmt: skip
    plain = _plain_sensor_depth(renderer, frame.depth_true_m, np.random.default_rng(seed))
    assert np.array_equal(frame.depth_mm, plain)
    valid = frame.depth_mm > 0
    assert valid.mean() > 0.3 and (np.isfinite(frame.depth_true_m) & ~valid).mean() > 0.01  # holes and range cuts


def test_jpeg_from_the_channel_swap_equals_the_reversed_copy(renderer: SceneRenderer) -> None:
    T_map_optical, capsules = _pose_and_person(10)
    rgb = renderer.render(camera_rays(REAR, 2), T_map_optical, capsules, np.random.default_rng(10),
                          depth_max_m=DEPTH_MAX_M).rgb  # fmt: skip
    ok, plain = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 80])
    assert ok and encode_image(rgb, quality=80) == plain.tobytes()
    bgr = cv2.imdecode(plain, cv2.IMREAD_COLOR)
    assert bgr is not None and np.abs(bgr[..., ::-1].astype(int) - rgb).mean() < 4  # RGB in, RGB out (not swapped)


def test_depth_png_decodes_to_the_rendered_depth(renderer: SceneRenderer) -> None:
    T_map_optical, capsules = _pose_and_person(5)
    frame = renderer.render(camera_rays(REAR, 2), T_map_optical, capsules, np.random.default_rng(5), depth_max_m=6.0)
    assert frame.depth_mm.shape == (720, 1280) and (frame.depth_mm > 0).mean() > 0.5
    for level in (0, 1, 3, 9):
        png = encode_depth_png(frame.depth_mm, level=level)
        decoded = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
        assert decoded is not None and decoded.dtype == np.uint16 and np.array_equal(decoded, frame.depth_mm)
    assert len(encode_depth_png(frame.depth_mm)) < 0.5 * frame.depth_mm.nbytes  # it does compress
