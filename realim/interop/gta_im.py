"""GTA-IM (Cao et al. 2020) sequences in and out: the released per-sequence layout <-> robot-less realim sequences.

The released layout of one sequence folder (ZheC/GTA-IM-Dataset, `gen_npz.py`, `gta_utils.py`):

```
NNNNN.jpg          colour, 1920 x 1080
NNNNN.png          depth: 3 x 8-bit (OpenCV BGR order) + a zero byte = little-endian uint32 v; ndc = 50 / v;
                   z-depth = near * far / (near + ndc * (far - near)), metres
NNNNN_id.png       object ids, the same 3 x 8-bit encoding; the person is the id under its joints
info_frames.npz    joints_2d (N, 21, 2) px, joints_3d_cam (N, 21, 3), joints_3d_world (N, 21, 3) m, z up,
                   world2cam_trans (N, 4, 4) row-vector: [p_w, 1] @ M = [p_c, 1], intrinsics (N, 3, 3)
info_frames.pickle per frame a dict: joints by name, cam_pos, cam_rot (deg), cam_near_clip, cam_far_clip (may be
                   missing: 800), cam_field_of_view; realtimeinfo.gz holds the same frames as {"frames": [...]}
```

Importing keeps GTA's world frame as `map` (z up, metres), so joints are carried over exactly. The 21 joints
map onto the 18-joint layout where a joint is the same body point (shoulders, elbows, wrists, hips, knees,
ankles; spine4, GTA's root, is the root); the face joints GTA lacks are NaN and left out of `joints_present`.
The cloud is fused from the depth frames with the person (dilated by a pixel) masked out, voxel-downsampled
by the converters' `VoxelGrid`; the occupancy map is rasterised from it by the converters' `map_from_cloud`,
with the floor height found under the person's feet (GTA's world z is not zero at the floor). Pickles are read
by a restricted unpickler that admits plain containers and numpy arrays only.

`write_gta_im` writes the released layout from arrays (the tests make them with Sim-IM's ray caster).
"""

import gzip
import io
import pickle
import re
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from tqdm import tqdm

from realim.benchmark.splits import by_sequence
from realim.errors import ConvertError, FormatError
from realim.format.dataset import dataset_writer
from realim.format.maps import OccupancyGrid
from realim.format.sequence import HumanTrack, PointCloud, SequenceData, SequenceMeta
from realim.format.skeleton import NUM_JOINTS, ROOT, Joint
from realim.io import atomic_dir, sha256_file, write_npz
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayU8

__all__ = [
    "DEFAULT_FAR_CLIP_M",
    "DEFAULT_NEAR_CLIP_M",
    "GTA_JOINTS",
    "GTA_TO_REALIM",
    "LICENCE",
    "ClipPlanes",
    "GtaFrameImages",
    "GtaFrames",
    "GtaImportParams",
    "GtaImportReport",
    "ImportedSequence",
    "cam_rot_deg",
    "decode_depth",
    "decode_ids",
    "encode_depth",
    "encode_ids",
    "gta_from_realim_joints",
    "import_gta_im",
    "person_mask",
    "read_clip_planes",
    "read_gta_sequence",
    "read_info_npz",
    "realim_from_gta_joints",
    "rotation_of_cam_rot",
    "safe_unpickle",
    "write_gta_im",
]

LICENCE: Final = "CC BY-NC 4.0"
HOMEPAGE: Final = "https://github.com/ZheC/GTA-IM-Dataset"
NPZ_FILE: Final = "info_frames.npz"
PICKLE_FILE: Final = "info_frames.pickle"
REALTIME_FILE: Final = "realtimeinfo.gz"
DEFAULT_FAR_CLIP_M: Final = 800.0  # what GTA-IM's tools assume where a frame records no far clip
DEFAULT_NEAR_CLIP_M: Final = 0.15  # gta_utils' default near clip, for sequences without a pickle
DEPTH_NUMERATOR: Final = 50.0  # ndc = 0.05 * 1000 / v (gta_utils.read_depthmap)

GTA_JOINTS: Final[tuple[str, ...]] = (
    "head", "neck", "right_clavicle", "right_shoulder", "right_elbow", "right_wrist",
    "left_clavicle", "left_shoulder", "left_elbow", "left_wrist",
    "spine0", "spine1", "spine2", "spine3", "spine4",
    "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle",
)  # fmt: skip
NUM_GTA_JOINTS: Final = len(GTA_JOINTS)
GTA_ROOT: Final = GTA_JOINTS.index("spine4")
# GTA joint index -> realim joint: the same body point in both layouts (GTA has no face joints)
GTA_TO_REALIM: Final[dict[int, Joint]] = {
    3: Joint.RIGHT_SHOULDER, 4: Joint.RIGHT_ELBOW, 5: Joint.RIGHT_WRIST,
    7: Joint.LEFT_SHOULDER, 8: Joint.LEFT_ELBOW, 9: Joint.LEFT_WRIST,
    GTA_ROOT: Joint.HIP_CENTER,
    15: Joint.RIGHT_HIP, 16: Joint.RIGHT_KNEE, 17: Joint.RIGHT_ANKLE,
    18: Joint.LEFT_HIP, 19: Joint.LEFT_KNEE, 20: Joint.LEFT_ANKLE,
}  # fmt: skip
JOINTS_PRESENT: Final = tuple(sorted(int(j) for j in GTA_TO_REALIM.values()))

_NAME_BAD: Final = re.compile(r"[^A-Za-z0-9_.-]+")
_CONVENTION_TOL_M: Final = 0.01  # joints_3d_cam must follow from joints_3d_world and world2cam_trans this closely


# --- the released files --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GtaFrames:
    """The arrays of a sequence's `info_frames.npz`.

    Attributes:
        joints_2d: (N, 21, 2) pixel coordinates.
        joints_3d_cam: (N, 21, 3) joints in the camera frame (OpenCV axes), metres.
        joints_3d_world: (N, 21, 3) joints in GTA's world frame (z up), metres.
        world2cam_trans: (N, 4, 4) row-vector world-to-camera matrices: [p_w, 1] @ M = [p_c, 1].
        intrinsics: (N, 3, 3) pinhole matrices.
    """

    joints_2d: NDArrayF64
    joints_3d_cam: NDArrayF64
    joints_3d_world: NDArrayF64
    world2cam_trans: NDArrayF64
    intrinsics: NDArrayF64

    @property
    def n(self) -> int:
        """Number of frames."""
        return int(self.joints_3d_world.shape[0])

    def T_world_cam(self, i: int) -> NDArrayF64:
        """(4, 4) column-vector pose of frame i's camera (OpenCV optical axes) in the world."""
        return np.asarray(np.linalg.inv(self.world2cam_trans[i].T), dtype=np.float64)


_NPZ_SHAPES: Final[dict[str, tuple[int, ...]]] = {
    "joints_2d": (NUM_GTA_JOINTS, 2),
    "joints_3d_cam": (NUM_GTA_JOINTS, 3),
    "joints_3d_world": (NUM_GTA_JOINTS, 3),
    "world2cam_trans": (4, 4),
    "intrinsics": (3, 3),
}


def read_info_npz(path: Path) -> GtaFrames:
    """Read and check `info_frames.npz` (no pickled objects admitted).

    Raises:
        FormatError: missing, unreadable, a key missing, a shape or frame count that disagrees, non-numbers, or
            camera joints that do not follow from the world joints by the row-vector `world2cam_trans`.
    """
    if not path.is_file():
        msg = f"{path}: file is missing; a GTA-IM sequence folder holds info_frames.npz"
        raise FormatError(msg)
    try:
        with path.open("rb") as fh:  # our handle: np.load leaks its own when the zip is broken
            z = np.load(fh, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):
                msg = f"{path}: a single .npy array, not GTA-IM's npz of {', '.join(_NPZ_SHAPES)}"
                raise FormatError(msg)
            missing = [k for k in _NPZ_SHAPES if k not in z.files]
            if missing:
                have = ", ".join(_NPZ_SHAPES)
                msg = f"{path}: key(s) {', '.join(missing)} missing; GTA-IM's info_frames.npz has {have}"
                raise FormatError(msg)
            arrays = {k: np.asarray(z[k]) for k in _NPZ_SHAPES}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        msg = f"{path}: not a readable npz of numeric arrays ({err}); re-download the sequence"
        raise FormatError(msg) from err
    n = arrays["joints_3d_world"].shape[0] if arrays["joints_3d_world"].ndim else 0
    for key, tail in _NPZ_SHAPES.items():
        a = arrays[key]
        if a.shape != (n, *tail) or n == 0:
            msg = f"{path}: '{key}' has shape {a.shape}, expected ({n or 'N > 0'}, {', '.join(map(str, tail))})"
            raise FormatError(msg)
        if not np.issubdtype(a.dtype, np.number):
            msg = f"{path}: '{key}' holds {a.dtype}, expected numbers"
            raise FormatError(msg)
    frames = GtaFrames(**{k: v.astype(np.float64) for k, v in arrays.items()})
    _check_convention(path, frames)
    return frames


def _check_convention(path: Path, f: GtaFrames) -> None:
    """Refuse matrices that are not GTA-IM's row-vector world-to-camera ones (a transposed export, say)."""
    ones = np.ones((*f.joints_3d_world.shape[:2], 1))
    world_h = np.concatenate([f.joints_3d_world, ones], axis=-1)
    row = np.einsum("njk,nkl->njl", world_h, f.world2cam_trans)[..., :3]
    err_m = np.nanmax(np.abs(row - f.joints_3d_cam)) if np.isfinite(row).any() else 0.0
    if err_m > _CONVENTION_TOL_M:
        column = np.einsum("nkl,njl->njk", f.world2cam_trans, world_h)[..., :3]
        hint = (
            "it reads as column-vector (M @ p): transpose world2cam_trans"
            if np.nanmax(np.abs(column - f.joints_3d_cam)) <= _CONVENTION_TOL_M
            else "world2cam_trans and the joints disagree"
        )
        msg = f"{path}: joints_3d_cam differs from [joints_3d_world, 1] @ world2cam_trans by {err_m:.3f} m; {hint}"
        raise FormatError(msg)


# Everything a GTA-IM pickle needs: containers, numbers and numpy arrays (also Python 2 pickles' names).
_SAFE_GLOBALS: Final[frozenset[tuple[str, str]]] = frozenset(
    {
        ("builtins", "dict"), ("builtins", "list"), ("builtins", "tuple"), ("builtins", "set"),
        ("builtins", "frozenset"), ("builtins", "float"), ("builtins", "int"), ("builtins", "complex"),
        ("builtins", "str"), ("builtins", "bytes"), ("builtins", "bool"), ("collections", "OrderedDict"),
        ("copyreg", "_reconstructor"), ("builtins", "object"),  # Python 2 names arrive mapped (fix_imports)
        ("_codecs", "encode"),  # how protocol 2 pickles from Python 3 carry bytes (numpy array buffers)
        *((m, n) for m in ("numpy.core.multiarray", "numpy._core.multiarray") for n in ("_reconstruct", "scalar")),
        *((m, "_frombuffer") for m in ("numpy.core.numeric", "numpy._core.numeric")),  # protocol 5 arrays
        ("numpy", "ndarray"), ("numpy", "dtype"),
    }
)  # fmt: skip


class _SafeUnpickler(pickle.Unpickler):
    """An unpickler that refuses every global outside `_SAFE_GLOBALS` (no code runs from a data file)."""

    def __init__(self, file: io.BytesIO, where: Path) -> None:
        super().__init__(file, encoding="latin1")  # Python 2 pickles of numpy arrays hold latin-1 byte strings
        self.where = where

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _SAFE_GLOBALS:
            return super().find_class(module, name)
        msg = f"{self.where}: the pickle refers to {module}.{name}, which GTA-IM files never hold; refused unread"
        raise FormatError(msg)


def safe_unpickle(path: Path) -> Any:
    """Load a GTA-IM pickle (plain or gzip-compressed) admitting only containers, numbers and numpy arrays.

    Raises:
        FormatError: unreadable, truncated, or referring to any other global.
    """
    try:
        raw = path.read_bytes()
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        return _SafeUnpickler(io.BytesIO(raw), path).load()
    except FormatError:
        raise
    except (OSError, EOFError, pickle.UnpicklingError, ValueError, TypeError, AttributeError, IndexError) as err:
        msg = f"{path}: not a readable pickle ({type(err).__name__}: {err}); re-download the sequence"
        raise FormatError(msg) from err


@dataclass(frozen=True)
class ClipPlanes:
    """Per-frame clip planes of the game camera (the depth PNGs' encoding depends on them).

    Attributes:
        near_m: (N,) near clip distance, metres.
        far_m: (N,) far clip distance, metres.
        source: the file they came from, or "default" when the sequence has none.
        far_defaulted: frames whose far clip was missing (set to `DEFAULT_FAR_CLIP_M`).
    """

    near_m: NDArrayF64
    far_m: NDArrayF64
    source: str
    far_defaulted: int


def read_clip_planes(folder: Path, n: int) -> ClipPlanes:
    """The clip planes of a sequence's n frames: `info_frames.pickle`, else `realtimeinfo.gz`, else defaults.

    Raises:
        FormatError: a pickle that is not GTA-IM's list of frame dicts, holds a different number of frames
            (realtimeinfo.gz may hold more, the frames gen_npz.py dropped, where its clip planes are constant),
            or lacks `cam_near_clip`.
    """
    for name in (PICKLE_FILE, REALTIME_FILE):
        path = folder / name
        if not path.is_file():
            continue
        obj = safe_unpickle(path)
        frames = obj.get("frames") if isinstance(obj, dict) else obj
        if not isinstance(frames, list) or not all(isinstance(f, dict) for f in frames):
            msg = f"{path}: expected a list of per-frame dicts (or {{'frames': [...]}}), got {type(obj).__name__}"
            raise FormatError(msg)
        try:
            near = np.array([float(f["cam_near_clip"]) for f in frames])
            far = np.array([float(f.get("cam_far_clip", DEFAULT_FAR_CLIP_M)) for f in frames])
        except (KeyError, TypeError, ValueError) as err:
            msg = f"{path}: a frame lacks a numeric cam_near_clip / cam_far_clip ({err})"
            raise FormatError(msg) from err
        if not (np.all(near > 0) and np.all(far > near)):
            msg = f"{path}: clip planes must satisfy 0 < near < far"
            raise FormatError(msg)
        missing_far = sum("cam_far_clip" not in f for f in frames)
        if len(frames) == n:
            return ClipPlanes(near, far, name, missing_far)
        # realtimeinfo.gz lists every recorded frame, the npz only those whose images were kept (gen_npz.py),
        # and the renaming lost which: constant planes still apply, varying ones cannot be assigned
        if name == REALTIME_FILE and np.ptp(near) == 0 and np.ptp(far) == 0:
            return ClipPlanes(np.full(n, near[0]), np.full(n, far[0]), name, n if missing_far else 0)
        msg = f"{path}: {len(frames)} frames, but info_frames.npz has {n}; the files are of different sequences"
        raise FormatError(msg)
    return ClipPlanes(np.full(n, DEFAULT_NEAR_CLIP_M), np.full(n, DEFAULT_FAR_CLIP_M), "default", n)


# --- the 3 x 8-bit image encodings ---------------------------------------------------------------------------


def _bgr_to_uint32(bgr: NDArrayU8) -> np.ndarray:
    """(H, W, 3) uint8 in OpenCV's BGR order -> (H, W) uint32 = B + 256 G + 65536 R (GTA-IM's byte order)."""
    b = bgr.astype(np.uint32)
    return b[..., 0] | (b[..., 1] << 8) | (b[..., 2] << 16)


def _uint32_to_bgr(v: np.ndarray) -> NDArrayU8:
    """The inverse of `_bgr_to_uint32` (values below 2^24)."""
    v = v.astype(np.uint32)
    return np.stack([v & 0xFF, (v >> 8) & 0xFF, (v >> 16) & 0xFF], axis=-1).astype(np.uint8)


def decode_depth(bgr: NDArrayU8, near_m: float, far_m: float) -> NDArrayF32:
    """A GTA-IM depth PNG (as cv2.imread gives it) -> (H, W) float32 z-depth, metres; 0 where v is 0."""
    v = _bgr_to_uint32(bgr).astype(np.float64)
    with np.errstate(divide="ignore"):
        ndc = DEPTH_NUMERATOR / v
        depth = near_m * far_m / (near_m + ndc * (far_m - near_m))
    return np.where(v > 0, depth, 0.0).astype(np.float32)


def encode_depth(depth_m: NDArrayF32, near_m: float, far_m: float) -> NDArrayU8:
    """(H, W) z-depth, metres (inf or 0 for nothing) -> the BGR bytes of a GTA-IM depth PNG.

    v is rounded to an integer; depth is close to near * v / 50 well inside the far clip, so the depth read
    back is off by at most near / 100 (1.5 mm with GTA's near clip of 0.15 m).
    """
    z = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(z) & (z > 0)
    zc = np.where(valid, np.clip(z, near_m, far_m), far_m)
    ndc = (near_m * far_m / zc - near_m) / (far_m - near_m)
    with np.errstate(divide="ignore"):
        v = np.rint(DEPTH_NUMERATOR / np.maximum(ndc, DEPTH_NUMERATOR / 0xFFFFFF))
    return _uint32_to_bgr(np.where(valid, v, 0))


def decode_ids(bgr: NDArrayU8) -> np.ndarray:
    """A GTA-IM `_id.png` (as cv2.imread gives it) -> (H, W) uint32 object ids."""
    return _bgr_to_uint32(bgr)


def encode_ids(ids: np.ndarray) -> NDArrayU8:
    """(H, W) uint32 object ids (below 2^24) -> the BGR bytes of a GTA-IM `_id.png`."""
    return _uint32_to_bgr(ids)


# --- joints --------------------------------------------------------------------------------------------------


def realim_from_gta_joints(joints_gta: NDArrayF64) -> NDArrayF32:
    """(N, 21, 3) GTA-IM joints -> (N, 18, 3) float32 realim joints, NaN for the joints GTA does not have."""
    out = np.full((joints_gta.shape[0], NUM_JOINTS, 3), np.nan, dtype=np.float32)
    for g, r in GTA_TO_REALIM.items():
        out[:, r] = joints_gta[:, g]
    return out


def gta_from_realim_joints(joints: NDArrayF64) -> NDArrayF64:
    """(N, 18, 3) realim joints -> (N, 21, 3) GTA-IM joints (the writer's side).

    The joints both layouts share are copied; GTA's others are placed on the body: neck at the shoulders' mean,
    clavicles halfway between neck and shoulder, head above the neck by the face joints' mean offset, spine0-3
    evenly from the neck down to the root (spine4).
    """
    j = np.asarray(joints, dtype=np.float64)
    out = np.zeros((j.shape[0], NUM_GTA_JOINTS, 3))
    for g, r in GTA_TO_REALIM.items():
        out[:, g] = j[:, r]
    neck = 0.5 * (j[:, Joint.LEFT_SHOULDER] + j[:, Joint.RIGHT_SHOULDER])
    out[:, 1] = neck
    out[:, 2] = 0.5 * (neck + j[:, Joint.RIGHT_SHOULDER])
    out[:, 6] = 0.5 * (neck + j[:, Joint.LEFT_SHOULDER])
    out[:, 0] = np.nanmean(j[:, : Joint.LEFT_SHOULDER], axis=1)
    for k in range(4):  # spine0 just below the neck, spine3 just above the root
        w = (k + 1) / 5.0
        out[:, 10 + k] = (1 - w) * neck + w * j[:, ROOT]
    return out


# --- import --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GtaImportParams:
    """How GTA-IM sequences are imported.

    Attributes:
        rate_hz: frame rate of the sequence (GTA-IM-F30 is 30 fps; the npz stores no stamps).
        start_s: stamp of the first frame, seconds.
        frame_step: fuse every n-th depth frame into the cloud (CA fuses every 10th).
        decimation: take every n-th depth pixel.
        max_depth_m: farthest depth used (CA keeps 10 m).
        voxel_m: voxel edge of the cloud.
        min_points: voxels with fewer depth points are dropped as isolated noise.
        cell_m: occupancy map cell.
        floor_band_m: points up to this far above the floor are floor.
        obstacle_top_m: points higher than this above the floor (ceilings, lamps) are left out of the map.
    """

    rate_hz: float = 30.0
    start_s: float = 0.0
    frame_step: int = 10
    decimation: int = 2
    max_depth_m: float = 10.0
    voxel_m: float = 0.05
    min_points: int = 1
    cell_m: float = 0.1
    floor_band_m: float = 0.1
    obstacle_top_m: float = 1.8


@dataclass(frozen=True)
class GtaImportReport:
    """What an import made.

    Attributes:
        path: the dataset written.
        sequences: sequences written.
        frames: joint frames, over all sequences.
        depth_frames: depth frames fused into the clouds, over all sequences.
    """

    path: Path
    sequences: int
    frames: int
    depth_frames: int


def _name(text: str) -> str:
    return _NAME_BAD.sub("_", text).strip("_.-") or "gta"


def _read_image(path: Path) -> NDArrayU8:
    import cv2  # slow import, kept off the CLI's start-up path

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        msg = f"{path}: not a readable image; re-download the sequence"
        raise FormatError(msg)
    return np.asarray(img, dtype=np.uint8)


_JOINT_SEEN_M: Final = 0.3  # a joint is seen where the depth at its pixel is this close to its own depth


def person_mask(ids: np.ndarray, joints_2d: NDArrayF64, joints_z_m: NDArrayF64, depth_m: NDArrayF32) -> NDArrayBool:
    """(H, W) mask of the person: the id seen most at the pixels of its visible joints, dilated by one pixel.

    Only joints whose pixel's depth is their own camera-frame depth count, so a person behind a wall does not
    mask the wall (the released tools read the id under the head, whatever covers it).

    Args:
        ids: (H, W) object ids.
        joints_2d: (21, 2) the joints' pixels.
        joints_z_m: (21,) the joints' camera-frame z, metres.
        depth_m: (H, W) the decoded depth, metres.

    Returns:
        The mask; empty when no joint is seen.
    """
    import cv2

    h, w = ids.shape
    uv = np.rint(joints_2d).astype(np.int64)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h) & (joints_z_m > 0)
    u, v = uv[inside, 0], uv[inside, 1]
    seen = np.abs(depth_m[v, u] - joints_z_m[inside]) < _JOINT_SEEN_M
    if not seen.any():
        return np.zeros((h, w), dtype=bool)
    values, counts = np.unique(ids[v[seen], u[seen]], return_counts=True)
    mask = (ids == values[np.argmax(counts)]).astype(np.uint8)
    return np.asarray(cv2.dilate(mask, np.ones((3, 3), np.uint8)), dtype=bool)  # id edges are antialiased


def _depth_frames(
    folder: Path, frames: GtaFrames, clips: ClipPlanes, p: GtaImportParams
) -> Iterator[tuple[NDArrayF64, NDArrayF32, NDArrayU8 | None, Any]]:
    """The depth frames that exist (every `frame_step`-th), person masked out, as the converters' cloud wants."""
    from realim.raw.rtabmap.codecs import Calibration

    for i in range(0, frames.n, p.frame_step):
        png = folder / f"{i:05d}.png"
        if not png.is_file():
            continue
        depth_m = decode_depth(_read_image(png), float(clips.near_m[i]), float(clips.far_m[i]))
        id_png = folder / f"{i:05d}_id.png"
        if id_png.is_file():
            ids = decode_ids(_read_image(id_png))
            depth_m[person_mask(ids, frames.joints_2d[i], frames.joints_3d_cam[i, :, 2], depth_m)] = 0.0
        jpg = folder / f"{i:05d}.jpg"
        rgb = _read_image(jpg)[..., ::-1] if jpg.is_file() else None
        h, w = depth_m.shape
        cal = Calibration(width=w, height=h, K=frames.intrinsics[i], D=np.zeros(5), T_base_optical=np.eye(4))
        yield frames.T_world_cam(i), depth_m, rgb, cal


def floor_height_m(cloud: PointCloud, joints_world: NDArrayF32, radius_m: float = 0.6) -> float:
    """GTA's world z of the floor: the median height of cloud points near the person's feet and below them.

    Raises:
        ConvertError: no cloud point lies under the person's path.
    """
    ankles = joints_world[:, [Joint.LEFT_ANKLE, Joint.RIGHT_ANKLE]].reshape(-1, 3)
    ankles = ankles[np.isfinite(ankles).all(axis=1)]
    pts = cloud.points_map
    low = pts[:, 2] < (np.min(ankles[:, 2]) if ankles.size else np.inf)
    near = np.zeros(len(pts), dtype=bool)
    for xy in ankles[:: max(1, len(ankles) // 200), :2]:  # a few hundred samples of the path suffice
        near |= np.sum((pts[:, :2] - xy) ** 2, axis=1) < radius_m**2
    under = pts[low & near, 2]
    if under.size == 0:
        msg = "no depth point lies under the person's feet to find the floor; the depth frames miss the floor"
        raise ConvertError(msg)
    return float(np.median(under))


def _clip_warnings(clips: ClipPlanes) -> list[str]:
    """What the report says about clip planes the files did not give."""
    if clips.source == "default":
        return [
            f"no {PICKLE_FILE} or {REALTIME_FILE}: near {DEFAULT_NEAR_CLIP_M} m, far {DEFAULT_FAR_CLIP_M:g} m assumed"
        ]
    if clips.far_defaulted:
        return [
            f"{clips.far_defaulted} frame(s) without cam_far_clip in {clips.source}: {DEFAULT_FAR_CLIP_M:g} m assumed"
        ]
    return []


@dataclass(frozen=True)
class ImportedSequence:
    """One imported sequence and how many depth frames its cloud was fused from."""

    seq: SequenceData
    depth_frames: int


def read_gta_sequence(
    folder: Path, p: GtaImportParams = GtaImportParams(), *, progress: bool = False
) -> ImportedSequence:
    """One GTA-IM sequence folder -> a robot-less realim sequence (joints, the fused cloud, the map from it).

    Args:
        folder: the sequence folder.
        p: import settings.
        progress: show a tqdm bar over the depth frames (thousands in a released sequence).

    Raises:
        FormatError: a malformed or missing file.
        ConvertError: no depth frame gives a point, or none shows the floor under the person.
    """
    from realim.converters.environment import CloudParams, keyframe_cloud, map_from_cloud
    from realim.raw.rtabmap.grid import GridParams

    frames = read_info_npz(folder / NPZ_FILE)
    clips = read_clip_planes(folder, frames.n)
    joints = realim_from_gta_joints(frames.joints_3d_world)
    used: list[int] = []

    def counted() -> Iterator[tuple[NDArrayF64, NDArrayF32, NDArrayU8 | None, Any]]:
        for item in tqdm(
            _depth_frames(folder, frames, clips, p), desc=folder.name, unit="depth frame",
            total=len(range(0, frames.n, p.frame_step)), disable=not progress, dynamic_ncols=True,
        ):  # fmt: skip
            used.append(1)
            yield item

    cloud_p = CloudParams(
        decimation=p.decimation, max_depth_m=p.max_depth_m, voxel_m=p.voxel_m, min_points=p.min_points
    )
    try:
        cloud = keyframe_cloud(counted(), cloud_p)
    except ConvertError as err:
        msg = f"{folder}: no depth frame (NNNNN.png every {p.frame_step} frames) gave a point: {err}"
        raise ConvertError(msg) from err
    floor_z = floor_height_m(cloud, joints)
    grid_p = GridParams(
        cell_m=p.cell_m, ground_max_m=floor_z + p.floor_band_m, obstacle_max_m=floor_z + p.obstacle_top_m
    )
    grid: OccupancyGrid = map_from_cloud(cloud, grid_p)
    present = np.isfinite(joints).all(axis=2)
    files = [folder / n for n in (NPZ_FILE, PICKLE_FILE, REALTIME_FILE) if (folder / n).is_file()]
    source = {
        "kind": "gta-im",
        "licence": LICENCE,
        "homepage": HOMEPAGE,
        "citation": "Cao et al., Long-term Human Motion Prediction with Scene Context, ECCV 2020",
        "sequence": folder.name,
        "files": [{"name": f.name, "sha256": sha256_file(f), "bytes": f.stat().st_size} for f in files],
    }
    report = {
        "dropped_frames": {},
        "track_coverage": 1.0,
        "warnings": _clip_warnings(clips),
        "import": {
            "kind": "gta-im",
            "source_frames": frames.n,
            "gta_im": {
                "depth_frames": len(used),
                "clip_planes": clips.source,
                "floor_z_m": round(floor_z, 4),
                "rate_hz": p.rate_hz,
                "cloud_points": int(cloud.points_map.shape[0]),
                "root": "spine4",
            },
        },
    }
    meta = SequenceMeta(
        id=_name(folder.name),
        building=_name(folder.name),
        actor="gta",
        rig="gta-im",
        joints_present=JOINTS_PRESENT,
        source=source,
        report=report,
        description=f"GTA-IM sequence {folder.name} ({LICENCE})",
    )
    human = HumanTrack(
        t=p.start_s + np.arange(frames.n, dtype=np.float64) / p.rate_hz,
        joints_map=joints,
        conf=np.asarray(present, dtype=np.float32),
        interpolated=np.zeros(frames.n, dtype=bool),
    )
    return ImportedSequence(SequenceData(meta=meta, human=human, robot=None, grid=grid, cloud=cloud), len(used))


def import_gta_im(
    folders: Sequence[Path], out: Path, p: GtaImportParams = GtaImportParams(), *, progress: bool = False
) -> GtaImportReport:
    """Import GTA-IM sequence folders into a new dataset at `out` (one sequence per folder, a seeded split).

    The npz and pickles of every folder are checked before any depth is decoded; the dataset is built aside
    and renamed into place, so a refusal leaves nothing at `out`.

    Raises:
        FormatError: a malformed or missing file (one line: which file, what, the fix).
        ConvertError: a folder whose depth gives no cloud or no floor.
        OutputExistsError: `out` exists.
    """
    for folder in folders:  # cheap checks first: a bad file late in the list refuses before any work
        read_clip_planes(folder, read_info_npz(folder / NPZ_FILE).n)
    ids = [_name(f.name) for f in folders]
    if len(set(ids)) != len(ids):
        msg = f"two sequence folders share a name ({', '.join(sorted({i for i in ids if ids.count(i) > 1}))})"
        raise FormatError(msg)
    frames = depth_frames = 0
    provenance = {"kind": "gta-im", "licence": LICENCE, "homepage": HOMEPAGE, "sequences": [f.name for f in folders]}
    with dataset_writer(
        out, name="gta-im", description=f"{len(folders)} GTA-IM sequence(s) ({LICENCE})", source=provenance
    ) as builder:
        for folder in folders:
            imported = read_gta_sequence(folder, p, progress=progress)
            builder.add(imported.seq)
            frames += imported.seq.human.t.size
            depth_frames += imported.depth_frames
        builder.add_split(by_sequence(ids))
    return GtaImportReport(path=out, sequences=len(folders), frames=frames, depth_frames=depth_frames)


# --- writer ---------------------------------------------------------------------------------------------------

_RX_HALF_PI: Final = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # Rx(pi / 2)


def cam_rot_deg(R_world_cam: NDArrayF64) -> NDArrayF64:
    """GTA's `cam_rot` (x, y, z degrees) of a camera rotation (OpenCV axes in the world).

    `gen_npz.py` builds R_world_cam = Rz(z) Ry(y) Rx(x) Rx(pi/2)^T from it; this inverts that.
    """
    R = R_world_cam @ _RX_HALF_PI
    y = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    return np.asarray(np.degrees([np.arctan2(R[2, 1], R[2, 2]), y, np.arctan2(R[1, 0], R[0, 0])]), dtype=np.float64)


def rotation_of_cam_rot(cam_rot_deg_xyz: NDArrayF64) -> NDArrayF64:
    """R_world_cam from GTA's `cam_rot` (degrees), as `gen_npz.py` computes it: Rz Ry Rx, then Rx(pi/2)^T."""
    x, y, z = np.radians(np.asarray(cam_rot_deg_xyz, dtype=np.float64))
    cx, sx, cy, sy, cz, sz = np.cos(x), np.sin(x), np.cos(y), np.sin(y), np.cos(z), np.sin(z)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    Ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(Rz @ Ry @ Rx @ _RX_HALF_PI.T, dtype=np.float64)


@dataclass(frozen=True)
class GtaFrameImages:
    """One frame's images, as the released files hold them.

    Attributes:
        rgb: (H, W, 3) uint8 colour.
        depth_m: (H, W) float32 z-depth, metres (inf or 0 where nothing was hit).
        ids: (H, W) uint32 object ids (the person's id under its joints).
    """

    rgb: NDArrayU8
    depth_m: NDArrayF32
    ids: np.ndarray


def write_gta_im(
    out: Path,
    joints_world: NDArrayF64,
    T_world_cam: NDArrayF64,
    K: NDArrayF64,
    images: Callable[[int], GtaFrameImages | None],
    *,
    near_m: float = DEFAULT_NEAR_CLIP_M,
    far_m: float | None = DEFAULT_FAR_CLIP_M,
    fov_deg: float | None = None,
) -> Path:
    """Write one sequence in GTA-IM's released layout (what `gen_npz.py` makes), from realim joints.

    Args:
        out: the new sequence folder (never overwritten; written aside, then renamed).
        joints_world: (N, 18, 3) realim joints in the world, metres (z up).
        T_world_cam: (N, 4, 4) column-vector camera poses (OpenCV optical axes) in the world.
        K: (3, 3) intrinsics of every frame.
        images: frame index -> its images, or None for a frame without image files.
        near_m: the near clip of every frame, metres.
        far_m: the far clip, or None to leave `cam_far_clip` out of the pickle (the importer assumes 800 m).
        fov_deg: the vertical field of view recorded in the pickle (default: from K and the image height 2 cy).

    Returns:
        `out`.
    """
    import cv2

    n = joints_world.shape[0]
    gta = gta_from_realim_joints(joints_world)
    world2cam = np.linalg.inv(T_world_cam).transpose(0, 2, 1)  # row-vector: [p_w, 1] @ M = [p_c, 1]
    world_h = np.concatenate([gta, np.ones((n, NUM_GTA_JOINTS, 1))], axis=-1)
    cam = np.einsum("njk,nkl->njl", world_h, world2cam)[..., :3]
    uvw = np.einsum("kl,njl->njk", K, cam)
    joints_2d = uvw[..., :2] / uvw[..., 2:]
    fov = fov_deg if fov_deg is not None else float(np.degrees(2 * np.arctan(K[1, 2] / K[1, 1])))
    far = DEFAULT_FAR_CLIP_M if far_m is None else far_m
    with atomic_dir(out) as tmp:
        write_npz(
            tmp / NPZ_FILE,
            {
                "joints_2d": joints_2d,
                "joints_3d_cam": cam,
                "joints_3d_world": gta,
                "world2cam_trans": world2cam,
                "intrinsics": np.repeat(K[None].astype(np.float64), n, axis=0),
            },
            compress=False,
        )
        info: list[dict[str, Any]] = []
        for i in range(n):
            frame: dict[str, Any] = {name: gta[i, k].tolist() for k, name in enumerate(GTA_JOINTS)}
            frame.update(
                cam_pos=T_world_cam[i, :3, 3].tolist(),
                cam_rot=cam_rot_deg(T_world_cam[i, :3, :3]).tolist(),
                cam_near_clip=near_m,
                cam_field_of_view=fov,
            )
            if far_m is not None:
                frame["cam_far_clip"] = far_m
            info.append(frame)
            img = images(i)
            if img is None:
                continue
            cv2.imwrite(str(tmp / f"{i:05d}.jpg"), np.ascontiguousarray(img.rgb[..., ::-1]))
            cv2.imwrite(str(tmp / f"{i:05d}.png"), encode_depth(img.depth_m, near_m, far))
            cv2.imwrite(str(tmp / f"{i:05d}_id.png"), encode_ids(img.ids))
        (tmp / PICKLE_FILE).write_bytes(pickle.dumps(info, protocol=2))
    return out
