import math
import shutil
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from realim.errors import FormatError
from realim.format.dataset import open_dataset
from realim.format.sequence import SequenceReader
from realim.viewer.source import load_view, open_source


def test_a_dataset_folder_offers_every_sequence(sim_dataset: Path) -> None:
    source = open_source(sim_dataset)
    assert source.dataset is not None and list(source.sequences) == open_dataset(sim_dataset).sequence_ids


def test_a_sequence_inside_a_dataset_keeps_the_dataset_and_a_lone_one_has_none(
    sim_dataset: Path, tmp_path: Path
) -> None:
    seq_id = open_dataset(sim_dataset).sequence_ids[1]
    inside = open_source(sim_dataset / seq_id)
    assert list(inside.sequences) == [seq_id] and inside.dataset is not None
    lone = tmp_path / seq_id
    shutil.copytree(sim_dataset / seq_id, lone)
    assert open_source(lone).dataset is None
    with pytest.raises(FormatError, match="is neither a sequence"):
        open_source(tmp_path)
    with pytest.raises(FormatError, match="does not exist"):
        open_source(tmp_path / "nothing")


def test_the_view_holds_the_file_cloud_and_the_robot_at_the_human_stamps(sim_dataset: Path) -> None:
    folder = sim_dataset / open_dataset(sim_dataset).sequence_ids[0]
    view = load_view(folder)
    reader = SequenceReader(folder)
    pcd = o3d.t.io.read_point_cloud(folder / "cloud.ply")  # an independent reader of the same file
    np.testing.assert_array_equal(view.cloud.points_map, pcd.point.positions.numpy())
    np.testing.assert_array_equal(view.cloud.colors, pcd.point.colors.numpy())
    assert view.cloud_stride == 1 and view.cloud_total == len(view.cloud.points_map)
    robot = reader.robot
    np.testing.assert_allclose(view.T_map_base[::7], robot.T_map_base[::7], atol=1e-9)  # same stamps in Sim-IM
    assert view.timeline.frames == reader.human.t.size and view.keyframes == {}
    np.testing.assert_allclose(view.origin[:2], view.cloud.points_map[:, :2].mean(axis=0), atol=0.006)


def test_a_cloud_over_the_budget_keeps_every_kth_point(sim_dataset: Path) -> None:
    folder = sim_dataset / open_dataset(sim_dataset).sequence_ids[0]
    full = SequenceReader(folder).cloud.points_map
    view = load_view(folder, max_points=len(full) // 3)
    stride = math.ceil(len(full) / (len(full) // 3))
    assert view.cloud_stride == stride and view.cloud_total == len(full)
    np.testing.assert_array_equal(view.cloud.points_map, full[::stride])
