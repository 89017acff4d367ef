"""The map of an rtabmap database without Admin.opt_map: the keyframes' local grids at their poses (rtabmap's own
way), the cloud only where no keyframe has a local grid, either forced by option; measured against the truth."""

import json
import shutil
import sqlite3
import threading
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result
from raw_recordings import SEQ, recording, rig_of
from scipy.spatial import cKDTree

from realim.cli import cli
from realim.converters.convert import ConvertOptions, convert_recording
from realim.converters.database import DatabaseProducts, from_database
from realim.converters.environment import CloudParams, MapFallback, OccupancyMapSource, map_from_cloud
from realim.errors import ConvertError
from realim.format.maps import UNKNOWN, OccupancyGrid, read_map
from realim.format.sequence import read_complete_sequence, read_sequence
from realim.format.validate import validate_path
from realim.raw.rtabmap.grid import GridParams
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.roundtrip import map_agreement

REACH_M = 3.0  # truth cells this near the robot's path are ones a map of the recording could know


def invoke(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def stripped(database: Path, out: Path, *, grids: bool = True, depth: bool = True) -> Path:
    """A copy of `database` as an older rtabmap or an unclean shutdown leaves it: no Admin.opt_map; optionally
    without the nodes' local grids or depth too."""
    shutil.copy(database, out)
    with sqlite3.connect(out) as con:
        con.execute("UPDATE Admin SET opt_map = NULL")
        if not grids:
            con.execute("UPDATE Data SET ground_cells = NULL, obstacle_cells = NULL")
        if not depth:
            con.execute("UPDATE Data SET depth = NULL")
    con.close()
    return out


def products(database: Path, fallback: MapFallback) -> DatabaseProducts:
    return from_database(
        database, CloudParams(), rig_of("formats").rtabmap_parameters, 0, threading.Event(), map_fallback=fallback
    )


def truth_agreement(grid: OccupancyGrid, truth: OccupancyGrid, path_xy_m: np.ndarray) -> float:
    """Share of the truth's known cells within REACH_M of the robot's path that `grid` labels the same (a cell
    the grid leaves unknown or lacks counts as wrong)."""
    known = np.argwhere(truth.data != UNKNOWN)
    centres = truth.cell_centers(known)
    near = cKDTree(path_xy_m).query(centres)[0] <= REACH_M
    cells = grid.cell_of(centres[near])
    inside = grid.inside(cells)
    same = np.zeros(cells.shape[0], dtype=bool)
    same[inside] = (
        grid.data[cells[inside, 0], cells[inside, 1]] == truth.data[known[near][inside, 0], known[near][inside, 1]]
    )
    return float(same.mean())


@pytest.fixture(scope="module")
def clean_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return recording(tmp_path_factory, "formats") / f"{SEQ}.db"


def test_without_opt_map_the_local_grids_make_the_map_and_agree_better_with_the_truth(
    clean_db: Path, tmp_path_factory: pytest.TempPathFactory, tmp_path: Path
) -> None:
    truth = read_complete_sequence(recording(tmp_path_factory, "formats") / "truth")
    path_xy_m = truth.robot.T_map_base[:, :2, 3]
    with RtabmapDatabase(clean_db) as db:
        opt_map = db.optimized_map()
    assert opt_map is not None
    db_path = stripped(clean_db, tmp_path / "no_opt_map.db")
    auto = products(db_path, MapFallback.AUTO)
    assert auto.map_from is OccupancyMapSource.LOCAL_GRIDS
    assert auto.warnings == ("no Admin.opt_map: the occupancy map is assembled from the keyframes' local grids",)
    # rtabmap assembles opt_map from the same local grids at the same poses: the fallback is that map, cell for cell
    assert np.array_equal(auto.grid.data, opt_map.data)
    assert (auto.grid.origin_xy_m, auto.grid.resolution_m) == (opt_map.origin_xy_m, opt_map.resolution_m)
    cloud = products(db_path, MapFallback.CLOUD)
    assert cloud.map_from is OccupancyMapSource.CLOUD
    assert cloud.warnings == (
        "no Admin.opt_map (--map-fallback cloud) the occupancy map is rasterised from the cloud (Grid/* height limits)",
    )
    with RtabmapDatabase(db_path) as db:  # the cloud's map, computed here from the products' own cloud
        expected = map_from_cloud(cloud.cloud, GridParams.from_parameters(db.parameters))
    assert np.array_equal(cloud.grid.data, expected.data)
    # measured on this recording (docs/convert.md): local grids 0.986 of occupied cells on a truth wall, 8.2 m^2
    # free, 0.177 of the truth's cells near the path right; the cloud 1.0, 0.03 m^2, 0.002
    assert map_agreement(auto.grid, truth.grid) >= 0.95
    assert map_agreement(cloud.grid, truth.grid) >= 0.95
    assert truth_agreement(auto.grid, truth.grid, path_xy_m) >= 0.15
    assert truth_agreement(auto.grid, truth.grid, path_xy_m) >= 10 * truth_agreement(cloud.grid, truth.grid, path_xy_m)
    assert auto.grid.free.sum() >= 10 * cloud.grid.free.sum()


def test_ray_traced_empty_cells_are_free_as_floor_cells_are(clean_db: Path, tmp_path: Path) -> None:
    db_path = stripped(clean_db, tmp_path / "empty_cells.db")
    with sqlite3.connect(db_path) as con:  # every floor cell stored as an empty (ray-traced free) cell instead
        con.execute("UPDATE Data SET empty_cells = ground_cells, ground_cells = NULL")
    con.close()
    with RtabmapDatabase(clean_db) as db:
        opt_map = db.optimized_map()
    assert opt_map is not None
    got = products(db_path, MapFallback.AUTO)
    assert got.map_from is OccupancyMapSource.LOCAL_GRIDS
    assert np.array_equal(got.grid.data, opt_map.data) and got.grid.free.sum() > 1000


def test_without_local_grids_the_cloud_makes_the_map_unless_grids_are_forced(clean_db: Path, tmp_path: Path) -> None:
    db_path = stripped(clean_db, tmp_path / "no_grids.db", grids=False)
    auto = products(db_path, MapFallback.AUTO)
    assert auto.map_from is OccupancyMapSource.CLOUD
    assert auto.warnings == (
        "no Admin.opt_map and no keyframe has a local grid: the occupancy map is rasterised from the cloud "
        "(Grid/* height limits)",
    )
    with pytest.raises(ConvertError, match=r"no_grids.db: no Admin.opt_map and no keyframe has a local grid .*"
                       r"use --map-fallback cloud or auto$"):  # fmt: skip
        products(db_path, MapFallback.LOCAL_GRIDS)


def test_realim_map_reports_the_source_and_takes_the_option(clean_db: Path, tmp_path: Path) -> None:
    db_path = stripped(clean_db, tmp_path / "no_opt_map.db")
    for option, source in (((), "local_grids"), (("--map-fallback", "cloud"), "cloud")):
        out = tmp_path / f"env_{source}"
        result = invoke("map", db_path, "-o", out, *option)
        assert result.exit_code == 0, result.output
        report = json.loads((out / "report.json").read_text())
        assert report["map_from"] == source and f"map from {source}" in result.stdout
    made = read_map(tmp_path / "env_local_grids" / "map.yaml")
    assert np.array_equal(made.data, products(db_path, MapFallback.AUTO).grid.data)


def test_realim_convert_uses_the_local_grids_and_says_so_in_the_report(
    tmp_path_factory: pytest.TempPathFactory, clean_db: Path, tmp_path: Path
) -> None:
    rec = recording(tmp_path_factory, "formats")
    db_path = stripped(clean_db, tmp_path / f"{SEQ}.db")
    bags = sorted(rec.glob("*.bag"))
    out = tmp_path / SEQ
    convert_recording(bags, db_path, out, ConvertOptions(rig=rig_of("formats")))  # map_fallback auto
    assert validate_path(out) == []
    report = read_sequence(out).meta.report
    assert report["environment"]["map_from"] == "local_grids" and report["rtabmap"]["optimised_map"] is False
    assert "no Admin.opt_map: the occupancy map is assembled from the keyframes' local grids" in report["warnings"]
    assert np.array_equal(read_sequence(out).grid.data, products(db_path, MapFallback.AUTO).grid.data)


def test_a_database_with_neither_grids_nor_depth_is_refused_in_one_line(clean_db: Path, tmp_path: Path) -> None:
    db_path = stripped(clean_db, tmp_path / "bare.db", grids=False, depth=False)
    result = invoke("map", db_path, "-o", tmp_path / "env")
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("realim: error: ")
    assert "bare.db: no keyframe depth gave a point, and there is no Admin.opt_map and no local grid" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare.db"]


def test_the_cli_option_offers_the_fallbacks() -> None:
    from realim.cli.options import map_fallback_option

    @map_fallback_option
    def command(map_fallback: str) -> None: ...

    (param,) = command.__click_params__  # type: ignore[attr-defined]
    assert list(param.type.choices) == [f.value for f in MapFallback] and param.default == MapFallback.AUTO.value
