"""The base: unicycle arcs, limits from the rig profile, and the footprint never on a blocked cell."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from followahead_worlds import floor

from realim.errors import ConvertError
from realim.followahead.robot import FreeSpace, RobotModel, safe_step, unicycle_arc
from realim.raw.rig import load_rig, rig_from_dict, rig_to_dict


def test_the_rig_profile_gives_the_base_and_round_trips() -> None:
    rig = load_rig("jiang2024")
    robot = RobotModel.from_rig(rig)
    assert (robot.footprint_radius_m, robot.v_max_mps, robot.w_max_rad_s) == (0.3, 2.0, 1.5)
    assert rig_from_dict(rig_to_dict(rig)).base == rig.base


def test_a_profile_without_a_base_still_loads_but_cannot_drive(tmp_path: Path) -> None:
    doc = rig_to_dict(load_rig())
    del doc["base"]
    path = tmp_path / "old.yaml"
    path.write_text(yaml.safe_dump(doc))
    rig = load_rig(path)  # profiles written before the base existed stay valid
    assert rig.base is None
    with pytest.raises(ConvertError, match=r"rig jiang2024: no 'base' section .* add one"):
        RobotModel.from_rig(rig)


def test_unicycle_arc_matches_fine_euler_integration() -> None:
    pose = np.array([1.0, -2.0, 0.4])
    for v, w in ((1.2, 0.0), (0.8, 1.3), (2.0, -1.5), (0.0, 0.9)):
        arc = unicycle_arc(pose, v, w, 0.2, 4)
        x, y, th = pose
        steps = 20000
        for _ in range(steps):  # independent: Euler with a 10 us step
            x, y, th = x + v * math.cos(th) * 0.2 / steps, y + v * math.sin(th) * 0.2 / steps, th + w * 0.2 / steps
        assert arc[-1, :2] == pytest.approx([x, y], abs=1e-4)
        assert math.cos(arc[-1, 2] - th) == pytest.approx(1.0, abs=1e-9)
        chords = np.linalg.norm(np.diff(arc[:, :2], axis=0), axis=1)
        assert (chords <= v * 0.05 + 1e-12).all() and chords == pytest.approx(v * 0.05, rel=1e-3)  # even steps


def test_the_safety_layer_stops_at_a_wall_and_never_overlaps_it() -> None:
    grid = floor((6.0, 3.0), [(0.0, 0.0, 4.0, 3.0)])  # a wall from x = 4 m
    free = FreeSpace(grid, 0.3)
    pose = np.array([2.0, 1.5, 0.0])
    for _ in range(40):  # drive at the wall at full speed
        pose, v = safe_step(pose, 2.0, 0.0, 0.2, free)
        assert 4.0 - pose[0] >= 0.3  # the disc stays off the wall
    assert v == 0.0 and pose[0] > 3.5  # it got close, then stopped


def test_clear_is_conservative_against_an_exact_disc_test() -> None:
    grid = floor((4.0, 4.0), [(0.5, 0.5, 3.5, 3.5)])
    grid.data[40, 40] = 100  # a pillar cell at (2.0..2.05, 2.0..2.05)
    free = FreeSpace(grid, 0.3)
    rng = np.random.default_rng(0)
    xy = rng.uniform(0.0, 4.0, (4000, 2))
    rows, cols = np.nonzero(~grid.free)
    centres = np.stack([(cols + 0.5) * 0.05, (rows + 0.5) * 0.05], axis=-1)
    gap = np.maximum(np.abs(xy[:, None] - centres[None]) - 0.025, 0.0)  # point to each blocked square
    exact_clear = np.linalg.norm(gap, axis=-1).min(1) > 0.3
    clear = free.clear(xy)
    assert not (clear & ~exact_clear).any()  # never says clear where the disc overlaps a blocked cell
    assert (clear == exact_clear).mean() > 0.9  # and is not wildly over-cautious


def test_the_schema_refuses_a_base_without_a_limit() -> None:
    doc = rig_to_dict(load_rig())
    del doc["base"]["w_max_rad_s"]
    with pytest.raises(ConvertError, match=r"rig: field 'base': 'w_max_rad_s' is a required property"):
        rig_from_dict(doc)
    doc["base"] = {"footprint_radius_m": 0.3, "v_max_mps": -1.0, "w_max_rad_s": 1.5}
    with pytest.raises(
        ConvertError, match=r"rig: field 'base\.v_max_mps': -1\.0 is less than or equal to the minimum of 0"
    ):
        rig_from_dict(doc)
