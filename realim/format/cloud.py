"""Environment point clouds: the record and its binary PLY file (float32 x, y, z in `map`, uchar red, green, blue)."""

from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from realim.errors import FormatError
from realim.typing import NDArrayF32, NDArrayU8

__all__ = ["PointCloud", "read_cloud", "write_cloud"]


@dataclass(frozen=True)
class PointCloud:
    """Environment point cloud.

    Attributes:
        points_map: (P, 3) float32 points in `map`, metres.
        colors: (P, 3) uint8 RGB.
    """

    points_map: NDArrayF32
    colors: NDArrayU8


def write_cloud(path: Path, cloud: PointCloud) -> None:
    """Write a coloured cloud as binary PLY (float32 xyz, uint8 rgb)."""
    import open3d as o3d  # slow import, kept off the CLI's start-up path

    pcd = o3d.t.geometry.PointCloud()
    pcd.point.positions = o3d.core.Tensor.from_numpy(np.ascontiguousarray(cloud.points_map, dtype=np.float32))
    pcd.point.colors = o3d.core.Tensor.from_numpy(np.ascontiguousarray(cloud.colors, dtype=np.uint8))
    if not o3d.t.io.write_point_cloud(path, pcd, write_ascii=False):
        msg = f"{path}: open3d could not write the point cloud"
        raise FormatError(msg)


# The layout write_cloud produces: one vertex element of float x, y, z and uchar red, green, blue.
_CANONICAL_PLY_PROPERTIES: Final = tuple(f"property float {c}" for c in "xyz") + tuple(
    f"property uchar {c}" for c in ("red", "green", "blue")
)
_CANONICAL_PLY_VERTEX: Final = np.dtype([("xyz", "<f4", (3,)), ("rgb", "u1", (3,))])


def _read_canonical_ply(raw: bytes) -> PointCloud | None:
    """The cloud of a PLY in the canonical binary layout, read with numpy; None for any other layout.

    open3d takes most of a second to import; viewers and scorers read clouds on their start-up path.
    """
    end = raw.find(b"end_header\n")
    if end < 0:
        return None
    lines = [line.strip() for line in raw[:end].decode("ascii", "replace").splitlines()]
    elements = [line.split() for line in lines if line.startswith("element")]
    properties = tuple(line for line in lines if line.startswith("property"))
    if (
        "format binary_little_endian 1.0" not in lines
        or len(elements) != 1
        or elements[0][:2] != ["element", "vertex"]
        or properties != _CANONICAL_PLY_PROPERTIES
    ):
        return None
    count = int(elements[0][2]) if len(elements[0]) == 3 and elements[0][2].isdigit() else -1
    start = end + len(b"end_header\n")
    if count < 0 or len(raw) - start < count * _CANONICAL_PLY_VERTEX.itemsize:
        return None  # malformed or truncated: open3d's reader reports it
    vertices = np.frombuffer(raw, dtype=_CANONICAL_PLY_VERTEX, count=count, offset=start)
    return PointCloud(points_map=vertices["xyz"].copy(), colors=vertices["rgb"].copy())


def read_cloud(path: Path) -> PointCloud:
    """Read a PLY point cloud with colours (the canonical layout with numpy, any other with open3d).

    Raises:
        FormatError: missing, unreadable, or without float xyz.
    """
    if not path.is_file():
        msg = f"{path}: file is missing"
        raise FormatError(msg)
    raw = path.read_bytes()
    if raw[:3] != b"ply":
        msg = f"{path}: not a PLY file (magic {raw[:3]!r})"
        raise FormatError(msg)
    if (canonical := _read_canonical_ply(raw)) is not None:
        return canonical
    import open3d as o3d  # slow import, only for PLY layouts realim does not write

    pcd = o3d.t.io.read_point_cloud(path)
    if "positions" not in pcd.point:
        msg = f"{path}: PLY has no readable vertex x, y, z"
        raise FormatError(msg)
    points = pcd.point.positions.numpy().astype(np.float32, copy=False)
    if "colors" in pcd.point:
        colors = pcd.point.colors.numpy()
        if colors.dtype != np.uint8:  # open3d hands back floats in [0, 1] for float colour properties
            colors = np.clip(np.round(colors * 255.0), 0, 255).astype(np.uint8)
    else:
        colors = np.full(points.shape, 200, dtype=np.uint8)
    return PointCloud(points_map=points, colors=colors)
