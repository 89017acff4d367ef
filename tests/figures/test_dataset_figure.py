"""Dataset overviews: the motion statistics of a known walk, path-only data, and the panels of a simulated set."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from figures.figure_cases import SPEED_MPS, V1

from realim.figures.dataset import dataset_figure, load_overview
from realim.format.dataset import Split, dataset_writer, open_dataset


def test_the_straight_walk_has_one_speed_no_turns_and_one_track(line_dataset: Path) -> None:
    panels, motion = load_overview(open_dataset(line_dataset), V1)
    # 20 s at 30 Hz from a multiple of 0.2 s: grid frames 0.0 .. 19.8 s, 99 steps of 0.2 s at 1 m/s
    assert motion.speed_m_s.shape == (99,) and np.allclose(motion.speed_m_s, SPEED_MPS, atol=1e-4)
    assert motion.turn_deg_s.shape == (98,) and np.allclose(motion.turn_deg_s, 0.0, atol=1e-3)
    assert motion.track_m == pytest.approx([19.8], abs=1e-3)
    assert [(p.title, p.sequences) for p in panels] == [("line", ("line_f1_seq1",))]
    assert np.allclose(panels[0].tracks_xy[0][:, 0], np.arange(100) * 0.2, atol=1e-4)


def test_a_gap_splits_a_track_and_path_only_data_is_summarised_alike(line_dataset: Path, tmp_path: Path) -> None:
    seq = open_dataset(line_dataset).sequence("line_f1_seq1").load()
    keep = np.ones(seq.human.t.size, dtype=bool)
    keep[300:330] = False  # 1 s without the person, longer than the 0.4 s the protocol bridges
    joints = np.full_like(seq.human.joints_map[keep], np.nan)
    joints[:, 17] = seq.human.joints_map[keep, 17]
    conf = np.where(np.isnan(joints[..., 0]), 0.0, 1.0).astype(np.float32)
    human = replace(
        seq.human, t=seq.human.t[keep], joints_map=joints, conf=conf, interpolated=seq.human.interpolated[keep]
    )
    with dataset_writer(tmp_path / "gap", "gap-walk") as builder:
        builder.add(replace(seq, human=human, meta=replace(seq.meta, joints_present=(17,))))
        builder.add_split(Split("default", {"train": (), "val": (), "test": ("line_f1_seq1",)}))
    _, motion = load_overview(open_dataset(tmp_path / "gap"), V1)
    # the person is seen until 9.967 s and again from 11.0 s: grid frames 0..49 (9.8 s) and 55..99 (11.0 s on)
    assert motion.track_m == pytest.approx([49 * 0.2, 44 * 0.2], abs=1e-3)
    assert np.allclose(motion.speed_m_s, SPEED_MPS, atol=1e-4)


def test_one_panel_per_building_map_with_every_track(sim_dataset: Path) -> None:
    ds = open_dataset(sim_dataset)
    panels, motion = load_overview(ds, V1)
    by_building: dict[str, list[str]] = {}
    for entry in ds.manifest["sequences"]:
        by_building.setdefault(entry["building"], []).append(entry["id"])
    assert sorted(s for p in panels for s in p.sequences) == sorted(ds.sequence_ids)
    assert {p.title.split(" ")[0] for p in panels} == set(by_building)
    assert motion.speed_m_s.size == sum(t.shape[0] - 1 for p in panels for t in p.tracks_xy)
    fig = dataset_figure(panels, motion, V1)
    xlabels = [a.get_xlabel() for a in fig.axes]
    assert {"speed (m/s)", "turn rate (deg/s, left +)", "track length (m)", ""} <= set(xlabels)
    assert any(a.get_ylabel() == "walking speed (m/s)" for a in fig.axes)  # the colour bar
