"""Reading rtabmap databases, read-only (`mode=ro`): version and schema checks, nodes, links, optimised poses,
the 2D map, local grids and keyframe data. A corrupt blob skips that node with a warning; the file is never written.

Columns are checked, not assumed from the version: one the converter needs (`REQUIRED_COLUMNS`) missing refuses
the database, naming it; an optional one missing reads as NULL (with a warning where its schema should have it),
so 0.17 to 0.23 and newer databases with the same core columns all read.
"""

import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np

from realim.errors import ConvertError
from realim.format.maps import OccupancyGrid
from realim.raw.rtabmap.codecs import (
    Calibration,
    CorruptBlobError,
    decode_calibration,
    decode_depth,
    decode_image,
    decode_transform,
    decode_transforms,
    uncompress_data,
)
from realim.raw.rtabmap.schema import OPTIONAL_COLUMNS, REQUIRED_COLUMNS, parse_version, version_warning
from realim.typing import NDArrayF32, NDArrayF64, NDArrayInt, NDArrayU8

__all__ = ["Keyframe", "Links", "LocalGrid", "Nodes", "RtabmapDatabase"]


@dataclass(frozen=True)
class Nodes:
    """The nodes with a readable pose, in id order.

    Attributes:
        ids: (N,) node ids.
        map_ids: (N,) mapping session of each.
        weights: (N,) weights (-1 intermediate, <= -9 invalid).
        stamp_s: (N,) header stamps, seconds.
        T_odom_base: (N, 4, 4) odometry poses (Node.pose).
    """

    ids: NDArrayInt
    map_ids: NDArrayInt
    weights: NDArrayInt
    stamp_s: NDArrayF64
    T_odom_base: NDArrayF64


@dataclass(frozen=True)
class Keyframe:
    """A node's sensor data.

    Attributes:
        id: node id.
        rgb: (H, W, 3) uint8 colour image, or None if not stored.
        depth_m: (h, w) float32 depth, metres (0 invalid); may be an integer factor smaller than rgb.
        calibration: its camera model(s).
        depth_confidence: (h, w) uint8 confidence of each depth pixel, 0 (low) to 100 (high), where the camera
            gives one (Data.depth_confidence, schema 0.22+), else None.
    """

    id: int
    rgb: NDArrayU8 | None
    depth_m: NDArrayF32
    calibration: list[Calibration]
    depth_confidence: NDArrayU8 | None = None


@dataclass(frozen=True)
class LocalGrid:
    """A node's local occupancy grid as rtabmap stores it: one point per cell, in that node's base frame.

    Attributes:
        id: node id.
        ground_base: (G, 3) floor cell points, metres (x, y, z; extra channels dropped).
        obstacle_base: (O, 3) obstacle cell points, metres.
        cell_m: its cell size (Data.cell_size).
        empty_base: (E, 3) free cells between the sensor and what it saw (Data.empty_cells, written with
            `Grid/RayTracing`), metres; (0, 3) where there are none.
    """

    id: int
    ground_base: NDArrayF32
    obstacle_base: NDArrayF32
    cell_m: float
    empty_base: NDArrayF32 = field(default_factory=lambda: np.zeros((0, 3), np.float32))


@dataclass(frozen=True)
class Links:
    """Links, deduplicated both ways (a pair stored a->b and b->a counts once).

    Attributes:
        from_ids: (L,) from node.
        to_ids: (L,) to node.
        types: (L,) rtabmap link types.
    """

    from_ids: NDArrayInt
    to_ids: NDArrayInt
    types: NDArrayInt


def _blob(value: object) -> bytes:
    """A BLOB column's bytes; any other value stored there is corruption."""
    if isinstance(value, bytes):
        return value
    msg = f"holds a {type(value).__name__} where a blob belongs"
    raise CorruptBlobError(msg)


def _number(value: object) -> float:
    """A numeric column's value; any other value stored there is corruption."""
    if isinstance(value, int | float):
        return float(value)
    msg = f"holds a {type(value).__name__} where a number belongs"
    raise CorruptBlobError(msg)


class RtabmapDatabase:
    """An rtabmap database opened read-only. Problems found on the way collect in `warnings`."""

    def __init__(self, path: Path) -> None:
        """Open and check it.

        Raises:
            ConvertError: missing, not SQLite, not an rtabmap database, a schema older than 0.17, or a table or
                column the converter needs missing (named).
        """
        self.path = Path(path)
        if not self.path.is_file():
            msg = f"{self.path}: rtabmap database is missing"
            raise ConvertError(msg)
        self.warnings: list[str] = []
        self.columns: dict[str, set[str]] = {}
        self.db = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True)
        try:
            self.version_text, self.version = self._check()
        except sqlite3.DatabaseError as err:
            self.db.close()
            msg = f"{self.path}: not a readable SQLite database ({err})"
            raise ConvertError(msg) from err
        except ConvertError:
            self.db.close()
            raise

    def _check(self) -> tuple[str, tuple[int, int, int]]:
        """Admin.version, the tables and columns the converter needs, and those it would like."""
        tables = [r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        if "Admin" not in tables:
            msg = f"{self.path}: not an rtabmap database (no Admin table)"
            raise ConvertError(msg)
        self.columns = {t: {r[1] for r in self.db.execute(f"PRAGMA table_info({t})")} for t in tables}
        row = self.db.execute("SELECT version FROM Admin").fetchone() if "version" in self.columns["Admin"] else None
        text = str(row[0]) if row else ""
        version = parse_version(text, str(self.path))
        if (newer := version_warning(version, str(self.path))) is not None:
            self.warnings.append(newer)
        for table, needed in REQUIRED_COLUMNS.items():
            if table not in self.columns:
                msg = (
                    f"{self.path}: the rtabmap {text} database has no {table} table, which realim needs; it is damaged"
                )
                raise ConvertError(msg)
            missing = [c for c in needed if c not in self.columns[table]]
            if missing:
                msg = (
                    f"{self.path}: table {table} lacks column(s) {', '.join(missing)}, which realim needs "
                    f"(rtabmap {text} schema); the database is damaged or not rtabmap's"
                )
                raise ConvertError(msg)
        for col in OPTIONAL_COLUMNS:
            if version >= col.since and col.name not in self.columns.get(col.table, set()):
                self.warnings.append(
                    f"{self.path.name}: the rtabmap {text} database lacks {col.table}.{col.name}; read as empty"
                )
        return text, version

    def has(self, table: str, column: str) -> bool:
        """Whether the database has that column."""
        return column in self.columns.get(table, set())

    def _select(self, table: str, *names: str) -> str:
        """A SELECT list of those columns, NULL for any the database lacks."""
        return ", ".join(n if self.has(table, n) else f"NULL AS {n}" for n in names)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection."""
        self.db.close()

    def _query(self, sql: str, args: tuple[object, ...] = ()) -> list[tuple[object, ...]]:
        try:
            return self.db.execute(sql, args).fetchall()
        except sqlite3.DatabaseError as err:
            msg = f"{self.path}: query failed ({err}); the database is damaged"
            raise ConvertError(msg) from err

    @property
    def parameters(self) -> dict[str, str]:
        """rtabmap parameters of the last Info row (`Group/Name` -> text); empty after an unclean shutdown."""
        if not self.has("Info", "parameters"):
            return {}
        rows = self._query("SELECT parameters FROM Info WHERE parameters IS NOT NULL ORDER BY rowid DESC LIMIT 1")
        if not rows:
            return {}
        out = {}
        for item in str(rows[0][0]).split(";"):
            key, sep, value = item.partition(":")
            if sep:
                out[key.strip()] = value.strip()
        return out

    def count(self, table: str) -> int:
        """Row count of a table (0 for a table the database lacks)."""
        if table not in self.columns:
            return 0
        return int(_number(self._query(f"SELECT COUNT(*) FROM {table}")[0][0]))

    def nodes(self) -> Nodes:
        """Every node with a readable, non-null pose, in id order; others are skipped with a warning."""
        rows = self._query("SELECT id, map_id, weight, stamp, pose FROM Node ORDER BY id")
        keep, poses = [], []
        for node_id, map_id, weight, stamp, pose in rows:
            try:
                T = None if pose is None else decode_transform(_blob(pose))
            except CorruptBlobError as err:
                self.warnings.append(f"rtabmap node {node_id}: pose {err}; node skipped")
                continue
            if T is None or stamp is None:
                self.warnings.append(f"rtabmap node {node_id}: no pose or stamp; node skipped")
                continue
            keep.append((node_id, map_id, weight if weight is not None else 0, stamp))
            poses.append(T)
        arr = np.array(keep, dtype=np.float64).reshape(-1, 4)
        return Nodes(
            arr[:, 0].astype(np.int64),
            arr[:, 1].astype(np.int64),
            arr[:, 2].astype(np.int64),
            arr[:, 3],
            np.array(poses).reshape(-1, 4, 4),
        )

    def optimized_poses(self) -> tuple[NDArrayInt, NDArrayF64] | None:
        """(N,) node ids and (N, 4, 4) map <- base poses of Admin.opt_*, or None when absent (unclean shutdown)."""
        row = self._query(f"SELECT {self._select('Admin', 'opt_ids', 'opt_poses')} FROM Admin")[0]
        if row[0] is None or row[1] is None:
            return None
        try:
            ids = uncompress_data(_blob(row[0])).ravel().astype(np.int64)
            poses = decode_transforms(uncompress_data(_blob(row[1])).ravel())
        except CorruptBlobError as err:
            self.warnings.append(f"rtabmap Admin.opt_poses: {err}; optimised poses ignored")
            return None
        if poses.shape[0] != ids.size:
            self.warnings.append(f"rtabmap Admin: {ids.size} opt_ids but {poses.shape[0]} opt_poses; ignored")
            return None
        return ids, poses

    def optimized_map(self) -> OccupancyGrid | None:
        """Admin.opt_map as a grid (int8, -1/0/100, row 0 = smallest y), or None when absent."""
        cols = self._select("Admin", "opt_map", "opt_map_x_min", "opt_map_y_min", "opt_map_resolution")
        row = self._query(f"SELECT {cols} FROM Admin")[0]
        if row[0] is None or not row[3]:
            return None
        try:
            data = uncompress_data(_blob(row[0]))
            resolution_m, origin_xy_m = _number(row[3]), (_number(row[1]), _number(row[2]))
        except CorruptBlobError as err:
            self.warnings.append(f"rtabmap Admin.opt_map: {err}; map ignored")
            return None
        if data.shape[2] != 1 or data.dtype != np.int8:
            self.warnings.append(f"rtabmap Admin.opt_map has type {data.dtype} x {data.shape[2]}; map ignored")
            return None
        return OccupancyGrid(np.ascontiguousarray(data[..., 0]), resolution_m, origin_xy_m)

    def links(self) -> Links:
        """Every link, pairs stored both ways counted once (rtabmap graph::filterDuplicateLinks)."""
        rows = np.array(self._query("SELECT from_id, to_id, type FROM Link"), dtype=np.int64).reshape(-1, 3)
        key = np.column_stack([np.minimum(rows[:, 0], rows[:, 1]), np.maximum(rows[:, 0], rows[:, 1]), rows[:, 2]])
        _, first = np.unique(key, axis=0, return_index=True)
        kept = rows[np.sort(first)]
        return Links(kept[:, 0], kept[:, 1], kept[:, 2])

    def depth_format(self) -> str | None:
        """How the first stored depth is encoded: 'rvl', 'png', or None without depth."""
        rows = self._query("SELECT substr(depth, 1, 8) FROM Data WHERE depth IS NOT NULL ORDER BY id LIMIT 1")
        if not rows:
            return None
        return "rvl" if rows[0][0] == b"DEPTHRVL" else "png"

    def first_calibration(self) -> list[Calibration]:
        """The camera models of the first node that stores a readable calibration (empty if none)."""
        rows = self._query("SELECT id, calibration FROM Data WHERE calibration IS NOT NULL ORDER BY id LIMIT 1")
        if not rows:
            return []
        try:
            return decode_calibration(_blob(rows[0][1]))
        except CorruptBlobError as err:
            self.warnings.append(f"rtabmap node {rows[0][0]}: calibration {err}")
            return []

    def images(self, ids: NDArrayInt) -> Iterator[tuple[int, bytes]]:
        """(node id, colour image as stored: JPEG, or PNG) of those of the given nodes that have one."""
        for node_id in np.asarray(ids).tolist():
            if not self.has("Data", "image"):
                return
            rows = self._query("SELECT image FROM Data WHERE id = ? AND image IS NOT NULL", (int(node_id),))
            if not rows:
                continue
            try:
                yield int(node_id), _blob(rows[0][0])
            except CorruptBlobError as err:
                self.warnings.append(f"rtabmap node {node_id}: image {err}; no keyframe image")

    def keyframes(self, ids: NDArrayInt, *, with_rgb: bool = True) -> Iterator[Keyframe]:
        """The sensor data of the given nodes, one at a time; undecodable ones are skipped with a warning."""
        image_col = self._select("Data", "image") if with_rgb else "NULL"
        cols = f"{image_col}, {self._select('Data', 'depth', 'calibration', 'depth_confidence')}"
        for node_id in np.asarray(ids).tolist():
            rows = self._query(f"SELECT {cols} FROM Data WHERE id = ?", (int(node_id),))
            if not rows or rows[0][1] is None or rows[0][2] is None:
                self.warnings.append(f"rtabmap node {node_id}: no depth or calibration stored; node skipped")
                continue
            image, depth, calibration, confidence = rows[0]
            try:
                frame = Keyframe(
                    id=int(node_id),
                    rgb=None if image is None else decode_image(_blob(image)),
                    depth_m=decode_depth(_blob(depth)),
                    calibration=decode_calibration(_blob(calibration)),
                    depth_confidence=None if confidence is None else _confidence(_blob(confidence)),
                )
            except CorruptBlobError as err:
                self.warnings.append(f"rtabmap node {node_id}: {err}; node skipped")
                continue
            if frame.depth_confidence is not None and frame.depth_confidence.shape != frame.depth_m.shape:
                self.warnings.append(
                    f"rtabmap node {node_id}: depth confidence {frame.depth_confidence.shape} does not match depth "
                    f"{frame.depth_m.shape}; confidence ignored"
                )
                frame = replace(frame, depth_confidence=None)
            yield frame

    def local_grids(self, ids: NDArrayInt) -> Iterator[LocalGrid]:
        """The local grids of those of the given nodes that have one (Data.ground_cells / obstacle_cells, and
        empty_cells where written)."""
        if not (self.has("Data", "ground_cells") and self.has("Data", "obstacle_cells")):
            return
        cols = self._select("Data", "ground_cells", "obstacle_cells", "cell_size", "empty_cells")
        for node_id in np.asarray(ids).tolist():
            rows = self._query(f"SELECT {cols} FROM Data WHERE id = ?", (int(node_id),))
            if not rows or (rows[0][0] is None and rows[0][1] is None and rows[0][3] is None) or not rows[0][2]:
                continue
            ground, obstacles, cell_m, empty = rows[0]
            try:
                grid = LocalGrid(int(node_id), _cells(ground), _cells(obstacles), _number(cell_m), _cells(empty))
            except CorruptBlobError as err:
                self.warnings.append(f"rtabmap node {node_id}: local grid {err}; grid skipped")
                continue
            yield grid


def _confidence(blob: bytes) -> NDArrayU8:
    """Data.depth_confidence: compressData2 of an 8UC1 image -> (h, w) uint8."""
    data = uncompress_data(blob)
    if data.dtype != np.uint8 or data.shape[2] != 1:
        msg = f"depth confidence has type {data.dtype} x {data.shape[2]}, expected 8UC1"
        raise CorruptBlobError(msg)
    return np.ascontiguousarray(data[..., 0])


def _cells(value: object) -> NDArrayF32:
    """A local grid's cell list (compressData2, 1 x N, 2 to 7 float channels) -> (N, 3) x y z, or (0, 3)."""
    if value is None:
        return np.zeros((0, 3), np.float32)
    data = uncompress_data(_blob(value))
    if data.dtype != np.float32 or not 2 <= data.shape[2] <= 7:
        msg = f"cells have type {data.dtype} x {data.shape[2]}, expected 2 to 7 float32 channels"
        raise CorruptBlobError(msg)
    pts = data.reshape(-1, data.shape[2])
    xyz = np.zeros((pts.shape[0], 3), np.float32)
    xyz[:, : min(3, pts.shape[1])] = pts[:, :3]
    return xyz
