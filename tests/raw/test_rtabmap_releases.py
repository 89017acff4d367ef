"""The simulator's databases of each rtabmap release (`synth raw --rtabmap-schema`) read back against the truth, and
a 0.23 recording converted exactly as the same recording from 0.21."""

import json
import shutil
import sqlite3
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from raw_recordings import RECORDINGS, SEQ, small_rig

from realim.cli import cli
from realim.converters.convert import ConvertOptions, convert_recording
from realim.errors import SimError
from realim.format.sequence import read_sequence
from realim.geometry import interpolate_poses
from realim.raw.rtabmap.reader import RtabmapDatabase
from realim.roundtrip import map_agreement
from realim.sim.database import RtabmapRelease
from realim.sim.recording import RawConfig, synth_raw

# (release, PNG depth instead of the release's RVL default): PNG in a 0.22 database is a reader path of its own
RECORDED = {RtabmapRelease.V0_21: False, RtabmapRelease.V0_22: True, RtabmapRelease.V0_23: False}


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[RtabmapRelease, Path]:
    """The 'formats' recipe (seed, length, rig) in ROS1 only, from each release of RECORDED."""
    recipe = RECORDINGS["formats"]
    synth, _ = recipe.configs()
    out = {}
    for release, png in RECORDED.items():
        folder = tmp_path_factory.mktemp("releases") / release.value
        raw = RawConfig(rig=small_rig(recipe.rig_scale), rtabmap_schema=release, rvl=False if png else None)
        synth_raw(folder, synth, raw, progress=False)
        out[release] = folder / SEQ
    return out


@pytest.mark.parametrize("release", list(RECORDED))
def test_each_release_reads_back_against_the_truth(recordings: dict[RtabmapRelease, Path], release: str) -> None:
    folder = recordings[RtabmapRelease(release)]
    truth = read_sequence(folder / "truth")
    assert truth.robot is not None
    manifest = json.loads((folder / "recording.json").read_text())
    with RtabmapDatabase(folder / f"{SEQ}.db") as db:
        assert db.version_text == RtabmapRelease(release).version == manifest["rtabmap"]["version"]
        assert db.has("Data", "depth_confidence") is (release != RtabmapRelease.V0_21)
        assert db.has("Admin", "dictionary_index") is (release == RtabmapRelease.V0_23)
        assert db.depth_format() == ("png" if RECORDED[RtabmapRelease(release)] else "rvl")
        nodes = db.nodes()
        optimized = db.optimized_poses()
        assert optimized is not None and np.array_equal(optimized[0], nodes.ids)
        T_true = interpolate_poses(nodes.stamp_s, truth.robot.t, truth.robot.T_map_base)
        assert np.linalg.norm(optimized[1][:, :3, 3] - T_true[:, :3, 3], axis=1).max() < 0.02
        grid = db.optimized_map()
        assert grid is not None and map_agreement(grid, truth.grid) >= 0.9
        frames = list(db.keyframes(nodes.ids))
        assert len(frames) == nodes.ids.size and all(f.depth_confidence is None for f in frames)  # a RealSense
        assert frames[0].depth_m.max() > 0.5 and db.warnings == []
        assert frames[0].calibration[0].version == db.version  # the camera model serialised by that release


def test_a_0_23_recording_converts_as_the_0_21_one_does(recordings: dict[RtabmapRelease, Path], tmp_path: Path) -> None:
    outputs = {}
    for release in (RtabmapRelease.V0_21, RtabmapRelease.V0_23):
        folder = recordings[release]
        out = tmp_path / release.value / SEQ
        convert_recording(sorted(folder.glob("*.bag")), folder / f"{SEQ}.db", out, ConvertOptions(rig=small_rig()))
        outputs[release] = out
    old, new = outputs[RtabmapRelease.V0_21], outputs[RtabmapRelease.V0_23]
    files = sorted(p.relative_to(old) for p in old.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(new) for p in new.rglob("*") if p.is_file())
    for name in files:
        if name.name != "sequence.json":
            assert (old / name).read_bytes() == (new / name).read_bytes(), name  # arrays, cloud, map, keyframes
    a, b = (json.loads((o / "sequence.json").read_text()) for o in (old, new))

    def differences(x: object, y: object, where: str = "") -> list[str]:
        if isinstance(x, dict) and isinstance(y, dict):
            return [d for k in sorted(x.keys() | y.keys()) for d in differences(x.get(k), y.get(k), f"{where}/{k}")]
        if isinstance(x, list) and isinstance(y, list) and len(x) == len(y):
            return [d for i, (u, v) in enumerate(zip(x, y, strict=True)) for d in differences(u, v, f"{where}/{i}")]
        return [] if x == y else [where]

    changed = differences(a, b)
    # only what names the database: its release and its checksum
    assert changed and all(w.endswith(("/version", "/sha256")) for w in changed), changed


def test_release_and_depth_codec_options() -> None:
    assert RawConfig(rtabmap_schema=RtabmapRelease.V0_23).rvl is True  # RVL is the default from 0.21.10
    assert RawConfig(rvl=True).rtabmap_version == "0.21.13" and RawConfig().rtabmap_version == "0.20.23"
    assert replace(RawConfig(), rtabmap_schema=RtabmapRelease.V0_22, rvl=False).rtabmap_version == "0.22.1"
    with pytest.raises(SimError, match=r"RVL depth needs rtabmap 0\.21\.10"):
        RawConfig(rtabmap_schema=RtabmapRelease.V0_20, rvl=True)
    with pytest.raises(SimError, match=r"--rtabmap-schema 0.9 is not one of 0.20, 0.21, 0.22, 0.23"):
        RawConfig(rtabmap_schema="0.9")  # type: ignore[arg-type]


def test_synth_raw_refuses_rvl_before_0_21(tmp_path: Path) -> None:
    args = ["synth", "raw", str(tmp_path / "x"), "--rtabmap-schema", "0.20", "--rvl", "--minutes", "0.1", "--quiet"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2 and "RVL depth needs rtabmap 0.21.10+" in result.stderr
    assert not (tmp_path / "x").exists()


def test_a_newer_release_converts_with_a_warning(recordings: dict[RtabmapRelease, Path], tmp_path: Path) -> None:
    """The 0.23 recording's database claiming 0.24.0: the same sequence, and the report says what was assumed."""
    folder = recordings[RtabmapRelease.V0_23]
    newer = tmp_path / "v024.db"
    shutil.copy(folder / f"{SEQ}.db", newer)
    with sqlite3.connect(newer) as con:
        con.execute("UPDATE Admin SET version = '0.24.0'")
    con.close()
    outputs = {}
    for name, db in (("v023", folder / f"{SEQ}.db"), ("v024", newer)):
        outputs[name] = tmp_path / name / SEQ
        convert_recording(sorted(folder.glob("*.bag")), db, outputs[name], ConvertOptions(rig=small_rig()))
    a, b = (read_sequence(outputs[n]) for n in ("v023", "v024"))
    assert a.cloud is not None and b.cloud is not None and a.robot is not None and b.robot is not None
    assert np.array_equal(a.cloud.points_map, b.cloud.points_map) and np.array_equal(a.grid.data, b.grid.data)
    assert np.array_equal(a.robot.T_map_base, b.robot.T_map_base)
    warnings = json.loads((outputs["v024"] / "sequence.json").read_text())["report"]["warnings"]
    assert f"{newer}: rtabmap database schema 0.24.0 is newer than realim knows (0.17-0.23)" in warnings[0]
