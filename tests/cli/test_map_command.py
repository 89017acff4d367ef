"""`realim map`: the environment from an rtabmap database alone, checked against the simulator's building."""

import json
import shutil
import sqlite3
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from raw_recordings import SEQ, converted

from realim.cli import cli
from realim.format.maps import read_map
from realim.format.sequence import read_cloud, read_sequence
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.roundtrip import map_agreement
from realim.sim.building import make_building
from realim.sim.synth import building_specs


def surface_distance_m(points_map: np.ndarray, seed: int) -> np.ndarray:
    """(N,) distance of each point to the simulated building's surfaces (the building of `building_specs(1, seed)`)."""
    import open3d as o3d

    spec = building_specs(1, seed)[0]
    mesh = make_building(spec.code, spec.seed, params=spec.params).mesh
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor.from_numpy(np.asarray(mesh.vertices, np.float32)),
        o3d.core.Tensor.from_numpy(np.asarray(mesh.faces, np.uint32)),
    )
    return np.asarray(scene.compute_distance(o3d.core.Tensor.from_numpy(np.asarray(points_map, np.float32))).numpy())


def run_map(database: Path, out: Path) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, ["map", str(database), "-o", str(out)])
    return result.exit_code, result.stdout, result.stderr


def test_map_of_a_clean_database(formats_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    out = tmp_path_factory.mktemp("map") / "env"
    code, stdout, stderr = run_map(formats_recording / f"{SEQ}.db", out)
    assert code == 0, stderr
    assert sorted(p.name for p in out.iterdir()) == ["cloud.ply", "map.pgm", "map.yaml", "report.json"]
    report = json.loads((out / "report.json").read_text())
    with RtabmapDatabase(formats_recording / f"{SEQ}.db") as db:
        nodes, opt_map = db.nodes().ids.size, db.optimized_map()
    assert (report["rtabmap_version"], report["schema"], report["depth_format"]) == ("0.20.23", "0.20.0", "png")
    assert report["poses"] == "optimised" and report["keyframes"] == report["nodes"] == nodes
    assert report["map_from"] == "opt_map" and report["warnings"] == []
    assert f"{report['cloud_points']} points from {nodes} keyframes (optimised poses)" in stdout
    cloud = read_cloud(out / "cloud.ply")
    assert cloud.points_map.shape[0] == report["cloud_points"] > 200
    assert np.quantile(surface_distance_m(cloud.points_map, 3), 0.95) < 0.05  # on the building's surfaces
    grid, truth = read_map(out / "map.yaml"), read_sequence(formats_recording / "truth").grid
    assert opt_map is not None and np.array_equal(grid.data, opt_map.data) and map_agreement(grid, truth) >= 0.9
    # the converters' own environment: the converted sequence has the same cloud and map
    sequence = read_sequence(converted(tmp_path_factory, "formats"))
    assert sequence.cloud is not None
    assert np.array_equal(sequence.cloud.points_map, cloud.points_map) and np.array_equal(sequence.grid.data, grid.data)


def test_map_after_an_unclean_shutdown_uses_local_grids_at_odometry_poses(
    faulty_recording: Path, tmp_path: Path
) -> None:
    code, stdout, stderr = run_map(faulty_recording / f"{SEQ}.db", tmp_path / "env")
    assert code == 0, stderr
    report = json.loads((tmp_path / "env" / "report.json").read_text())
    assert (report["rtabmap_version"], report["depth_format"]) == ("0.21.13", "rvl")
    assert report["poses"] == "odometry" and report["map_from"] == "local_grids"
    assert report["warnings"] == [
        "no Admin.opt_poses (rtabmap did not shut down cleanly): keyframes are placed at their odometry poses "
        "(Node.pose), which drift",
        "no Admin.opt_map: the occupancy map is assembled from the keyframes' local grids",
    ]
    assert "(odometry poses), map from local_grids" in stdout and "warning: no Admin.opt_map" in stderr
    cloud = read_cloud(tmp_path / "env" / "cloud.ply")
    # odometry drifts: measured 0.085 m and 0.81 (opt poses give 0.009 m and 0.99 above)
    assert np.quantile(surface_distance_m(cloud.points_map, 4), 0.9) < 0.12
    truth = read_sequence(faulty_recording / "truth").grid
    assert map_agreement(read_map(tmp_path / "env" / "map.yaml"), truth) >= 0.75


def junk(src: Path, dst: Path) -> Path:
    dst.write_bytes(b"not a database at all\n" * 200)
    return dst


def truncated(src: Path, dst: Path) -> Path:
    dst.write_bytes(src.read_bytes()[: src.stat().st_size // 3])
    return dst


def altered(sql: str) -> Callable[[Path, Path], Path]:
    def make(src: Path, dst: Path) -> Path:
        shutil.copy(src, dst)
        with sqlite3.connect(dst) as con:
            con.executescript(sql)
        con.close()
        return dst

    return make


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (junk, "not a readable SQLite database"),
        (truncated, "not a readable SQLite database"),
        (altered("DROP TABLE Admin;"), "not an rtabmap database (no Admin table)"),
        (altered("DROP TABLE Node;"), "database has no Node table, which realim needs"),
        (altered("ALTER TABLE Data DROP COLUMN calibration;"), "lacks column(s) calibration, which realim needs"),
        (altered("UPDATE Data SET depth = NULL;"), "no keyframe depth gave a point"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(
    formats_recording: Path, tmp_path: Path, make: Callable[[Path, Path], Path], message: str
) -> None:
    database = make(formats_recording / f"{SEQ}.db", tmp_path / "bad.db")
    code, stdout, stderr = run_map(database, tmp_path / "env")
    assert code == 2 and message in stderr and stderr.count("\n") == 1 and stdout == "", stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.db"]  # nothing written, not even aside


def test_an_existing_output_is_never_overwritten(formats_recording: Path, tmp_path: Path) -> None:
    (tmp_path / "env").mkdir()
    (tmp_path / "env" / "mine.txt").write_text("keep")
    code, _, stderr = run_map(formats_recording / f"{SEQ}.db", tmp_path / "env")
    assert code == 2 and "exists already, not overwriting" in stderr
    assert [p.name for p in (tmp_path / "env").iterdir()] == ["mine.txt"]


def test_min_confidence_leaves_out_low_confidence_depth(formats_recording: Path, tmp_path: Path) -> None:
    """A 0.22 database whose camera gives confidence: 100 on the left half of each depth image, 0 on the right."""
    from realim.raw.rtabmap.codecs import compress_data, decode_depth

    db = tmp_path / "v022.db"
    shutil.copy(formats_recording / f"{SEQ}.db", db)
    with sqlite3.connect(db) as con:
        con.execute("ALTER TABLE Data ADD COLUMN depth_confidence BLOB")
        con.execute("UPDATE Admin SET version = '0.22.1'")
        for node_id, depth in con.execute("SELECT id, depth FROM Data").fetchall():
            rows, cols = decode_depth(depth).shape
            confidence = np.zeros((rows, cols), np.uint8)
            confidence[:, : cols // 2] = 100
            con.execute("UPDATE Data SET depth_confidence = ? WHERE id = ?", (compress_data(confidence), node_id))
    con.close()
    points = {}
    for threshold in (0, 100):
        out = tmp_path / f"env{threshold}"
        result = CliRunner().invoke(cli, ["map", str(db), "-o", str(out), "--min-confidence", str(threshold)])
        assert result.exit_code == 0, result.stderr
        points[threshold] = read_cloud(out / "cloud.ply").points_map
    assert run_map(formats_recording / f"{SEQ}.db", tmp_path / "plain")[0] == 0
    reference = read_cloud(tmp_path / "plain" / "cloud.ply")
    assert np.array_equal(points[0], reference.points_map)  # 0: every pixel, as without the column
    assert 0.2 * len(points[0]) < len(points[100]) < 0.8 * len(points[0])  # the right halves left out


def test_a_rational_camera_model_decodes_and_is_reported(formats_recording: Path, tmp_path: Path) -> None:
    """Every keyframe's calibration rewritten as an Azure Kinect's (8 rational coefficients): same K, same cloud."""
    from dataclasses import replace

    from realim.raw.rtabmap.codecs import decode_calibration, encode_calibration

    rational = np.array([0.4689, -2.7580, 0.0005, -0.0002, 1.6164, 0.3486, -2.5776, 1.5391])
    db = tmp_path / "kinect.db"
    shutil.copy(formats_recording / f"{SEQ}.db", db)
    with sqlite3.connect(db) as con:
        for node_id, blob in con.execute("SELECT id, calibration FROM Data").fetchall():
            (model,) = decode_calibration(blob)
            con.execute(
                "UPDATE Data SET calibration = ? WHERE id = ?",
                (encode_calibration(replace(model, D=rational)), node_id),
            )
    con.close()
    assert (
        run_map(db, tmp_path / "kinect")[0] == 0
        and run_map(formats_recording / f"{SEQ}.db", tmp_path / "plain")[0] == 0
    )
    report = json.loads((tmp_path / "kinect" / "report.json").read_text())
    assert any("8 distortion coefficients) is not one a sequence records" in w for w in report["warnings"])
    kinect, plain = (read_cloud(tmp_path / n / "cloud.ply").points_map for n in ("kinect", "plain"))
    assert np.array_equal(kinect, plain)  # back-projected through K alone, as rtabmap does
