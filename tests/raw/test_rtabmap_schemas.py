"""rtabmap's schema generations (0.20, 0.22, 0.23) written and read back, and databases newer or damaged.

Each release is round-tripped writer -> reader -> equal to the truth it was written from, with PNG and RVL depth
and camera models of 5, 8, 12 and 14 distortion coefficients.
"""

import sqlite3
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from realim.errors import ConvertError
from realim.format.maps import OccupancyGrid
from realim.geometry import invert
from realim.raw.rtabmap.codecs import (
    Calibration,
    compress_data,
    decode_calibration,
    encode_calibration,
    encode_image,
    encode_png16,
    rvl_encode,
)
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.raw.rtabmap.schema import SchemaGeneration, schema_sql
from realim.raw.rtabmap.writer import LinkType, NodeRecord, RtabmapWriter
from realim.typing import NDArrayF64

# upstream's column order (DatabaseSchema_0_20_0.sql, _0_22_0.sql, DatabaseSchema.sql.in of 0.23.8)
DATA_0_20 = [
    "id",
    "image",
    "depth",
    "calibration",
    "scan",
    "scan_info",
    "ground_cells",
    "obstacle_cells",
    "empty_cells",
    "cell_size",
    "view_point_x",
    "view_point_y",
    "view_point_z",
    "user_data",
    "time_enter",
]
ADMIN_0_20 = [
    "version",
    "preview_image",
    "opt_cloud",
    "opt_ids",
    "opt_poses",
    "opt_last_localization",
    "opt_polygons_size",
    "opt_polygons",
    "opt_tex_coords",
    "opt_tex_materials",
    "opt_map",
    "opt_map_x_min",
    "opt_map_y_min",
    "opt_map_resolution",
    "time_enter",
]

# Distortion of real cameras: a RealSense D455 colour stream (plumb_bob, 5), an Azure Kinect (rational_polynomial,
# 8), and OpenCV's thin-prism (12) and tilted (14) models.
DISTORTION = {
    5: [-0.0553, 0.0654, -0.0008, 0.0006, -0.0210],
    8: [0.4689, -2.7580, 0.0005, -0.0002, 1.6164, 0.3486, -2.5776, 1.5391],
    12: [0.4689, -2.7580, 0.0005, -0.0002, 1.6164, 0.3486, -2.5776, 1.5391, 1e-3, -2e-4, 3e-4, -1e-4],
    14: [0.4689, -2.7580, 0.0005, -0.0002, 1.6164, 0.3486, -2.5776, 1.5391, 1e-3, -2e-4, 3e-4, -1e-4, 0.01, -0.02],
}
RELEASES = [("0.20.23", "png"), ("0.21.13", "rvl"), ("0.22.1", "rvl"), ("0.23.8", "png")]


def columns(con: sqlite3.Connection, table: str) -> list[str]:
    return [r[1] for r in con.execute(f"PRAGMA table_info({table})")]


def test_generations_have_upstreams_columns() -> None:
    got = {}
    for g in SchemaGeneration:
        con = sqlite3.connect(":memory:")
        con.executescript(schema_sql(g))
        got[g] = {t: columns(con, t) for t in ("Node", "Data", "Link", "Admin", "Info")}
    assert got[SchemaGeneration.V0_20]["Data"] == DATA_0_20 and got[SchemaGeneration.V0_20]["Admin"] == ADMIN_0_20
    assert got[SchemaGeneration.V0_22]["Data"] == [*DATA_0_20[:3], "depth_confidence", *DATA_0_20[3:]]
    assert got[SchemaGeneration.V0_22]["Admin"] == ADMIN_0_20
    assert got[SchemaGeneration.V0_23]["Data"] == got[SchemaGeneration.V0_22]["Data"]
    assert got[SchemaGeneration.V0_23]["Admin"] == [*ADMIN_0_20[:-1], "dictionary_index", "time_enter"]
    for table in ("Node", "Link", "Info"):
        assert got[SchemaGeneration.V0_20][table] == got[SchemaGeneration.V0_23][table]


@pytest.mark.parametrize(
    ("version", "generation"),
    [
        ((0, 17, 0), SchemaGeneration.V0_20),
        ((0, 21, 13), SchemaGeneration.V0_20),
        ((0, 22, 0), SchemaGeneration.V0_22),
        ((0, 22, 1), SchemaGeneration.V0_22),
        ((0, 23, 8), SchemaGeneration.V0_23),
        ((0, 24, 0), SchemaGeneration.V0_23),
    ],
)
def test_generation_of_a_release(version: tuple[int, int, int], generation: SchemaGeneration) -> None:
    assert SchemaGeneration.of(version) is generation


@dataclass(frozen=True)
class Truth:
    """What a small database is written from."""

    nodes: list[NodeRecord]
    depth_mm: list[np.ndarray]
    rgb: list[np.ndarray]
    confidence: list[np.ndarray]
    cells: list[tuple[np.ndarray, np.ndarray]]
    calibration: Calibration
    T_map_base: NDArrayF64
    grid: OccupancyGrid


def pose(yaw: float, x: float, y: float) -> NDArrayF64:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:3, 3] = [x, y, 0.0]
    return T


def make_truth(depth_format: str, n_distortion: int, rng: np.random.Generator) -> Truth:
    """Three nodes of a 24 x 32 camera: depth with holes, a smooth colour image, confidence, local grids."""
    T_base_optical = np.array([[0.0, 0.0, 1.0, 0.1], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.6], [0, 0, 0, 1]])
    K = np.array([[30.0, 0.0, 15.5], [0.0, 30.5, 11.5], [0.0, 0.0, 1.0]])
    cal = Calibration(32, 24, K, np.array(DISTORTION[n_distortion]), T_base_optical, (0, 23, 8))
    v, u = np.mgrid[0:24, 0:32]
    nodes, depths, rgbs, confs, cells = [], [], [], [], []
    for i in range(3):
        depth = rng.integers(300, 6000, (24, 32)).astype(np.uint16)
        depth[rng.random((24, 32)) < 0.2] = 0
        rgb = np.stack([u * 8, v * 10, np.full_like(u, 40 * i)], axis=-1).astype(np.uint8)
        conf = rng.integers(0, 101, (24, 32)).astype(np.uint8)
        ground = rng.normal(size=(50, 3)).astype(np.float32)
        obstacle = rng.normal(size=(20, 3)).astype(np.float32)
        nodes.append(
            NodeRecord(
                id=i + 1,
                map_id=0,
                stamp_s=1.7e9 + i,
                T_odom_base=pose(0.1 * i, 0.5 * i, 0.0),
                image=encode_image(rgb),
                depth=rvl_encode(depth) if depth_format == "rvl" else encode_png16(depth),
                calibration=encode_calibration(cal),
                ground_cells=compress_data(ground[None]),
                obstacle_cells=compress_data(obstacle[None]),
                cell_size_m=0.05,
                view_point_m=(0.1, 0.0, 0.6),
                velocity=(0.5, 0.0, 0.0, 0.0, 0.0, 0.1),
                depth_confidence=compress_data(conf),
            )
        )
        depths.append(depth)
        rgbs.append(rgb)
        confs.append(conf)
        cells.append((ground, obstacle))
    grid = OccupancyGrid(rng.choice(np.array([-1, 0, 100], np.int8), (7, 9)), 0.05, (-1.25, 0.5))
    T_map_base = np.stack([pose(0.1 * i + 0.01, 0.5 * i + 0.02, -0.01) for i in range(3)])
    return Truth(nodes, depths, rgbs, confs, cells, cal, T_map_base, grid)


def write(path: Path, version: str, truth: Truth) -> Path:
    with RtabmapWriter(path, version) as db:
        for node in truth.nodes:
            db.add_node(node, processed_s=node.stamp_s + 0.05)
        for a in range(2):
            rel = invert(truth.nodes[a].T_odom_base) @ truth.nodes[a + 1].T_odom_base
            db.add_link(a + 1, a + 2, LinkType.NEIGHBOR, rel, np.eye(6))
            db.add_link(a + 2, a + 1, LinkType.NEIGHBOR, invert(rel), np.eye(6))
        db.add_link(3, 1, LinkType.GLOBAL_CLOSURE, np.eye(4), np.eye(6))
        db.close_clean(
            opt_ids=np.arange(1, 4),
            T_map_base=truth.T_map_base,
            grid=truth.grid,
            parameters={"Grid/CellSize": "0.05", "Mem/DepthCompressionFormat": ".rvl"},
            closed_s=1.7e9 + 10,
            memory=(3, 3),
        )
    return path


@pytest.mark.parametrize("n_distortion", sorted(DISTORTION))
@pytest.mark.parametrize(("version", "depth_format"), RELEASES)
def test_every_release_round_trips(tmp_path: Path, version: str, depth_format: str, n_distortion: int) -> None:
    truth = make_truth(depth_format, n_distortion, np.random.default_rng(n_distortion))
    path = write(tmp_path / "rtabmap.db", version, truth)
    generation = SchemaGeneration.of(tuple(int(v) for v in version.split(".")))  # type: ignore[arg-type]
    with RtabmapDatabase(path) as db:
        assert db.version_text == version and db.warnings == []
        assert db.depth_format() == depth_format
        assert db.has("Data", "depth_confidence") is (generation is not SchemaGeneration.V0_20)
        assert db.has("Admin", "dictionary_index") is (generation is SchemaGeneration.V0_23)
        nodes = db.nodes()
        assert nodes.ids.tolist() == [1, 2, 3] and np.allclose(nodes.stamp_s, [n.stamp_s for n in truth.nodes])
        T_odom = np.stack([n.T_odom_base for n in truth.nodes])
        assert np.abs(nodes.T_odom_base - T_odom).max() < 1e-6  # stored as float32
        links = db.links()
        assert sorted(zip(links.from_ids.tolist(), links.to_ids.tolist(), strict=True)) == [(1, 2), (2, 3), (3, 1)]
        optimized = db.optimized_poses()
        assert optimized is not None and optimized[0].tolist() == [1, 2, 3]
        assert np.abs(optimized[1] - truth.T_map_base).max() < 1e-6
        grid = db.optimized_map()
        assert grid is not None and np.array_equal(grid.data, truth.grid.data)
        assert grid.origin_xy_m == truth.grid.origin_xy_m and grid.resolution_m == truth.grid.resolution_m
        assert db.parameters == {"Grid/CellSize": "0.05", "Mem/DepthCompressionFormat": ".rvl"}
        frames = list(db.keyframes(nodes.ids))
        for frame, depth, rgb, conf in zip(frames, truth.depth_mm, truth.rgb, truth.confidence, strict=True):
            assert np.array_equal(np.rint(frame.depth_m * 1000).astype(np.uint16), depth)
            assert frame.rgb is not None and np.abs(frame.rgb.astype(int) - rgb).mean() < 3  # JPEG q95
            (model,) = frame.calibration
            assert (model.width, model.height) == (32, 24) and np.array_equal(model.K, truth.calibration.K)
            assert np.array_equal(model.D, truth.calibration.D)
            assert np.abs(model.T_base_optical - truth.calibration.T_base_optical).max() < 1e-6
            if generation is SchemaGeneration.V0_20:
                assert frame.depth_confidence is None  # 0.20 has no column for it
            else:
                assert frame.depth_confidence is not None and np.array_equal(frame.depth_confidence, conf)
        for stored, (ground, obstacle) in zip(db.local_grids(nodes.ids), truth.cells, strict=True):
            assert np.array_equal(stored.ground_base, ground) and np.array_equal(stored.obstacle_base, obstacle)
            assert stored.cell_m == 0.05


@pytest.mark.parametrize(("n_distortion", "size"), [(0, 332), (4, 364), (5, 372), (6, 380), (8, 396), (14, 444)])
def test_calibration_sizes_per_distortion_model(n_distortion: int, size: int) -> None:
    """CameraModel::serialize: 11 int32, K D R P float64, local 12 float32 (372 bytes with 5 coefficients)."""
    D = np.arange(n_distortion, dtype=np.float64) * 0.01
    cal = Calibration(1280, 720, np.diag([900.0, 901.0, 1.0]), D, np.eye(4), (0, 22, 1))
    blob = encode_calibration(cal)
    assert len(blob) == size
    front, rear = decode_calibration(blob + encode_calibration(Calibration(640, 480, cal.K, D[:0], np.eye(4))))
    assert np.array_equal(front.D, D) and front.version == (0, 22, 1) and rear.D.size == 0 and rear.width == 640


def database(tmp_path: Path, name: str, sql: str, version: str = "0.23.8") -> Path:
    """A small 0.23.8 database, altered by `sql`."""
    path = write(tmp_path / name, version, make_truth("rvl", 5, np.random.default_rng(0)))
    with sqlite3.connect(path) as con:
        con.executescript(sql)
    con.close()
    return path


def test_a_newer_database_reads_with_a_warning(tmp_path: Path) -> None:
    path = database(
        tmp_path,
        "v024.db",
        "UPDATE Admin SET version = '0.24.0'; ALTER TABLE Data ADD COLUMN depth_normals BLOB; "
        "CREATE TABLE Semantics (node_id INTEGER, labels BLOB);",
    )
    with RtabmapDatabase(path) as db:
        assert db.warnings == [
            f"{path}: rtabmap database schema 0.24.0 is newer than realim knows (0.17-0.23); read with the 0.23 "
            "columns, which it has: check the outputs"
        ]
        assert len(list(db.keyframes(db.nodes().ids))) == 3 and db.optimized_map() is not None


@pytest.mark.parametrize(
    ("sql", "message"),
    [
        ("ALTER TABLE Node DROP COLUMN stamp;", r"table Node lacks column\(s\) stamp, which realim needs"),
        ("ALTER TABLE Data DROP COLUMN depth;", r"table Data lacks column\(s\) depth, which realim needs"),
        ("DROP TABLE Link;", r"the rtabmap 0.24.0 database has no Link table, which realim needs"),
        ("DELETE FROM Admin;", r"Admin.version '' is not an rtabmap version"),
    ],
)
def test_a_database_without_what_the_converter_needs_is_refused(tmp_path: Path, sql: str, message: str) -> None:
    path = database(tmp_path, "broken.db", "UPDATE Admin SET version = '0.24.0';" + sql)
    with pytest.raises(ConvertError, match=message):
        RtabmapDatabase(path)


def test_a_missing_optional_column_reads_as_empty(tmp_path: Path) -> None:
    path = database(tmp_path, "no_map.db", "ALTER TABLE Admin DROP COLUMN opt_map; ALTER TABLE Data DROP COLUMN image;")
    with RtabmapDatabase(path) as db:
        assert db.warnings == [
            "no_map.db: the rtabmap 0.23.8 database lacks Data.image; read as empty",
            "no_map.db: the rtabmap 0.23.8 database lacks Admin.opt_map; read as empty",
        ]
        assert db.optimized_map() is None and db.optimized_poses() is not None
        frames = list(db.keyframes(db.nodes().ids))
        assert len(frames) == 3 and all(f.rgb is None for f in frames)
    # a 0.21 database has no depth_confidence column by design: no warning
    with RtabmapDatabase(write(tmp_path / "v021.db", "0.21.13", make_truth("rvl", 5, np.random.default_rng(1)))) as db:
        assert db.warnings == []


def test_a_truncated_database_is_refused_in_one_line(tmp_path: Path) -> None:
    path = database(tmp_path, "full.db", "")
    cut = tmp_path / "cut.db"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 3])
    with (
        pytest.raises(ConvertError, match=r"cut.db: .*(damaged|not a readable SQLite database)") as err,
        RtabmapDatabase(cut) as db,
    ):
        list(db.keyframes(db.nodes().ids))
    assert "\n" not in str(err.value)
