"""`realim import tracks`: ETH/UCY-style and CSV track files into path-only v1.1 datasets that validate, score and
view; malformed input refused with one line and nothing written."""

import json
import socket
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from realim.cli import cli
from realim.format.dataset import open_dataset
from realim.format.maps import OccupancyGrid, write_map
from realim.format.sequence import Part
from realim.format.skeleton import ROOT
from realim.viewer.app import ViewerConfig, open_viewer
from realim.viewer.probe import Probe, nodes_added
from realim.viewer.source import load_view

FPS = 25.0  # ETH/UCY annotate every 10th frame of 25 fps video: 2.5 Hz
STEP_FRAMES = 10


def invoke(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def eth_rows(n_peds: int = 3, n_frames: int = 60, gap: tuple[int, int] | None = (25, 28)) -> dict[int, np.ndarray]:
    """Per pedestrian, rows (frame, x, y) of a smooth walk; pedestrian 2 is unseen for the frames in `gap`."""
    rng = np.random.default_rng(1)
    out: dict[int, np.ndarray] = {}
    for ped in range(1, n_peds + 1):
        k = np.arange(n_frames)
        if ped == 2 and gap is not None:
            k = k[(k < gap[0]) | (k >= gap[1])]
        frame = (int(rng.integers(0, 20)) + k) * STEP_FRAMES
        x = 0.5 * k + ped + rng.normal(0, 0.01, k.size)
        y = np.sin(k / 10.0) + ped
        out[ped] = np.stack([frame, x, y], axis=-1)
    return out


def write_eth(path: Path, rows: dict[int, np.ndarray]) -> None:
    """The Social-GAN txt layout: `frame ped x y`, tab-separated, floats, sorted by frame."""
    lines = sorted((r[0], ped, r[1], r[2]) for ped, arr in rows.items() for r in arr)
    path.write_text("".join(f"{f:.1f}\t{p:.1f}\t{x:.4f}\t{y:.4f}\n" for f, p, x, y in lines), encoding="utf-8")


@pytest.fixture
def eth(tmp_path: Path) -> tuple[Path, dict[int, np.ndarray]]:
    rows = eth_rows()
    path = tmp_path / "biwi_eth.txt"
    write_eth(path, rows)
    return path, rows


def test_eth_ucy_file_becomes_path_only_sequences_that_validate_score_and_view(
    eth: tuple[Path, dict[int, np.ndarray]], tmp_path: Path
) -> None:
    path, rows = eth
    out = tmp_path / "eth"
    result = invoke("import", "tracks", path, "--time-scale", 1 / FPS, "--licence", "ETH research only", "-o", out)
    assert result.exit_code == 0, result.output
    assert invoke("validate", out).exit_code == 0
    ds = open_dataset(out)
    # pedestrian 2's gap (3 annotations, 1.2 s > 3 median steps) splits it in two
    assert ds.sequence_ids == ["biwi_eth_1", "biwi_eth_2_1", "biwi_eth_2_2", "biwi_eth_3"]
    assert ds.environment_ids == ["biwi_eth"]  # one stored map for the building
    for seq_id, ped, sl in (("biwi_eth_1", 1, slice(None)), ("biwi_eth_2_1", 2, slice(0, 25)),
                            ("biwi_eth_2_2", 2, slice(25, None)), ("biwi_eth_3", 3, slice(None))):  # fmt: skip
        reader = ds.sequence(seq_id)
        human = reader.human
        np.testing.assert_allclose(human.t, rows[ped][sl, 0] / FPS)
        np.testing.assert_allclose(human.root_map[:, :2], rows[ped][sl, 1:], atol=1e-4)
        np.testing.assert_allclose(human.root_map[:, 2], 0.9)
        assert np.isnan(np.delete(human.joints_map, ROOT, axis=1)).all()
        assert reader.absent == {Part.ROBOT, Part.CLOUD}
        manifest = reader.manifest
        assert manifest["joints_present"] == [ROOT]
        assert manifest["rates_hz"] == {"human": 2.5, "robot": 0.0}
        assert manifest["source"]["licence"] == "ETH research only"
        assert manifest["source"]["files"][0]["name"] == "biwi_eth.txt"
        assert manifest["report"]["import"] == {"kind": "tracks", "source_frames": human.t.size}
    protocol = "eth-ucy"  # shipped: 2.5 Hz, 8 + 12, local maps from the grid
    pred = tmp_path / "cv.npz"
    common = ("--dataset", out, "--split", "default", "--set", "train", "--protocol", protocol)
    assert invoke("predict", "--method", "cv", *common, "-o", pred).exit_code == 0
    scored = invoke("score", pred, *common, "--json", tmp_path / "score.json")
    assert scored.exit_code == 0, scored.output
    score = json.loads((tmp_path / "score.json").read_text())
    # train holds pieces of 60 and 25 frames: windows of 20 frames at stride 1 -> 41 and 6
    n_windows = {"biwi_eth_1": 41, "biwi_eth_3": 41, "biwi_eth_2_1": 6, "biwi_eth_2_2": 16}
    train = open_dataset(out).split("default").sets["train"]
    assert score["windows"] == sum(n_windows[i] for i in train)
    assert 0 < score["path_mm"]["4.8s"] < 2000  # constant velocity on a gentle curve
    assert score["pose_mm"] is None  # path-only: pose metrics n/a, never zero
    view = load_view(out / "biwi_eth_1")
    assert not view.has_robot and view.cloud.points_map.shape == (0, 3)


def test_csv_with_header_units_z_and_an_image_map(tmp_path: Path) -> None:
    rows = eth_rows(n_peds=1, gap=None)[1]
    csv = tmp_path / "lab.csv"
    body = "".join(f"{int(f)},walker,{x * 1000:.1f},{y * 1000:.1f},{950.0:.1f}\n" for f, x, y in rows)
    csv.write_text("frame,who,x_mm,y_mm,z_mm\n" + body, encoding="utf-8")
    image = np.full((40, 60), 254, dtype=np.uint8)
    image[:, 30] = 0  # a wall at x = 1.5 m (origin -0.0, 0.05 m pixels)
    plan = tmp_path / "plan.png"
    import cv2

    cv2.imwrite(str(plan), image)
    out = tmp_path / "lab"
    result = invoke("import", "tracks", csv, "--header-lines", 1, "--columns", "t,id,x,y,z", "--unit", "mm",
                    "--time-scale", 0.04, "--map-image", plan, "--resolution", 0.05, "--origin", -1.0, 0.0,
                    "--building", "lab", "-o", out)  # fmt: skip
    assert result.exit_code == 0, result.output
    assert invoke("validate", out).exit_code == 0
    reader = open_dataset(out).sequence("lab_walker")
    np.testing.assert_allclose(reader.human.root_map, np.c_[rows[:, 1:], np.full(len(rows), 0.95)], atol=1e-4)
    grid = reader.grid
    assert grid.shape == (40, 60) and grid.origin_xy_m == (-1.0, 0.0)
    assert grid.occupied_at(np.array([[0.525, 1.0]])).all()  # the wall's column, -1 + 30.5 * 0.05
    assert not grid.occupied_at(np.array([[0.4, 1.0]])).any()


def test_a_map_server_yaml_is_the_map(eth: tuple[Path, dict[int, np.ndarray]], tmp_path: Path) -> None:
    data = np.zeros((50, 80), dtype=np.int8)
    data[10:12, :] = 100
    grid = OccupancyGrid(data=data, resolution_m=0.1, origin_xy_m=(-2.0, -1.0))
    write_map(grid, tmp_path / "hall.yaml")
    out = tmp_path / "eth"
    assert (
        invoke("import", "tracks", eth[0], "--time-scale", 0.04, "--map", tmp_path / "hall.yaml", "-o", out).exit_code
        == 0
    )
    got = open_dataset(out).sequence("biwi_eth_1").grid
    np.testing.assert_array_equal(got.data, data)
    assert got.origin_xy_m == (-2.0, -1.0)


@pytest.mark.parametrize(
    ("content", "args", "expected"),
    [
        ("0 1 1.0 2.0\n10 1 1.5\n", (), "biwi.txt:2: 3 columns, but --columns names 4"),
        ("frame ped x y\n0 1 1.0 2.0\n", (), "biwi.txt:1: not a number"),
        ("0 1 1.0 nan\n10 1 1.5 2.0\n", (), "biwi.txt:1: a time, coordinate or heading is not finite"),
        ("0 1 1.0 2.0\n0 1 1.5 2.0\n", (), "track '1' has two rows at the same time"),
        ("0 1 1.0 2.0\n", (), "no track has 2 or more frames"),
        ("0 1 1.0 2.0\n10 1 1.5 2.0\n", ("--columns", "t,id,x"), "needs t, id, x and y once each (missing y)"),
        ("0 1 1.0 2.0\n10 1 1.5 2.0\n", ("--columns", "t,id,x,w"), "each column is one of"),
    ],
)
def test_malformed_input_is_refused_with_one_line_and_nothing_written(
    tmp_path: Path, content: str, args: tuple[str, ...], expected: str
) -> None:
    path = tmp_path / "biwi.txt"
    path.write_text(content, encoding="utf-8")
    out = tmp_path / "out"
    result = invoke("import", "tracks", path, *args, "-o", out)
    assert result.exit_code == 2
    assert expected in result.output
    assert len([line for line in result.output.splitlines() if line.startswith("realim: error")]) == 1
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["biwi.txt"]


def test_map_image_without_its_geometry_is_refused(eth: tuple[Path, dict[int, np.ndarray]], tmp_path: Path) -> None:
    plan = tmp_path / "plan.pgm"
    plan.write_bytes(b"P5 2 2 255\n" + bytes(4))
    result = invoke("import", "tracks", eth[0], "--map-image", plan, "-o", tmp_path / "out")
    assert result.exit_code == 2 and "needs --resolution and --origin" in result.output
    assert not (tmp_path / "out").exists()


def test_two_files_of_one_name_are_refused_before_anything_is_written(
    eth: tuple[Path, dict[int, np.ndarray]], tmp_path: Path
) -> None:
    other = tmp_path / "b" / eth[0].name
    other.parent.mkdir()
    other.write_bytes(eth[0].read_bytes())
    result = invoke("import", "tracks", eth[0], other, "-o", tmp_path / "out")
    assert result.exit_code == 2 and "two tracks make sequence id 'biwi_eth_1'" in result.output
    assert not (tmp_path / "out").exists()


def test_the_viewer_serves_an_imported_dataset(eth: tuple[Path, dict[int, np.ndarray]], tmp_path: Path) -> None:
    out = tmp_path / "eth"
    assert invoke("import", "tracks", eth[0], "--time-scale", 1 / FPS, "-o", out).exit_code == 0
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    app = open_viewer(ViewerConfig(path=out, port=port))
    try:
        with Probe.open(app.url) as probe:
            probe.receive()
            nodes = nodes_added(probe.messages)
    finally:
        app.stop()
    assert nodes["/map/cloud"]["props"]["points"].size == 0  # no cloud
    assert nodes["/map/robot_path"]["props"]["points"].size == 0  # no robot
    # the person's path is the first sequence's root track
    path_xyz = np.asarray(nodes["/map/person_path"]["props"]["points"]).reshape(-1, 3)
    root = open_dataset(out).sequence("biwi_eth_1").human.root_map
    assert path_xyz.shape[0] >= root.shape[0]
    assert np.abs(path_xyz[:, None, :] - root[None]).max(-1).min(-1).max() < 1e-4
