"""The simulator's rtabmap databases read back read-only: schema, nodes, links, opt_*, blobs, bad databases."""

import hashlib
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from raw_recordings import SEQ, rig_of

from realim.errors import ConvertError
from realim.format.sequence import read_complete_sequence
from realim.geometry import interpolate_poses
from realim.raw.rtabmap.codecs import uncompress_data
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.raw.rtabmap.schema import SCHEMA_0_20
from realim.roundtrip import map_agreement


def test_clean_database(formats_recording: Path) -> None:
    path = formats_recording / f"{SEQ}.db"
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    truth = read_complete_sequence(formats_recording / "truth")
    with RtabmapDatabase(path) as db:
        assert db.version_text == "0.20.23" and db.depth_format() == "png"
        nodes = db.nodes()
        duration = truth.robot.t[-1] - truth.robot.t[0]
        assert 0.6 * duration <= nodes.ids.size <= duration + 1  # keyframes at about 1 Hz (only after motion)
        assert np.all(np.diff(nodes.stamp_s) > 0.9)
        links = db.links()
        assert db.count("Link") == 2 * links.types.size  # stored both ways, counted once
        assert set(links.types.tolist()) <= {0, 1}
        optimized = db.optimized_poses()
        assert optimized is not None  # a clean shutdown stores them
        ids, T_opt = optimized
        assert np.array_equal(ids, nodes.ids)
        T_true = interpolate_poses(nodes.stamp_s, truth.robot.t, truth.robot.T_map_base)
        assert np.linalg.norm(T_opt[:, :3, 3] - T_true[:, :3, 3], axis=1).max() < 0.02
        grid = db.optimized_map()
        assert grid is not None and map_agreement(grid, truth.grid) >= 0.9
        params = db.parameters
        assert params["Grid/RangeMax"] == "6" and params["Rtabmap/DetectionRate"] == "15"
        (cal,) = db.first_calibration()
        assert (cal.width, cal.height) == (rig_of("formats").front.width, rig_of("formats").front.height)
        frames = list(db.keyframes(nodes.ids[:2]))
        rgb = frames[0].rgb
        assert rgb is not None and rgb.shape == (cal.height, cal.width, 3) and frames[0].depth_m.max() > 0.5
    with sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True) as con:
        cells = con.execute("SELECT obstacle_cells FROM Data WHERE obstacle_cells IS NOT NULL LIMIT 1").fetchone()[0]
        assert uncompress_data(cells).shape[2] == 3  # local grids are point lists (x, y, z) in base
        times = con.execute("SELECT time_enter FROM Node WHERE time_enter IS NOT NULL").fetchall()
        assert len(times) == nodes.ids.size
    con.close()
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before  # opened read-only


def test_unclean_database_and_rvl(faulty_recording: Path) -> None:
    with RtabmapDatabase(faulty_recording / f"{SEQ}.db") as db:
        assert db.version_text == "0.21.13" and db.depth_format() == "rvl"
        assert db.optimized_poses() is None and db.optimized_map() is None and db.parameters == {}
        frame = next(db.keyframes(db.nodes().ids[:1]))
        assert frame.depth_m.max() > 0.5


def test_bad_databases(formats_recording: Path, tmp_path: Path) -> None:
    src = formats_recording / f"{SEQ}.db"

    def copy(name: str, sql: str) -> Path:
        path = tmp_path / name
        shutil.copy(src, path)
        with sqlite3.connect(path) as con:
            con.executescript(sql)
        return path

    with RtabmapDatabase(copy("newer.db", "UPDATE Admin SET version = '0.24.0';")) as db:  # core columns there
        assert db.nodes().ids.size > 0
        assert "newer.db: rtabmap database schema 0.24.0 is newer than realim knows" in db.warnings[0]
    with pytest.raises(ConvertError, match=r"older than realim reads"):
        RtabmapDatabase(copy("older.db", "UPDATE Admin SET version = '0.11.2';"))
    with pytest.raises(ConvertError, match=r"table Data lacks column\(s\) calibration"):
        RtabmapDatabase(copy("nocal.db", "ALTER TABLE Data DROP COLUMN calibration;"))
    plain = tmp_path / "plain.db"
    with sqlite3.connect(plain) as con:
        con.execute("CREATE TABLE t (x)")
    with pytest.raises(ConvertError, match="not an rtabmap database"):
        RtabmapDatabase(plain)
    (tmp_path / "junk.db").write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(ConvertError, match="not a readable SQLite database"):
        RtabmapDatabase(tmp_path / "junk.db")
    broken = copy(
        "broken.db",
        "UPDATE Data SET depth = X'89504E470D0A1A0A0000' WHERE id = 2; UPDATE Data SET image = 'text' WHERE id = 3;",
    )
    with RtabmapDatabase(broken) as db:
        frames = list(db.keyframes(db.nodes().ids))
        assert [f.id for f in frames] == [i for i in db.nodes().ids.tolist() if i not in (2, 3)]
        assert db.warnings == [
            "rtabmap node 2: depth PNG does not decode; node skipped",
            "rtabmap node 3: holds a str where a blob belongs; node skipped",
        ]


def test_schema_has_the_0_20_columns() -> None:
    con = sqlite3.connect(":memory:")
    con.executescript(SCHEMA_0_20)
    cols = {t: [r[1] for r in con.execute(f"PRAGMA table_info({t})")] for t in ("Node", "Data", "Admin", "Link")}
    assert cols["Node"] == [
        "id",
        "map_id",
        "weight",
        "stamp",
        "pose",
        "ground_truth_pose",
        "velocity",
        "label",
        "gps",
        "env_sensors",
        "time_enter",
    ]
    assert "opt_map_resolution" in cols["Admin"] and "depth_confidence" not in cols["Data"]
    assert cols["Link"][:5] == ["from_id", "to_id", "type", "information_matrix", "transform"]
