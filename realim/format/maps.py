"""2D occupancy grids in the ROS map_server convention (map.yaml + map.pgm)."""

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, cast

import numpy as np
import yaml

from realim.errors import FormatError
from realim.typing import NDArrayBool, NDArrayF64, NDArrayFloat, NDArrayI8, NDArrayInt

__all__ = [
    "FREE",
    "FREE_THRESH",
    "OCCUPIED",
    "OCCUPIED_THRESH",
    "PGM_FREE",
    "PGM_OCCUPIED",
    "PGM_UNKNOWN",
    "UNKNOWN",
    "OccupancyGrid",
    "read_map",
    "read_map_yaml",
    "read_pgm",
    "write_map",
]

FREE: Final = 0
OCCUPIED: Final = 100
UNKNOWN: Final = -1

# map_saver's trinary output levels and the thresholds it writes into the yaml.
PGM_OCCUPIED: Final = 0
PGM_FREE: Final = 254
PGM_UNKNOWN: Final = 205
OCCUPIED_THRESH: Final = 0.65
FREE_THRESH: Final = 0.196


@dataclass(frozen=True)
class OccupancyGrid:
    """A 2D occupancy grid on the floor plane of `map`.

    Attributes:
        data: (H, W) int8, -1 unknown, 0 free, 100 occupied (values between are probabilities in percent).
            Row r covers y in [origin_y + r*res, origin_y + (r+1)*res): bottom row first, like ROS
            `nav_msgs/OccupancyGrid.data`; images are flipped on write.
        resolution_m: cell edge, metres.
        origin_xy_m: map-frame position of the outer corner of cell (0, 0), metres.
    """

    data: NDArrayI8
    resolution_m: float
    origin_xy_m: tuple[float, float]
    _clearance_cache: dict[str, NDArrayF64] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.data.ndim != 2 or self.data.dtype != np.int8:
            msg = f"occupancy data must be a 2D int8 array, got {self.data.dtype} {self.data.shape}"
            raise ValueError(msg)
        if not (self.resolution_m > 0 and math.isfinite(self.resolution_m)):
            msg = f"occupancy resolution must be positive, got {self.resolution_m!r}"
            raise ValueError(msg)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) in cells."""
        return (int(self.data.shape[0]), int(self.data.shape[1]))

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid, metres."""
        x0, y0 = self.origin_xy_m
        h, w = self.shape
        return (x0, x0 + w * self.resolution_m, y0, y0 + h * self.resolution_m)

    @property
    def free(self) -> NDArrayBool:
        """(H, W) True where the cell is known free."""
        return (self.data >= 0) & (self.data < OCCUPIED_THRESH * 100)

    @property
    def occupied(self) -> NDArrayBool:
        """(H, W) True where the cell is occupied."""
        return self.data >= OCCUPIED_THRESH * 100

    def cell_of(self, xy_m: NDArrayFloat) -> NDArrayInt:
        """(row, col) indices of the cells holding points; may fall outside the grid.

        Args:
            xy_m: (..., 2) points in `map`, metres.

        Returns:
            (..., 2) int64 (row, col).
        """
        xy = np.asarray(xy_m, dtype=np.float64)
        col = np.floor((xy[..., 0] - self.origin_xy_m[0]) / self.resolution_m)
        row = np.floor((xy[..., 1] - self.origin_xy_m[1]) / self.resolution_m)
        return np.stack([row, col], axis=-1).astype(np.int64)

    def cell_centers(self, rc: NDArrayInt) -> NDArrayF64:
        """Map-frame (x, y) of cell centres, (..., 2) (row, col) -> (..., 2) metres."""
        rc = np.asarray(rc)
        x = self.origin_xy_m[0] + (rc[..., 1] + 0.5) * self.resolution_m
        y = self.origin_xy_m[1] + (rc[..., 0] + 0.5) * self.resolution_m
        return np.stack([x, y], axis=-1)

    def inside(self, rc: NDArrayInt) -> NDArrayBool:
        """(...,) True where (row, col) indices lie on the grid."""
        rc = np.asarray(rc)
        h, w = self.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)

    def value_at(self, xy_m: NDArrayFloat) -> NDArrayI8:
        """Cell values at points, (..., 2) metres -> (...,) int8; unknown (-1) off the grid."""
        rc = self.cell_of(xy_m)
        ok = self.inside(rc)
        out = np.full(rc.shape[:-1], UNKNOWN, dtype=np.int8)
        out[ok] = self.data[rc[ok][:, 0], rc[ok][:, 1]]
        return out

    def occupied_at(self, xy_m: NDArrayFloat) -> NDArrayBool:
        """(...,) True where points (..., 2) in `map`, metres, fall on occupied cells (never off the grid)."""
        xy = np.asarray(xy_m)
        h, w = self.shape
        col = np.floor((xy[..., 0] - self.origin_xy_m[0]) / self.resolution_m).astype(np.int64)
        row = np.floor((xy[..., 1] - self.origin_xy_m[1]) / self.resolution_m).astype(np.int64)
        ok = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        return self.occupied.ravel()[np.where(ok, row * w + col, 0)] & ok

    def clearance_field(self) -> NDArrayF64:
        """(H, W) distance from each cell centre to the nearest cell that is not free, metres (cached)."""
        if "free" not in self._clearance_cache:
            from scipy import ndimage  # 0.15 s to import; scoring and reading maps do not need it

            padded = np.pad(self.free, 1, constant_values=False)  # off the grid counts as blocked
            dist = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
            # The edt counts cell centres; the blocked region starts half a cell before the blocked centre.
            self._clearance_cache["free"] = np.maximum(dist - 0.5, 0.0) * self.resolution_m
        return self._clearance_cache["free"]

    def clearance_at(self, xy_m: NDArrayFloat) -> NDArrayF64:
        """Clearance to the nearest non-free cell at points, (..., 2) metres -> (...,) metres; 0 off the grid."""
        rc = self.cell_of(xy_m)
        ok = self.inside(rc)
        out = np.zeros(rc.shape[:-1])
        out[ok] = self.clearance_field()[rc[ok][:, 0], rc[ok][:, 1]]
        return out


def write_map(grid: OccupancyGrid, yaml_path: Path, *, image_name: str | None = None) -> None:
    """Write a grid as map_server yaml + binary PGM (trinary levels, as map_saver writes them).

    Args:
        grid: the grid.
        yaml_path: path of the .yaml; the .pgm goes beside it.
        image_name: PGM file name, default the yaml's stem + ".pgm".
    """
    image_name = image_name or yaml_path.with_suffix(".pgm").name
    pixels = np.full(grid.data.shape, PGM_UNKNOWN, dtype=np.uint8)
    pixels[grid.occupied] = PGM_OCCUPIED
    pixels[grid.free] = PGM_FREE
    h, w = grid.shape
    header = f"P5\n# CREATOR: realim {grid.resolution_m:.3f} m/pix\n{w} {h}\n255\n".encode("ascii")
    (yaml_path.parent / image_name).write_bytes(header + np.flipud(pixels).tobytes())
    meta = {
        "image": image_name,
        "mode": "trinary",
        "resolution": float(grid.resolution_m),
        "origin": [float(grid.origin_xy_m[0]), float(grid.origin_xy_m[1]), 0.0],
        "negate": 0,
        "occupied_thresh": OCCUPIED_THRESH,
        "free_thresh": FREE_THRESH,
    }
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False), encoding="utf-8")


_PGM_TOKEN = re.compile(rb"(?:\s|#[^\n]*\n)*(\S+)")


def read_pgm(path: Path) -> np.ndarray:
    """Read a binary (P5) 8-bit PGM as an (H, W) uint8 image, top row first.

    Raises:
        FormatError: missing, not a P5 PGM, 16-bit, or truncated.
    """
    try:
        raw = path.read_bytes()
    except FileNotFoundError as err:
        msg = f"{path}: file is missing"
        raise FormatError(msg) from err
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        m = _PGM_TOKEN.match(raw, pos)
        if m is None:
            msg = f"{path}: PGM header is incomplete"
            raise FormatError(msg)
        tokens.append(m.group(1))
        pos = m.end()
    if tokens[0] != b"P5":
        msg = f"{path}: not a binary PGM (magic {tokens[0][:8]!r}, expected b'P5')"
        raise FormatError(msg)
    try:
        w, h, maxval = (int(tok) for tok in tokens[1:])
    except ValueError as err:
        msg = f"{path}: PGM header has a non-integer size or maxval"
        raise FormatError(msg) from err
    if maxval != 255 or w <= 0 or h <= 0:
        msg = f"{path}: PGM must be 8-bit (maxval 255) with a positive size, got {w}x{h} maxval {maxval}"
        raise FormatError(msg)
    body = raw[pos + 1 :]  # one whitespace byte ends the header
    if len(body) < w * h:
        msg = f"{path}: PGM pixel data is truncated ({len(body)} of {w * h} bytes)"
        raise FormatError(msg)
    return np.frombuffer(body[: w * h], dtype=np.uint8).reshape(h, w)


def read_map_yaml(yaml_path: Path) -> dict[str, object]:
    """Parse a map_server yaml and check its fields.

    Raises:
        FormatError: missing, not YAML, or a field is missing or out of range.
    """
    try:
        meta = yaml.safe_load(yaml_path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        msg = f"{yaml_path}: file is missing"
        raise FormatError(msg) from err
    except yaml.YAMLError as err:
        msg = f"{yaml_path}: not valid YAML ({str(err).splitlines()[0]})"
        raise FormatError(msg) from err
    if not isinstance(meta, dict):
        msg = f"{yaml_path}: expected a mapping of map_server fields"
        raise FormatError(msg)
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            msg = f"{yaml_path}: field '{key}' is missing"
            raise FormatError(msg)
    res = meta["resolution"]
    if not isinstance(res, int | float) or not res > 0:
        msg = f"{yaml_path}: field 'resolution' must be a positive number, got {res!r}"
        raise FormatError(msg)
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) == 3 and all(isinstance(v, int | float) for v in origin)):
        msg = f"{yaml_path}: field 'origin' must be [x, y, yaw], got {origin!r}"
        raise FormatError(msg)
    if origin[2] != 0:
        msg = f"{yaml_path}: field 'origin' has yaw {origin[2]}; realim reads axis-aligned maps only"
        raise FormatError(msg)
    return meta


def read_map(yaml_path: Path) -> OccupancyGrid:
    """Read a map_server yaml + PGM into a grid (the map_server trinary/threshold interpretation).

    Raises:
        FormatError: either file is missing or malformed.
    """
    meta = read_map_yaml(yaml_path)
    pixels = read_pgm(yaml_path.parent / str(meta["image"]))
    negate = int(meta.get("negate", 0))  # type: ignore[call-overload]
    occ_t = float(meta.get("occupied_thresh", OCCUPIED_THRESH))  # type: ignore[arg-type]
    free_t = float(meta.get("free_thresh", FREE_THRESH))  # type: ignore[arg-type]
    levels = np.arange(256) / 255.0
    p = levels if negate else 1.0 - levels  # map_server's occupancy probability of each pixel value
    lut = np.where(p > occ_t, OCCUPIED, np.where(p < free_t, FREE, UNKNOWN)).astype(np.int8)
    data = lut[pixels]
    origin = cast("list[float]", meta["origin"])  # checked by read_map_yaml
    return OccupancyGrid(
        data=np.ascontiguousarray(np.flipud(data)),
        resolution_m=float(meta["resolution"]),  # type: ignore[arg-type]
        origin_xy_m=(float(origin[0]), float(origin[1])),
    )
