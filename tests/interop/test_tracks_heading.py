"""`realim import tracks` with a `heading` column: the facing is kept as hips across it, so the protocol's hip
fallback gives windows of a person standing still an actor frame along the known heading."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from realim.benchmark.protocol import load_protocol
from realim.benchmark.windows import actor_frames, build_index
from realim.cli import cli
from realim.format.dataset import open_dataset
from realim.format.skeleton import ROOT, Joint
from realim.geometry import wrap_angle
from realim.interop.tracks import HIP_HALF_WIDTH_M

RATE_HZ = 10.0
SPAN_S = 12.0
SPOT_XY_M = (2.0, 3.0)


def invoke(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def true_heading_rad(t_s: np.ndarray) -> np.ndarray:
    """The person turns on the spot, from -2.5 rad at a rate of 0.4 rad/s (through 0 and past +pi/2)."""
    return -2.5 + 0.4 * t_s


def write_standing(path: Path, *, heading: bool) -> None:
    """A CSV of one person standing still at SPOT_XY_M for SPAN_S at RATE_HZ; the heading written in [0, 2 pi)."""
    t = np.arange(round(SPAN_S * RATE_HZ)) / RATE_HZ
    h = np.mod(true_heading_rad(t), 2 * np.pi)
    rows = [
        f"{s:.3f},p,{SPOT_XY_M[0]},{SPOT_XY_M[1]}" + (f",{a:.9f}" if heading else "") for s, a in zip(t, h, strict=True)
    ]
    header = "t,id,x,y" + (",heading" if heading else "")
    path.write_text("\n".join([header, *rows]) + "\n", encoding="utf-8")


def test_a_standing_track_with_a_heading_gets_actor_frames_along_it(tmp_path: Path) -> None:
    csv = tmp_path / "lab.csv"
    write_standing(csv, heading=True)
    out = tmp_path / "lab"
    result = invoke("import", "tracks", csv, "--header-lines", 1, "--columns", "t,id,x,y,heading", "-o", out)
    assert result.exit_code == 0, result.output
    assert invoke("validate", out).exit_code == 0
    reader = open_dataset(out).sequence("lab_p")
    assert reader.manifest["joints_present"] == [Joint.LEFT_HIP, Joint.RIGHT_HIP, ROOT]
    joints = reader.human.joints_map.astype(np.float64)
    hips = joints[:, Joint.LEFT_HIP] - joints[:, Joint.RIGHT_HIP]
    np.testing.assert_allclose(np.linalg.norm(hips, axis=-1), 2 * HIP_HALF_WIDTH_M, atol=1e-6)
    centre = 0.5 * (joints[:, Joint.LEFT_HIP] + joints[:, Joint.RIGHT_HIP])
    np.testing.assert_allclose(centre, joints[:, ROOT], atol=1e-6)

    protocol = load_protocol("realim-v1")  # hip fallback below 0.1 m of displacement
    index = build_index([reader], protocol, cache=False)
    windows, _ = index.joints()
    assert len(index) == round((SPAN_S - protocol.window / protocol.rate_hz) * protocol.rate_hz) + 1
    T_map_actor = actor_frames(windows[:, : protocol.history], protocol)
    _, start = index.locate(np.arange(len(index)))
    t_last = index.tracks[0].t[start + protocol.history - 1] - reader.human.t[0]
    yaw = np.arctan2(T_map_actor[:, 1, 0], T_map_actor[:, 0, 0])
    assert np.abs(wrap_angle(yaw - true_heading_rad(t_last))).max() < 1e-5  # float32 hips 0.2 m apart
    np.testing.assert_allclose(T_map_actor[:, :2, 3], np.broadcast_to(SPOT_XY_M, (len(index), 2)), atol=1e-6)

    # the baselines forecast such partial skeletons path-only, so their files score (pose n/a, never hips alone)
    (set_name,) = [name for name, ids in open_dataset(out).split("default").sets.items() if ids]
    pred, scored = tmp_path / "cv.npz", tmp_path / "score.json"
    common = ("--dataset", out, "--split", "default", "--set", set_name, "--protocol", "realim-v1")
    assert invoke("predict", "--method", "cv", *common, "-o", pred).exit_code == 0
    result = invoke("score", pred, *common, "--json", scored)
    assert result.exit_code == 0, result.output
    score = json.loads(scored.read_text())
    assert score["windows"] == len(index) and score["pose_mm"] is None
    assert score["path_mm"]["3.0s"] < 1.0  # standing still: constant velocity is exact up to float32


def test_without_a_heading_column_the_track_stays_root_only(tmp_path: Path) -> None:
    csv = tmp_path / "lab.csv"
    write_standing(csv, heading=False)
    out = tmp_path / "lab"
    assert invoke("import", "tracks", csv, "--header-lines", 1, "-o", out).exit_code == 0
    reader = open_dataset(out).sequence("lab_p")
    assert reader.manifest["joints_present"] == [ROOT]
    assert np.isnan(np.delete(reader.human.joints_map, ROOT, axis=1)).all()
    protocol = load_protocol("realim-v1")
    windows, _ = build_index([reader], protocol, cache=False).joints()
    # no hips, no displacement: every fallback fails and the heading is 0, as before headings were read
    rotations = actor_frames(windows[:, : protocol.history], protocol)[:, :3, :3]
    np.testing.assert_array_equal(rotations, np.broadcast_to(np.eye(3), rotations.shape))


@pytest.mark.parametrize(
    ("cell", "expected"),
    [
        ("nan", "lab.csv:3: a time, coordinate or heading is not finite"),
        ("north", "lab.csv:3: not a number"),
        ("1e9", "lab.csv:3: heading 1e+09 is not an angle in radians (|heading| <= 2 pi); degrees?"),
        ("-7", "lab.csv:3: heading -7 is not an angle in radians"),
    ],
)
def test_a_malformed_heading_is_refused_with_one_line_and_nothing_written(
    tmp_path: Path, cell: str, expected: str
) -> None:
    csv = tmp_path / "lab.csv"
    csv.write_text(f"t,id,x,y,heading\n0.0,p,1,1,0.5\n0.1,p,1,1,{cell}\n0.2,p,1,1,0.5\n", encoding="utf-8")
    out = tmp_path / "out"
    result = invoke("import", "tracks", csv, "--header-lines", 1, "--columns", "t,id,x,y,heading", "-o", out)
    assert result.exit_code == 2
    assert expected in result.output
    assert len([line for line in result.output.splitlines() if line.startswith("realim: error")]) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lab.csv"]
