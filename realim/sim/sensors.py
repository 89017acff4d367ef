"""RGB-D rendering of the Sim-IM rig's RealSense cameras: the building by open3d ray casting, the person as capsules.

The static building is built into one open3d `RaycastingScene` per recording. Each frame casts the camera's
rays into it (optionally on a coarser block grid, upsampled: `render_block`), then intersects the person's
body analytically (one capsule per bone, spheres for head, nose and feet) on the full-resolution rays of
each capsule's image box, and keeps the nearer hit per pixel. Rays are made per pixel centre from the camera
model itself (distortion included) in the optical frame with z = 1, so `t_hit` is the z-depth and there is no
half-pixel offset to mind (open3d's `create_rays_pinhole` shoots through (u + 0.5, v + 0.5)).

Depth is 16-bit millimetres as the aligned RealSense stream gives it: noise growing with z^2, holes at depth
edges, 0 beyond range.
"""

from dataclasses import dataclass
from enum import IntEnum, unique
from typing import Final

import cv2
import numpy as np

from realim.errors import SimError
from realim.format.camera import PinholeCamera
from realim.format.skeleton import Joint
from realim.geometry import transform_points
from realim.sim.actor import ActorBody
from realim.sim.building import Building, face_rgb
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayI64, NDArrayInt, NDArrayU8

__all__ = [
    "BONES",
    "BodyPart",
    "CameraRays",
    "Capsules",
    "DepthNoise",
    "Frame",
    "RayTiles",
    "SceneRenderer",
    "body_capsules",
    "camera_rays",
    "ray_capsule_depth",
    "visible_points",
]

_REFERENCE_STATURE_M: Final = 1.72
_NOISE_BANK: Final = 2048  # side of the precomputed standard-normal field depth noise is cut from
_TILE_EDGE: Final = 8  # pixels; the person is ray-tested per pixel only in tiles its capsules may cover
# Slack of the tiles' bound over float32 rounding in the per-pixel test (about 1e-6 m at these depths).
_BOUND_SLACK_M: Final = 1e-3


@unique
class BodyPart(IntEnum):
    """What a body capsule is dressed in."""

    SKIN = 0
    SHIRT = 1
    TROUSERS = 2
    SHOES = 3


J = Joint
# Capsules between joints (or spheres where both ends are one joint): radius in metres at 1.72 m stature,
# scaled with the actor's height. Radii are typical half-depths of the body: pelvis 9 cm, chest sides 7 cm,
# thigh 7 cm at the hip, shin 5 cm, upper arm 4.5 cm, forearm 3.5 cm.
BONES: Final[tuple[tuple[int, int, float, BodyPart], ...]] = (
    (J.LEFT_HIP, J.RIGHT_HIP, 0.09, BodyPart.TROUSERS),
    (J.LEFT_HIP, J.LEFT_SHOULDER, 0.07, BodyPart.SHIRT),
    (J.RIGHT_HIP, J.RIGHT_SHOULDER, 0.07, BodyPart.SHIRT),
    (J.LEFT_SHOULDER, J.RIGHT_SHOULDER, 0.06, BodyPart.SHIRT),
    (J.LEFT_SHOULDER, J.LEFT_ELBOW, 0.045, BodyPart.SHIRT),
    (J.RIGHT_SHOULDER, J.RIGHT_ELBOW, 0.045, BodyPart.SHIRT),
    (J.LEFT_ELBOW, J.LEFT_WRIST, 0.035, BodyPart.SKIN),
    (J.RIGHT_ELBOW, J.RIGHT_WRIST, 0.035, BodyPart.SKIN),
    (J.LEFT_HIP, J.LEFT_KNEE, 0.07, BodyPart.TROUSERS),
    (J.RIGHT_HIP, J.RIGHT_KNEE, 0.07, BodyPart.TROUSERS),
    (J.LEFT_KNEE, J.LEFT_ANKLE, 0.05, BodyPart.TROUSERS),
    (J.RIGHT_KNEE, J.RIGHT_ANKLE, 0.05, BodyPart.TROUSERS),
    (J.LEFT_ANKLE, J.LEFT_ANKLE, 0.05, BodyPart.SHOES),
    (J.RIGHT_ANKLE, J.RIGHT_ANKLE, 0.05, BodyPart.SHOES),
    (J.NOSE, J.NOSE, 0.02, BodyPart.SKIN),
)
_HEAD_RADIUS_M: Final = 0.086  # head sphere about the ears' midpoint
_NECK_RADIUS_M: Final = 0.05  # shoulder centre to the head centre


@dataclass(frozen=True)
class DepthNoise:
    """How the depth stream departs from the true z-depth.

    Attributes:
        sd_per_m2: standard deviation of the noise per z^2 (RealSense stereo: error grows with z^2), 1/m.
        edge_jump: relative depth jump between neighbouring pixels that counts as an edge.
        edge_hole_prob: chance that an edge pixel reads 0 (aligned-depth holes at occlusion edges).
        min_m: nearest measurable depth.
    """

    sd_per_m2: float = 0.0015
    edge_jump: float = 0.05
    edge_hole_prob: float = 0.5
    min_m: float = 0.2

    def __post_init__(self) -> None:
        if not (self.sd_per_m2 >= 0 and self.edge_jump > 0 and 0 <= self.edge_hole_prob <= 1 and self.min_m >= 0):
            msg = f"depth noise {self} needs sd >= 0, edge_jump > 0, 0 <= hole prob <= 1, min_m >= 0"
            raise SimError(msg)


@dataclass(frozen=True)
class Capsules:
    """A body as capsules in some frame.

    Attributes:
        a: (C, 3) first end of each capsule, metres.
        b: (C, 3) second end (equal to `a` for a sphere).
        radius_m: (C,) radii.
        part: (C,) `BodyPart` of each.
    """

    a: NDArrayF64
    b: NDArrayF64
    radius_m: NDArrayF64
    part: NDArrayInt

    def transformed(self, T_b_a: NDArrayFloat) -> "Capsules":
        """The same capsules in another frame (`T_b_a` maps the current frame a into b)."""
        return Capsules(transform_points(T_b_a, self.a), transform_points(T_b_a, self.b), self.radius_m, self.part)


def body_capsules(joints: NDArrayFloat, body: ActorBody) -> Capsules:
    """The person's capsules for one frame.

    Args:
        joints: (18, 3) joints, metres, any frame.
        body: the actor (radii scale with stature).

    Returns:
        Capsules in the joints' frame (bones, head and neck).
    """
    j = np.asarray(joints, dtype=np.float64)
    scale = body.height_m / _REFERENCE_STATURE_M
    head = 0.5 * (j[J.LEFT_EAR] + j[J.RIGHT_EAR])
    neck = 0.5 * (j[J.LEFT_SHOULDER] + j[J.RIGHT_SHOULDER])
    a = np.concatenate([j[[b[0] for b in BONES]], [head, neck]])
    b = np.concatenate([j[[b[1] for b in BONES]], [head, head]])
    radius = scale * np.array([b[2] for b in BONES] + [_HEAD_RADIUS_M, _NECK_RADIUS_M])
    part = np.array([int(b[3]) for b in BONES] + [BodyPart.SKIN, BodyPart.SKIN])
    return Capsules(a, b, radius, part)


def ray_capsule_depth(dirs: NDArrayF32, capsules: Capsules) -> tuple[NDArrayF32, NDArrayInt]:
    """Nearest hit of rays from the origin with capsules (rays starting inside a capsule miss it).

    Args:
        dirs: (M, 3) ray directions in the capsules' frame with z = 1, so the ray parameter is the z-depth.
        capsules: capsules in the same frame (the optical frame: origin at the camera centre).

    Returns:
        (M,) z-depth of the nearest hit (inf for none), metres, and (M,) index of the capsule hit (-1 none).
    """
    x, y = np.asarray(dirs[:, 0], dtype=np.float32), np.asarray(dirs[:, 1], dtype=np.float32)
    best = np.full(x.size, np.inf, dtype=np.float32)
    which = np.full(x.size, -1, dtype=np.int64)
    for c, (a, b, r) in enumerate(zip(capsules.a, capsules.b, capsules.radius_m, strict=True)):
        t = _capsule_hits(x, y, a, b, float(r))
        nearer = t < best
        best[nearer] = t[nearer]
        which[nearer] = c
    return best, which


def _minus_dot(x: NDArrayF32, y: NDArrayF32, p: NDArrayF64) -> NDArrayF32:
    """-(d . p) for rays d = (x, y, 1), in float32."""
    return -(x * np.float32(p[0]) + y * np.float32(p[1]) + np.float32(p[2]))


def _capsule_hits(x: NDArrayF32, y: NDArrayF32, a: NDArrayF64, b: NDArrayF64, r: float) -> NDArrayF32:
    """z-depth of the first hit of rays (x, y, 1) from the origin with one capsule (inf where missed).

    The cylinder solves |w - (w.ba / ba.ba) ba| = r for w = t d - a, times ba.ba; the end spheres solve
    |t d - end| = r. Dot products with d = (x, y, 1) are written out (no BLAS: see SceneRenderer._static).
    A ray that misses a surface has a negative discriminant, so a nan hit that no comparison accepts.
    """
    dd = x * x + y * y + np.float32(1.0)
    rdoa = _minus_dot(x, y, a)  # also the sphere at a's
    ba = b - a
    baba = float(ba @ ba)
    if baba > 1e-12:
        bard = x * np.float32(ba[0]) + y * np.float32(ba[1]) + np.float32(ba[2])
        baoa, oaoa = -float(ba @ a), float(a @ a)
        qa = baba * dd - bard * bard
        qb = baba * rdoa - baoa * bard
        h = qb * qb - qa * np.float32(baba * oaoa - baoa * baoa - r * r * baba)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-qb - np.sqrt(h)) / qa
            along = baoa + t * bard
        side = (qa > 1e-12) & (along > 0) & (along < baba) & (t > 0)
        out = np.where(side, t, np.float32(np.inf))
    else:
        out = np.full(x.shape, np.inf, dtype=np.float32)
    ends = [(a, rdoa)] if np.array_equal(a, b) else [(a, rdoa), (b, _minus_dot(x, y, b))]  # a sphere: one end
    for end, sb in ends:
        h = sb * sb - dd * np.float32(float(end @ end) - r * r)
        with np.errstate(invalid="ignore"):
            t_end = (-sb - np.sqrt(h)) / dd
        np.copyto(out, t_end, where=(t_end > 0) & (t_end < out))
    return out


def _capsule_shading(x: NDArrayF32, y: NDArrayF32, t: NDArrayF32, a: NDArrayF64, b: NDArrayF64, r: float) -> NDArrayF64:
    """|cos| of the angle between the view ray and a capsule's surface normal where rays hit it.

    Args:
        x, y: (N,) ray directions (x, y, 1) in the optical frame (the camera at the origin).
        t: (N,) the rays' hits on the capsule's surface (z-depth), metres.
        a, b: (3,) the capsule's axis ends, metres.
        r: its radius, metres.

    Returns:
        (N,) |cos|, 0-1.

    Each dot product is written out over (N,) columns, in the order numpy sums the rows of an (N, 3) array
    (((0 + 1) + 2)), so the shading is bit-identical to the row form at a third of its cost.
    """
    px, py, pz = (x * t).astype(np.float64), (y * t).astype(np.float64), t.astype(np.float64)
    ax = b - a
    along = ((px - a[0]) * ax[0] + (py - a[1]) * ax[1]) + (pz - a[2]) * ax[2]
    s = np.clip(along / max(float(ax @ ax), 1e-12), 0.0, 1.0)
    nx, ny, nz = px - (a[0] + s * ax[0]), py - (a[1] + s * ax[1]), pz - (a[2] + s * ax[2])  # length r: the normal
    dot = (nx * px + ny * py) + nz * pz
    return np.asarray(np.abs(dot) / (r * np.sqrt((px * px + py * py) + pz * pz)))


@dataclass(frozen=True)
class RayTiles:
    """A camera's pixels in square tiles, for bounding the person's image (see `SceneRenderer._body`).

    Attributes:
        edge: tile edge, pixels (divides the image's width and height).
        x, y: (N, edge * edge) float32 ray directions (x, y, 1) of each tile's pixels, tile-major.
        pixel: (N, edge * edge) flat index (row * width + col) of those pixels.
        centre_x, centre_y: (N,) float32 mean ray of each tile.
        spread: the largest |d - d_centre| of a pixel's ray d and its tile's centre ray (both with z = 1).
    """

    edge: int
    x: NDArrayF32
    y: NDArrayF32
    pixel: NDArrayI64
    centre_x: NDArrayF32
    centre_y: NDArrayF32
    spread: float


@dataclass(frozen=True)
class CameraRays:
    """Per-pixel ray directions of a camera in its optical frame (z = 1), at full resolution and on blocks.

    Attributes:
        camera: the camera model (distortion included).
        full: (H, W, 3) float32 direction of each pixel centre.
        block: block edge of the coarse static render (1 = every pixel).
        coarse: (H / block, W / block, 3) float32 directions through block centres.
        tiles: the full-resolution rays in tiles.

    Both arrays are views of (3, h, w) planes: `full[..., 0]` (x) and `full[..., 1]` (y) are contiguous, so
    the per-pixel arithmetic of the renderer runs on contiguous rows.
    """

    camera: PinholeCamera
    full: NDArrayF32
    block: int
    coarse: NDArrayF32
    tiles: RayTiles


def camera_rays(camera: PinholeCamera, block: int = 1) -> CameraRays:
    """Precompute a camera's rays.

    Raises:
        SimError: the block does not divide the image size.
    """
    if block < 1 or camera.width % block or camera.height % block:
        msg = f"render block {block} must divide the {camera.width}x{camera.height} image; use 1 or a divisor"
        raise SimError(msg)
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    full = _planar(camera.unproject(np.stack([u, v], axis=-1)))
    tiles = _ray_tiles(full)
    if block == 1:
        return CameraRays(camera=camera, full=full, block=1, coarse=full, tiles=tiles)
    centre = (block - 1) / 2.0
    vb, ub = np.mgrid[0 : camera.height // block, 0 : camera.width // block].astype(np.float64) * block + centre
    coarse = _planar(camera.unproject(np.stack([ub, vb], axis=-1)))
    return CameraRays(camera=camera, full=full, block=block, coarse=coarse, tiles=tiles)


def _planar(dirs: NDArrayFloat) -> NDArrayF32:
    """(h, w, 3) directions as float32, stored plane by plane (see `CameraRays`)."""
    return np.moveaxis(np.ascontiguousarray(np.moveaxis(dirs, -1, 0), dtype=np.float32), 0, -1)


def _ray_tiles(full: NDArrayF32) -> RayTiles:
    """(H, W, 3) rays -> tiles of the largest edge among 8, 4, 2, 1 that divides H and W."""
    h, w = full.shape[:2]
    edge = next(e for e in (_TILE_EDGE, 4, 2, 1) if h % e == 0 and w % e == 0)

    def tiled(plane: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(
            plane.reshape(h // edge, edge, w // edge, edge).transpose(0, 2, 1, 3).reshape(-1, edge * edge)
        )

    x, y = tiled(full[..., 0]), tiled(full[..., 1])
    cx, cy = x.mean(axis=1, dtype=np.float64), y.mean(axis=1, dtype=np.float64)
    spread = float(np.sqrt(np.max((x - cx[:, None]) ** 2 + (y - cy[:, None]) ** 2)))
    pixel = tiled(np.arange(h * w, dtype=np.int64).reshape(h, w))
    return RayTiles(edge, x, y, pixel, cx.astype(np.float32), cy.astype(np.float32), spread)


@dataclass(frozen=True)
class Frame:
    """One rendered RGB-D frame.

    Attributes:
        rgb: (H, W, 3) uint8 colour.
        depth_mm: (H, W) uint16 depth as the sensor reports it, mm (0 invalid).
        depth_true_m: (H, W) float32 exact z-depth of what each pixel sees, metres (inf for nothing).
    """

    rgb: NDArrayU8
    depth_mm: np.ndarray
    depth_true_m: NDArrayF32


class SceneRenderer:
    """Renders RGB-D frames of a building and a person; the building's ray-casting scene is built once."""

    def __init__(self, building: Building, *, clothes_seed: int = 0, noise: DepthNoise = DepthNoise()) -> None:
        import open3d as o3d  # slow import (0.6 s), only when rendering

        self._o3d = o3d
        mesh = building.mesh
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(mesh.vertices, dtype=np.float32)),
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(mesh.faces, dtype=np.uint32)),
        )
        # Flat shading under a fixed light: each face's colour is precomputed, a frame is one gather.
        light = np.array([0.3, 0.5, 0.81])
        shade = 0.6 + 0.4 * np.abs(np.asarray(mesh.face_normals) @ (light / np.linalg.norm(light)))
        self.face_rgb = np.vstack([np.clip(face_rgb(mesh) * shade[:, None], 0, 255), [0, 0, 0]]).astype(np.uint8)
        rng = np.random.default_rng([clothes_seed, 0xC107])
        self.part_rgb = np.array(
            [[224, 172, 140], rng.integers(30, 230, 3), rng.integers(20, 140, 3), [40, 36, 34]], dtype=np.float32
        )
        self.noise = noise
        bank = np.random.default_rng([clothes_seed, 0x0153])
        # Stereo depth noise is correlated over a few pixels (the matcher's window), not white.
        normal = cv2.GaussianBlur(bank.standard_normal((_NOISE_BANK, _NOISE_BANK), dtype=np.float32), (0, 0), 1.5)
        self.normal_bank = normal / normal.std()
        self.uniform_bank = bank.random((_NOISE_BANK, _NOISE_BANK), dtype=np.float32)

    def _static(self, T_map_optical: NDArrayF64, dirs: NDArrayF32) -> tuple[NDArrayF32, NDArrayU8]:
        """(h, w) z-depth (inf for nothing) and (h, w, 3) colour of the building along rays."""
        R, origin = T_map_optical[:3, :3].astype(np.float32), T_map_optical[:3, 3].astype(np.float32)
        h, w = dirs.shape[:2]
        rays = np.empty((h, w, 6), dtype=np.float32)
        rays[..., :3] = origin
        # R @ d written out on the direction planes: no BLAS (its threads contend with open3d's, 50x slower on 2
        # cores) and 4x faster than einsum, with the same sums in the same order; two scratch planes, no others.
        x, y, z = dirs[..., 0], dirs[..., 1], dirs[..., 2]
        row, term = np.empty((h, w), dtype=np.float32), np.empty((h, w), dtype=np.float32)
        for k in range(3):
            np.multiply(x, R[k, 0], out=row)
            row += np.multiply(y, R[k, 1], out=term)
            row += np.multiply(z, R[k, 2], out=term)
            rays[..., 3 + k] = row
        hit = self.scene.cast_rays(self._o3d.core.Tensor.from_numpy(rays.reshape(-1, 6)))
        t = hit["t_hit"].numpy()
        # A ray that hits nothing has primitive id INVALID_ID (2^32 - 1): clipped, it picks the last, black entry.
        rgb = np.take(self.face_rgb, hit["primitive_ids"].numpy(), axis=0, mode="clip")
        return t.reshape(h, w), rgb.reshape(h, w, 3)

    def _body(self, rays: CameraRays, capsules_cam: Capsules, depth: NDArrayF32, rgb: NDArrayU8) -> None:
        """Draw the person into full-resolution depth and colour, in place, where it is nearer.

        Depth first, colour after: each capsule is depth-tested on the pixels of the tiles it may cover
        (`_capsule_tiles`; the first nearest capsule wins a pixel), then each pixel the person won is shaded
        once, by its capsule. The same pixels as shading every capsule where it is nearer, in capsule order,
        over its whole image box (the tiles hold every pixel a capsule hits), without testing the box's empty
        pixels or shading the pixels later capsules overdraw (the body overlaps itself at every joint).
        """
        tiles = rays.tiles
        depth_flat = depth.reshape(-1)  # views: assignments draw into the frame
        rgb_flat = rgb.reshape(-1).view("V3")  # one 3-byte item per pixel: np.put stores colours 4x faster
        owner = np.full(depth_flat.size, -1, dtype=np.int8)  # the capsule seen at each pixel; -1 the scene
        won = []  # per capsule: the pixels it won when tested, their rays
        for c, box in enumerate(_capsule_boxes(rays.camera, capsules_cam)):
            a, b, r = capsules_cam.a[c], capsules_cam.b[c], float(capsules_cam.radius_m[c])
            ids = np.zeros(0, dtype=np.int64) if box is None else _capsule_tiles(rays, a, b, r, box)
            if ids.size == 0:
                continue
            pixel = tiles.pixel[ids].reshape(-1)
            x, y = tiles.x[ids].reshape(-1), tiles.y[ids].reshape(-1)
            t = _capsule_hits(x, y, a, b, r)
            nearer = t < depth_flat[pixel]
            pixel = pixel[nearer]
            depth_flat[pixel] = t[nearer]
            owner[pixel] = c
            won.append((c, pixel, x[nearer], y[nearer]))
        for c, tested, x, y in won:
            mine = owner[tested] == c
            if not mine.any():
                continue
            a, b, r = capsules_cam.a[c], capsules_cam.b[c], float(capsules_cam.radius_m[c])
            pixel = tested[mine]
            cos = _capsule_shading(x[mine], y[mine], depth_flat[pixel], a, b, r)
            # part colours are at most 229 and 0.45 + 0.55 |cos| at most 1 (to rounding): no clipping to 255
            shade = np.multiply.outer(0.45 + 0.55 * cos, self.part_rgb[capsules_cam.part[c]]).astype(np.uint8)
            np.put(rgb_flat, pixel, shade.reshape(-1).view("V3"))

    def render(
        self,
        rays: CameraRays,
        T_map_optical: NDArrayF64,
        capsules_map: Capsules | None,
        rng: np.random.Generator,
        *,
        depth_max_m: float,
        coarse: bool = True,
    ) -> Frame:
        """Render one frame.

        Args:
            rays: the camera's rays.
            T_map_optical: (4, 4) pose of the optical frame in `map`.
            capsules_map: the person in `map`, or None.
            rng: randomness of the depth noise (per frame, so frames render independently).
            depth_max_m: farther pixels read 0 in `depth_mm`.
            coarse: cast the building on `rays.block` blocks (False: every pixel).

        Returns:
            The frame: colour, sensor depth and exact depth.
        """
        cam = rays.camera
        block = rays.block if coarse else 1
        t, rgb = self._static(T_map_optical, rays.coarse if coarse else rays.full)
        if block > 1:
            size = (cam.width, cam.height)
            t = np.asarray(cv2.resize(t, size, interpolation=cv2.INTER_NEAREST), dtype=np.float32)
            rgb = np.asarray(cv2.resize(rgb, size, interpolation=cv2.INTER_NEAREST), dtype=np.uint8)
        t = np.ascontiguousarray(t, dtype=np.float32)
        if capsules_map is not None:
            self._body(rays, capsules_map.transformed(np.linalg.inv(T_map_optical)), t, rgb)
        return Frame(rgb=rgb, depth_mm=self._sensor_depth(t, rng, depth_max_m), depth_true_m=t)

    def _sensor_depth(self, z_m: NDArrayF32, rng: np.random.Generator, depth_max_m: float) -> np.ndarray:
        """Exact z-depth -> the sensor's 16-bit mm: noise ~ z^2, holes at depth edges, 0 out of range.

        In float32 and in place where it can be (a 1280 x 720 frame is 3.7 MB a plane): the same operations
        in the same order as the plain expressions in the comments, so the same bits.
        """
        noise, (h, w) = self.noise, z_m.shape
        oy, ox = rng.integers(0, _NOISE_BANK - h + 1), rng.integers(0, _NOISE_BANK - w + 1)
        finite = np.isfinite(z_m)
        z = np.where(finite, z_m, np.float32(0.0))
        noisy = np.multiply(z, np.float32(noise.sd_per_m2))  # noisy = z + sd * z * z * normal
        noisy *= z
        noisy *= self.normal_bank[oy : oy + h, ox : ox + w]
        noisy += z
        jump = np.zeros((h, w), dtype=bool)
        for axis in (0, 1):  # |z_next - z| > edge_jump * max(z_next, z) marks both pixels
            ahead = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
            behind = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
            step = np.subtract(z[ahead], z[behind])
            np.abs(step, out=step)
            bound = np.maximum(z[ahead], z[behind])
            bound *= np.float32(noise.edge_jump)
            edge = np.greater(step, bound)
            jump[ahead] |= edge
            jump[behind] |= edge
        keep = np.less(self.uniform_bank[oy : oy + h, ox : ox + w], noise.edge_hole_prob)  # a hole if at an edge
        keep &= jump
        np.logical_not(keep, out=keep)
        keep &= finite
        keep &= noisy >= noise.min_m
        keep &= z <= depth_max_m
        noisy *= 1000.0  # where(keep, rint(noisy * 1000), 0) as uint16
        np.rint(noisy, out=noisy)
        noisy *= keep
        return noisy.astype(np.uint16)


PixelBox = tuple[int, int, int, int]
"""(row0, row1, col0, col1) of an image region, half-open."""


def _capsule_boxes(cam: PinholeCamera, capsules: Capsules) -> list[PixelBox | None]:
    """Pixel box of each capsule's image; None where a capsule is off-screen.

    Each capsule's bounding box corners are projected (with distortion) and the box is widened by 3 pixels;
    a capsule reaching behind 0.05 m of the camera takes the whole image. All corners go through one
    projection (the same values as one capsule at a time: the projection is per point).
    """
    r = capsules.radius_m[:, None]
    lo, hi = np.minimum(capsules.a, capsules.b) - r, np.maximum(capsules.a, capsules.b) + r
    upper = np.array([[x, y, z] for x in (False, True) for y in (False, True) for z in (False, True)])
    corners = np.where(upper, hi[:, None], lo[:, None])  # (C, 8, 3)
    with np.errstate(invalid="ignore"):  # corners at z = 0 project to nan: those capsules are not boxed so
        uv, _ = cam.project(corners)
        first = np.floor(uv.min(axis=1)).astype(int) - 3  # (C, 2) col0, row0
        last = np.ceil(uv.max(axis=1)).astype(int) + 4
    boxes: list[PixelBox | None] = []
    for c in range(r.size):
        if hi[c, 2] <= 0.05:
            boxes.append(None)
        elif lo[c, 2] <= 0.05:
            boxes.append((0, cam.height, 0, cam.width))
        else:
            r0, r1 = max(int(first[c, 1]), 0), min(int(last[c, 1]), cam.height)
            c0, c1 = max(int(first[c, 0]), 0), min(int(last[c, 0]), cam.width)
            boxes.append((r0, r1, c0, c1) if r1 > r0 and c1 > c0 else None)
    return boxes


def _capsule_tiles(rays: CameraRays, a: NDArrayF64, b: NDArrayF64, r: float, box: PixelBox) -> NDArrayI64:
    """Indices of the tiles (`RayTiles`) that may hold a pixel whose ray hits a capsule, in its image box.

    If pixel ray d hits the capsule at z-depth z, the point z d lies within r of the axis, so the tile's centre
    ray at the same depth lies within r + z |d - d_centre| <= r + z_far spread: the centre ray hits the capsule
    widened by that much. Each tile of the box is tested so on its centre ray (a camera inside the widened
    capsule keeps every tile).
    """
    tiles, (r0, r1, c0, c1) = rays.tiles, box
    e = tiles.edge
    rows, cols = np.arange(r0 // e, -(-r1 // e)), np.arange(c0 // e, -(-c1 // e))
    ids = (rows[:, None] * (rays.camera.width // e) + cols).reshape(-1)
    z_far_m = max(float(a[2]), float(b[2])) + r
    reach_m = r + z_far_m * tiles.spread + _BOUND_SLACK_M
    axis = b - a
    s = float(np.clip(-(a @ axis) / max(float(axis @ axis), 1e-12), 0.0, 1.0))
    if float(np.linalg.norm(a + s * axis)) <= reach_m:  # the camera is inside the widened capsule
        return ids
    t = _capsule_hits(tiles.centre_x[ids], tiles.centre_y[ids], a, b, reach_m)
    return ids[np.isfinite(t)]


def visible_points(depth_true_m: NDArrayF32, uv: NDArrayF64, z_m: NDArrayF64, margin_m: NDArrayFloat) -> NDArrayBool:
    """Whether points are the nearest thing along their pixels (nothing more than `margin_m` in front).

    Args:
        depth_true_m: (H, W) exact z-depth of the frame.
        uv: (K, 2) pixel positions of the points.
        z_m: (K,) their z-depth.
        margin_m: (K,) how far in front of a point its own surface may lie (the body's half-depth there).

    Returns:
        (K,) True where not occluded (points off the image are False).
    """
    h, w = depth_true_m.shape
    col, row = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h) & np.isfinite(z_m)
    seen = depth_true_m[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)]
    return np.asarray(inside & (seen >= z_m - np.asarray(margin_m) - 0.05))
